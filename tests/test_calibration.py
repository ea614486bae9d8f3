"""Conformal intervals, MC dropout and the OOD score, on synthetic data with known answers."""

import numpy as np
import pytest
import torch

from velnet.calibration import conformal_halfwidth, fit_ood, intervals, mc_dropout, ood_features, ood_scores


def test_split_conformal_coverage_holds_on_exchangeable_data():
    rng = np.random.default_rng(0)
    n, trials = 50, 4000
    cal = np.sort(np.abs(rng.standard_t(3, (trials, n))), axis=1)
    new = np.abs(rng.standard_t(3, trials))
    q = np.array([conformal_halfwidth(c, 0.9) for c in cal])
    # Exactly ceil(51 * 0.9) / 51 = 0.902 in expectation; 4000 trials give a standard error of 0.005.
    assert 0.885 <= (new <= q).mean() <= 0.92
    assert conformal_halfwidth(np.arange(5.0), 0.9) == float("inf")  # too few scores for 90 %


def test_interval_methods():
    cal = {"abs_residuals_mps": torch.tensor(np.linspace(0, 2, 100)),
           "normalised_residuals": torch.tensor(np.linspace(0, 4, 100)), "sigma_floor_mps": 0.01}
    lo, hi = intervals(cal, np.array([1.0, 10.0]), None, 0.5, "absolute")
    assert lo[0] == 0.0 and hi[1] - lo[1] == pytest.approx(2 * hi[0] - 2 * 1.0)  # clipped at 0 m/s
    lo, hi = intervals(cal, np.array([10.0, 10.0]), np.array([0.1, 1.0]), 0.9, "mc_dropout")
    assert (hi - lo)[1] == pytest.approx(10 * (hi - lo)[0])  # width follows the image's spread


def test_mc_dropout_spreads_and_restores_state():
    from velnet.config import ModelConfig
    from velnet.model import build_model

    torch.manual_seed(0)
    model = build_model(ModelConfig(width=0.0625, batch_norm=True)).eval()
    x = torch.randint(0, 255, (3, 3, 32, 32), dtype=torch.uint8)
    state = torch.get_rng_state()
    mean, std = mc_dropout(model, x, passes=6)
    assert mean.shape == (3,) and (std > 0).all() and np.isfinite(mean).all()
    assert not model.training and not any(m.training for m in model.modules())
    assert torch.equal(torch.get_rng_state(), state)


def test_mc_dropout_equals_full_passes():
    from velnet.config import ModelConfig
    from velnet.model import build_model

    torch.manual_seed(1)
    model = build_model(ModelConfig(width=0.0625, batch_norm=True)).eval()
    x = torch.randint(0, 255, (5, 3, 32, 32), dtype=torch.uint8)
    mean, std = mc_dropout(model, x, passes=4, seed=3, batch_size=2)
    # Reference: whole forward passes with dropout on, the same seed and batches.
    torch.manual_seed(3)
    for m in model.modules():
        if isinstance(m, torch.nn.Dropout):
            m.train()
    with torch.no_grad():
        runs = np.stack([torch.cat([model.to_mps(model(x[i:i + 2].float() / 255.0)) for i in range(0, 5, 2)]).numpy()
                         for _ in range(4)])
    model.eval()
    assert np.array_equal(mean, runs.mean(axis=0)) and np.array_equal(std, runs.std(axis=0))


def test_ood_score_separates_far_points():
    rng = np.random.default_rng(1)
    basis = rng.standard_normal((5, 40))
    train = np.abs(rng.standard_normal((300, 5)) @ basis)
    val = np.abs(rng.standard_normal((60, 5)) @ basis)
    ood = fit_ood(train, val, k=8)
    assert (ood_scores(ood, val) <= ood["threshold"]).mean() >= 0.98
    far = np.abs(rng.standard_normal((20, 40))) * 3  # off the training subspace
    assert (ood_scores(ood, far) > ood["threshold"]).all()


def test_ood_features_shape():
    from velnet.config import ModelConfig
    from velnet.model import build_model

    model = build_model(ModelConfig(width=0.0625)).eval()
    f = ood_features(model, torch.randint(0, 255, (2, 3, 32, 32), dtype=torch.uint8))
    widths = []
    for layer in model.vgg.features:
        if isinstance(layer, torch.nn.Conv2d):
            last = layer.out_channels
        if isinstance(layer, torch.nn.MaxPool2d):
            widths.append(last)
    assert len(widths) == 5 and f.shape == (2, 2 * sum(widths)) and np.isfinite(f).all()
