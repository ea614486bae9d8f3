"""What a motion-field model's posterior solve states about a frame, and the numbers fitted to make it honest:
each axis's value, standard deviation and whether the frame narrowed the training prior (velnet.motion_field.
MotionFieldNet.posterior), each axis's scale of the frame's variance fitted on the validation split, and the sign
up to which a global shutter's answer is scored."""

from __future__ import annotations

import math

import numpy as np
import torch

from .ego_solve import align_sign
from .inference import batched_forward, exposure_side, prepare

# The scales of a frame's estimated variance an axis may take: from 1000x more than it states (1e-3, never
# needed) to the prior alone (a scale of 1e10 leaves a frame's weight under 1e-6 wherever it is within 100x the
# prior's sd).
AXIS_SCALE_RANGE = (1e-3, 1e10)
AXIS_SCALE_POINTS = 157  # the log grid: 12 points a decade, then as many over the best point's two neighbours
# The sign evidence's temperatures tried through a global shutter: 0, the more probable sign outright, and 1e-6 to
# 1e8 in half decades. The frame's estimate is solved under a prior WEAK_PRIOR^2 = 1e4 times weaker than the
# training prior, whose pull is the sign's only evidence, while the stated field variances can overstate what a
# frame holds by orders of magnitude (exp10's fitted axis scales reach 1e3-1e10).
SIGN_TEMPERATURES = (0.0,) + tuple(10.0 ** (k / 2) for k in range(-12, 17))
SIGN_ROUNDS = 5  # fits of the axis scales and the answers' scoring signs in turn (they settle in 2-3 on exp10's)


def scored_prediction(model, pred: np.ndarray, y: np.ndarray) -> np.ndarray:
    """pred (N, D) as it is scored against y: a motion-field model whose frame does not hold its sign (a global
    shutter's) answers the six-vector or its negative, so each frame's is the one nearer y in the training
    labels' units (ego_solve.align_sign; an interval is about the answer whichever sign it is read with)."""
    if getattr(model, "sign_in_frame", True) or pred.ndim != 2:
        return pred
    return align_sign(torch.from_numpy(np.asarray(pred, np.float64)), torch.as_tensor(y, dtype=torch.float64),
                      model.target_std.cpu()).numpy()


def has_posterior(model) -> bool:
    """Whether a model solves for a posterior (a motion_field model's, velnet.motion_field.MotionFieldNet.posterior)."""
    return hasattr(model, "posterior") and bool(getattr(model, "posterior_solve", 0))


@torch.no_grad()
def posterior_spread(model, images_u8: torch.Tensor, exposure_s, batch_size: int = 128
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(value, sd, observable), each (N, 6) in the targets' units, of a posterior-solving model's frames."""
    side = exposure_side(model, exposure_s)
    prepare(model)
    dense = batched_forward(model.trunk, images_u8, batch_size)
    value, sd, obs = model.posterior(dense, side)
    return value.double().numpy(), sd.double().numpy(), obs.numpy()


@torch.no_grad()
def fit_posterior(model, val_split, batch_size: int = 128,
                  temperatures: tuple[float, ...] = SIGN_TEMPERATURES) -> np.ndarray:
    """Each axis's scale of the frame's estimated variance (6,) at which the posterior's answers have the least
    mean squared error on the validation split, and through a global shutter the sign's temperature with them;
    both set in the model (axis_var_scale, sign_temperature); the scales returned.

    The variance head states each pixel's error, but the decoder's errors are correlated over pixels and with its
    depth, so the frame's estimate is worse than its variance says, by much more on some axes (lateral
    translation, where field error becomes translation at 1/Z of a few metres) than on others. Per axis the
    posterior is the prior's mean moved towards the frame's estimate by w = prior^2 / (prior^2 + scale sd^2): the
    scale that makes it most accurate on held-out frames is found on a log grid, then refined about its best
    point. An axis the frame does not help ends at the grid's top: the prior. Through a global shutter the same
    overconfidence makes the sign's evidence too sure, so each of temperatures (0: the more probable sign
    outright) is tried with its own best scales, and the one whose answers are nearest the labels (the sum over
    axes of the mean squared error in prior variances) is kept. Through a global shutter each answer is scored with
    its nearer sign (scored_prediction): the sign of the answer, not of the frame's estimate, whose wild lateral
    translation would pick other signs than the answer (shrunk to the prior there) is scored with, and so trust
    the rotation of frames whose sign it got wrong. The answer's signs depend on the scales, so the two are fitted
    in turn until the signs settle (SIGN_ROUNDS at most).
    """
    side = exposure_side(model, val_split.exposure_s)
    prepare(model)
    dense = batched_forward(model.trunk, val_split.images, batch_size)
    y = val_split.targets.double().numpy()
    mu = model.target_mean.double().numpy()
    p2 = model.prior_cov.diagonal().double().numpy()
    best = None
    either = not getattr(model, "sign_in_frame", True)
    temperatures = tuple(temperatures) if either else (0.0,)
    for t, (est, sd) in zip(temperatures, model.frame_estimates(dense, side, temperatures)):
        est, sd = est.double().numpy(), sd.double().numpy()
        sign = np.ones(len(y))
        for _ in range(SIGN_ROUNDS if either else 1):
            scales, mse = axis_scales(est, sd, y, mu, p2, sign)
            answer = mu + p2 / (p2 + scales * sd ** 2) * (est - mu)
            scored = np.where((scored_prediction(model, answer, y) == answer).all(axis=1), 1.0, -1.0)
            if np.array_equal(scored, sign):
                break
            sign = scored
        cost = float((mse / np.maximum(p2, 1e-24)).sum())
        if best is None or cost < best[0]:
            best = (cost, t, scales)
    _, t, scales = best
    model.axis_var_scale.copy_(torch.tensor(scales, dtype=model.axis_var_scale.dtype))
    if hasattr(model, "sign_temperature"):
        model.sign_temperature.fill_(t)
    return scales


def axis_scales(est: np.ndarray, sd: np.ndarray, y: np.ndarray, mu: np.ndarray, p2: np.ndarray,
                 sign: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(scales (D,), their mean squared errors (D,)): per axis the variance scale of frame estimates est with sds sd
    (N, D) whose shrinkage to the prior (mean mu, variance p2 (D,)), times each frame's sign (N,) it is scored
    with (1 where not given), is nearest the labels y (N, D)."""
    sign = np.ones(len(est)) if sign is None else sign
    lo, hi = (math.log(v) for v in AXIS_SCALE_RANGE)
    scales, errs = np.empty(len(mu)), np.empty(len(mu))
    for k in range(len(mu)):
        def mse(log_scale: np.ndarray, k=k) -> np.ndarray:
            w = p2[k] / (p2[k] + np.exp(log_scale)[:, None] * sd[None, :, k] ** 2)
            return ((sign * (mu[k] + w * (est[None, :, k] - mu[k])) - y[None, :, k]) ** 2).mean(axis=1)

        grid = np.linspace(lo, hi, AXIS_SCALE_POINTS)
        best = grid[len(grid) - 1 - np.argmin(mse(grid)[::-1])]  # of equal errors, the most prior-ward
        step = grid[1] - grid[0]
        fine = np.linspace(max(lo, best - step), min(hi, best + step), AXIS_SCALE_POINTS)
        errs_fine = mse(fine)
        scales[k], errs[k] = math.exp(fine[np.argmin(errs_fine)]), errs_fine.min()
    return scales, errs
