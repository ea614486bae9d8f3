"""Single-image blur speed from a bird's-eye view of the near ground, the texture unknown: the ground-grid reader.

It maximises the ground-grid model's likelihood (data_tools.ground_grid, whose doc says what it models) over the
blur speed and the nuisance parameters, searching MIN_SPEED_MPS-MAX_SPEED_MPS; a maximum at either end is no
reading, and nor is one whose own bound exceeds MAX_OWN_BOUND_REL of the speed read (no clear maximum). An image
over the model's design height (128 px) is resized to it first; one of 64-128 px is read as it is (its grid the
same ground, coarser); one under 64 px is refused. Measured by `python -m benchmarks.blind_bev`
(docs/baselines.md, "The blind bound").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from data_tools.ground_grid import design_frame, frame_profile, grid_spacing_m

MIN_SPEED_MPS, MAX_SPEED_MPS = 1.0, 40.0  # the search's floor and top
# A maximum whose likelihood's bound is wider than the speed itself says nothing of it: at 64 px the 36 frames of
# kitti_camera_c0 (0.37 px of blur, median) it read had bounds of 218x their reads (median) and an MAE of 14.3 m/s
# against the mean speed's 5.3 (reports/exp11_bound at 6d54824), while on the blurred rungs this veto takes 1-9
# reads of 24-158 and none of 128 px's 487.
MAX_OWN_BOUND_REL = 1.0


@dataclass
class GridBlur:
    """Ground-grid estimate: speed m/s (None if unmeasurable, reason says why) and this likelihood's Cramer-Rao
    bound at it (m/s, the estimate's standard error were the reader efficient)."""

    speed_mps: float | None
    crb_mps: float | None
    reason: str = ""


def ground_grid_blur_speed(image: np.ndarray, camera, tone: str = "gamma", samples_per_px: int = 4,
                           lod_bias: float = 0.0) -> GridBlur:
    """The blur speed (m/s) of one display image (H, W, 3) in grey levels 0-255 with its camera (its exposure_s the
    image's); ValueError for an image under MIN_HEIGHT_PX high or a camera without an exposure."""
    if not camera.exposure_s > 0:
        raise ValueError("the ground-grid reader needs the image's exposure time (> 0 s)")
    gray, camera = design_frame(image, camera, tone)
    spacing = grid_spacing_m(camera)
    if not math.isfinite(spacing):
        return GridBlur(None, None, "no ground below the horizon at the bottom row")
    profile = frame_profile(gray, camera, spacing, samples_per_px=samples_per_px, lod_bias=lod_bias)
    r = profile.read(min_mps=MIN_SPEED_MPS, max_mps=MAX_SPEED_MPS)
    if r.at_top:
        return GridBlur(None, None, f"the likelihood's maximum is at the search's top ({MAX_SPEED_MPS:g} m/s)")
    if r.at_floor:
        # A sharp frame reads here, and so does faint blur the model does not tell from the texture's own
        # low-pass (a box under about 6-8 px at 128 px, docs/baselines.md): no speed, not the floor's.
        return GridBlur(None, None, f"no blur seen: the likelihood's maximum is at the search's floor "
                                    f"({MIN_SPEED_MPS:g} m/s)")
    crb = profile.crb_mps(r.speed_mps, r.density, r.nuisance)
    if not crb <= MAX_OWN_BOUND_REL * r.speed_mps:
        return GridBlur(None, crb, f"no clear maximum: the likelihood's bound there ({crb:.3g} m/s) is wider than "
                                   f"the speed it reads ({r.speed_mps:.3g} m/s)")
    return GridBlur(r.speed_mps, crb)
