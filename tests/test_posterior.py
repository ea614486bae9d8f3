"""Tests of velnet.posterior: the field-variance scale's search and the scoring up to a frame's sign."""

from types import SimpleNamespace

import numpy as np
import torch

from velnet import posterior
from velnet.ego_solve import shrink_axes
from velnet.posterior import fit_posterior, has_posterior, scored_prediction


class _Gaussian(torch.nn.Module):
    """A stand-in posterior solver: a frame estimate of the truth plus noise of sd err a frame, stating an sd base."""

    def __init__(self, y: torch.Tensor, err: np.ndarray, base: float):
        super().__init__()
        self.y, self.base, self.sign_in_frame = y, base, True
        self.cfg = SimpleNamespace(takes_exposure=True)
        self.register_buffer("axis_var_scale", torch.ones(y.shape[1]))
        self.register_buffer("posterior_solve", torch.tensor(1))
        self.register_buffer("target_mean", torch.zeros(y.shape[1]))
        self.register_buffer("target_std", torch.ones(y.shape[1]))
        self.register_buffer("prior_cov", torch.eye(y.shape[1]))
        rng = np.random.default_rng(0)
        self.est = y + torch.tensor(err * rng.standard_normal(tuple(y.shape)))

    def trunk(self, x):
        """A 'dense prediction' (N, 1) the stand-in does not read."""
        return x[:, :1, 0, 0].float()

    def frame_estimates(self, dense, exposure_s, temperatures):
        """frame_estimate at each temperature."""
        return [self.frame_estimate(dense, exposure_s, t) for t in temperatures]

    def frame_estimate(self, dense, exposure_s, sign_temperature=None):
        """(estimate, sd) (N, 6)."""
        return self.est, torch.full_like(self.est, self.base)

    def posterior(self, dense, exposure_s, axis_var_scale=None):
        """(value, sd, observable) (N, 6) as the model's."""
        est, sd = self.frame_estimate(dense, exposure_s)
        scale = self.axis_var_scale if axis_var_scale is None else axis_var_scale
        return shrink_axes(est, sd, self.target_mean, self.prior_cov.diagonal().sqrt(), scale)


def test_each_axis_trusts_the_frame_as_far_as_its_errors_allow():
    # Truths from the unit prior, a frame estimate with errors of sd 0.3 on three axes (stated as 0.01), no skill
    # on two (sd 30), exact on one: the least squared error weighs the frame by 1 / (1 + 0.09), by ~0, by 1.
    n = 4000
    y = torch.tensor(np.random.default_rng(1).standard_normal((n, 6)))
    split = SimpleNamespace(images=torch.zeros(n, 3, 4, 4, dtype=torch.uint8), exposure_s=torch.full((n,), 0.02),
                            targets=y)
    err = np.array([0.3, 0.3, 0.3, 30.0, 30.0, 0.0])
    model = _Gaussian(y, err, base=0.01)
    assert has_posterior(model)
    scales = fit_posterior(model, split)
    np.testing.assert_allclose(scales[:3], 900.0, rtol=0.15)  # 0.09 / 0.01^2
    assert (scales[3:5] > 1e6).all() and scales[5] < 1.0  # useless: the prior; exact: the frame
    torch.testing.assert_close(model.axis_var_scale, torch.tensor(scales, dtype=torch.float32))
    value, sd, observable = model.posterior(None, None)
    rmse = (value - y).pow(2).mean(dim=0).sqrt()
    assert (rmse[:3] < 0.3).all() and (rmse[3:5] < 1.02).all() and rmse[5] < 0.01  # never worse than the prior
    assert observable[:, :3].all() and not observable[:, 3:5].any()


def test_a_global_shutters_answer_is_scored_with_the_nearer_sign_in_the_labels_units():
    y = np.array([[1.3, 0.0, 0.0, 0.0, 0.0, 10.0]])
    pred = np.array([[1.3, 0.0, 0.0, 0.0, 0.0, -4.0]])  # the walker's forward speed right, a faint turn wrong
    model = SimpleNamespace(sign_in_frame=False, target_std=torch.tensor([0.3, 0.3, 0.3, 50.0, 50.0, 50.0]))
    np.testing.assert_array_equal(scored_prediction(model, pred, y), pred)  # raw units would flip it
    model.target_std = torch.ones(6)
    np.testing.assert_array_equal(scored_prediction(model, pred, y), -pred)
    model.sign_in_frame = True
    np.testing.assert_array_equal(scored_prediction(model, pred, y), pred)


class _EitherSign(_Gaussian):
    """A stand-in global shutter: axis 0 (prior mean 10) is read exactly; axis 1's sign is told surely by half the
    frames (evidence +10 for the right sign) and not at all by the rest (evidence +-0.01, its sign at random), and
    the estimate is the two signs' mixture at the given temperature (ego_solve.solve_map's algebra)."""

    def __init__(self, y: torch.Tensor):
        super().__init__(y, np.zeros(y.shape[1]), base=1e-3)
        self.sign_in_frame = False
        self.target_mean = torch.tensor([10.0, 0.0], dtype=torch.float64)
        self.register_buffer("sign_temperature", torch.tensor(0.0))
        rng = np.random.default_rng(2)
        told = np.arange(len(y)) % 2 == 0
        self.evidence = torch.tensor(np.where(told, 10.0, 0.01 * rng.choice([-1.0, 1.0], len(y))))

    def frame_estimate(self, dense, exposure_s, sign_temperature=None):
        """(estimate, sd) (N, 2): axis 1 the mixture of +-y, its sd widened by the signs' spread."""
        t = float(self.sign_temperature) if sign_temperature is None else sign_temperature
        p = (self.evidence > 0).double() if t == 0 else torch.sigmoid(self.evidence / t)
        est, sd = self.y.clone(), torch.full_like(self.y, self.base)
        est[:, 1] = (2 * p - 1) * self.y[:, 1]
        sd[:, 1] = (self.base ** 2 + 4 * p * (1 - p) * self.y[:, 1] ** 2).sqrt()
        return est, sd


def test_a_global_shutters_sign_evidence_is_tempered_where_the_frames_cannot_all_tell_it():
    # The sure sign is wrong on a quarter of the frames, and one variance scale cannot tell which: the best it does
    # is w = 1/2, a mean squared error of 0.75 a unit variance. Mixed at a temperature that trusts +10 and not
    # +-0.01, the told frames keep their answer and the rest answer the prior's 0: 0.5.
    n = 4000
    rng = np.random.default_rng(3)
    y = torch.tensor(np.stack([10.0 + rng.standard_normal(n), rng.standard_normal(n)], axis=1))
    split = SimpleNamespace(images=torch.zeros(n, 3, 4, 4, dtype=torch.uint8), exposure_s=torch.full((n,), 0.02),
                            targets=y)

    def fitted_mse(temperatures=posterior.SIGN_TEMPERATURES) -> tuple[float, float]:
        model = _EitherSign(y)
        model.prior_cov = torch.eye(2, dtype=torch.float64)
        fit_posterior(model, split, temperatures=temperatures)
        value = model.posterior(None, None)[0]
        return float((value[:, 1] - y[:, 1]).pow(2).mean()), float(model.sign_temperature)

    mixed, t = fitted_mse()
    assert 0.1 < t < 100.0 and mixed < 0.55  # a temperature that separates the two kinds of frame
    sure, t = fitted_mse((0.0,))
    assert t == 0.0 and 0.7 < sure < 0.8
