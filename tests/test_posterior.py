"""Tests of velnet.posterior: the field-variance scale's search and the scoring up to a frame's sign."""

from types import SimpleNamespace

import numpy as np
import torch

from velnet.ego_solve import shrink_axes
from velnet.posterior import fit_axis_scales, has_posterior, scored_prediction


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

    def frame_estimate(self, dense, exposure_s):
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
    scales = fit_axis_scales(model, split)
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
