"""Single-image ego-speed from ground blur when the texture is unknown: the blind maximum-likelihood reader.

It maximises the Whittle likelihood of data_tools.whittle over the speed V and the nuisance parameters (the
texture's slope, each patch's amplitude, and the frame's noise variance, which a real image does not state): for
each speed on a grid the nuisance parameters are fitted (L-BFGS with the analytic gradient, warm-started from the
previous speed), which gives the profile likelihood of V on a coarse grid; Brent's method refines its best point. A frame is
unmeasurable only where that profile has no clear maximum: a blur is no more likely than none (the likelihood-ratio
statistic against V = 0 under MIN_LR), the maximum sits at the search's edge, or there is no ground to read.

Status: in its own model (periodograms drawn from the Whittle law) it reaches the blind bound (tests/test_whittle.py);
on renders it reads long blurs too long (`python -m benchmarks.blind_bound`; docs/baselines.md, "The blind bound"),
so the study's blind reader (`single_image_blind_ml`, `velnet blur-speed --method whittle`) is the ground-grid
reader of velnet.baselines.ground_grid_blur; this one stays as the benchmarks' reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from data_tools.camera import Camera
from data_tools.metrics import to_gray_255
from data_tools.whittle import Profile, ground_patches, periodograms

from . import check_image_size

COARSE_STEP_MPS = 0.5  # the profile's coarse grid; Brent refines around its best point
MAX_SPEED_MPS = 40.0
MIN_LR = 6.63  # 2 x log-likelihood ratio against no blur: the 99 % point of chi-square with one degree of freedom


@dataclass
class WhittleBlur:
    """Blind ML estimate: speed m/s (None if unmeasurable, reason says why), the likelihood ratio against no blur,
    the texture slope fitted, and the patches read."""

    speed_mps: float | None
    lr: float
    beta: float
    n_patches: int
    reason: str | None = None


def speed_from_profile(prof: Profile, max_speed_mps: float = MAX_SPEED_MPS) -> WhittleBlur:
    """The blind ML speed of one frame's profile likelihood: a coarse grid of speeds (each warm-started from the
    last), then bounded Brent on the profile around its best point; unmeasurable where it has no clear maximum."""
    from scipy.optimize import minimize_scalar

    n_p = len(prof.patches)
    none, x = prof.fit(0.0)
    grid = np.arange(COARSE_STEP_MPS, max_speed_mps + 1e-9, COARSE_STEP_MPS)
    nll, xs = np.empty(len(grid)), []
    for k, v in enumerate(grid):
        nll[k], x = prof.fit(float(v), x)
        xs.append(x)
    j = int(np.argmin(nll))
    if j == len(grid) - 1:
        return WhittleBlur(None, 2.0 * (none - nll[j]), float(xs[j][0]), n_p,
                           f"no clear maximum: the likelihood still rises at the search's edge ({max_speed_mps:g} m/s)")
    lo, hi = grid[max(j - 1, 0)] if j > 0 else 0.0, grid[j + 1]
    best = minimize_scalar(lambda v: prof.fit(float(v), xs[j])[0], bounds=(lo, hi), method="bounded",
                           options={"xatol": 1e-4 * max(grid[j], 1.0)})
    v, fun = float(best.x), min(float(best.fun), float(nll[j]))
    lr = 2.0 * (none - fun)
    if lr < MIN_LR:
        return WhittleBlur(None, lr, float(xs[j][0]), n_p, f"no clear maximum: a blur is no more likely than none "
                                                           f"(2 log-likelihood ratio {lr:.1f} < {MIN_LR})")
    return WhittleBlur(v if best.fun <= nll[j] else float(grid[j]), lr, float(xs[j][0]), n_p)


def whittle_blur_speed(image: np.ndarray, camera: Camera, max_speed_mps: float = MAX_SPEED_MPS) -> WhittleBlur:
    """Blind ML speed (m/s) of one (H, W[, C]) image taken by `camera` (its exposure set) from its ground's blur."""
    if not (math.isfinite(camera.exposure_s) and camera.exposure_s > 0):
        return WhittleBlur(None, 0.0, math.nan, 0, "no exposure: a zero-length shutter carries no blur")
    gray = to_gray_255(image)
    h, w = gray.shape
    check_image_size(w, h, "blind ground blur estimation")
    camera = camera.at_size(w, h)
    patches = ground_patches(camera)
    if len(patches) == 0:
        return WhittleBlur(None, 0.0, math.nan, 0, "no ground patch below the horizon")
    return speed_from_profile(Profile(periodograms(gray, patches), patches), max_speed_mps)
