"""Single-image ego-speed from motion blur on the ground plane (known camera height, pitch, focal, exposure).

With the camera's height, pitch and focal length known, every pixel below the horizon sees a
ground point whose depth follows from its row, so the image path that a forward move of D metres
draws at that pixel is predictable (the ground homography of `ground_vo`). During an exposure T
at speed V the camera moves D = V T and each ground pixel p is smeared along its radial direction
u_p (away from the focus of expansion) over a length L_p(V) that grows with V and with nearness.

The fit uses the signature of a uniform (box) blur rather than its size alone: a box of length L
turns the derivative along the blur into the difference of two sharp samples L apart,
d(q) = [S(q + L/2 u) - S(q - L/2 u)] / L, so the derivative taken L/2 before and L/2 after the
same pixel share the sharp sample S(p) with opposite signs. Their normalised correlation

    rho(V) = sum_p d(p - L_p(V)/2 u_p) d(p + L_p(V)/2 u_p) / (norms),   over ground pixels p,

is about -1/2 at the true speed for fine texture and near 0 at a wrong one, and every ground pixel
takes part with its own direction and length: one radial blur model, one unknown V, fitted to
the whole ground at once. The derivative is a one-pixel difference along u_p (its own negative
lobe sits at one pixel), so only lengths of at least MIN_BLUR_PX count. No learning and no fitted
constant: the inputs are the image, the camera and the exposure. A frame whose ground shows no
clear trough (too slow, too short an exposure, no texture) is reported as unmeasurable, never as
a number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from data_tools.camera import Camera
from data_tools.metrics import to_gray_255

from . import check_image_size
from .ground_vo import ground_homography, ground_normal

MAX_SPEED_MPS = 40.0
SPEED_STEP_MPS = 0.25
MIN_BLUR_PX = 2.0  # the one-pixel difference correlates with itself at a lag of 1 px
MAX_BLUR_FRAC = 0.25  # of the image height: longer paths reach far past the ground patch they describe
MIN_PIXELS = 40
MIN_TEXTURE = 1.0  # grey levels: mean one-pixel difference of the ground below this is blank
# -z of the deepest trough, z = rho sqrt(N). Neighbouring pixels are correlated, so z is not a standard normal
# where there is no blur: the threshold is set at a false-alarm rate on frames with no blur (about 4-6 %;
# the calibration is in docs/baselines.md).
MIN_CONFIDENCE = 6.0


@dataclass
class GroundBlur:
    """Single-image speed estimate: m/s (None if unmeasurable), trough depth rho, its z-score, pixels used."""

    speed_mps: float | None
    rho: float
    confidence: float
    n_pixels: int
    reason: str | None = None


def blur_paths(camera: Camera, xs: np.ndarray, ys: np.ndarray, travel_m: float) -> tuple[np.ndarray, np.ndarray,
                                                                                       np.ndarray]:
    """Exposure blur path of ground pixels (pixel-centre coords, (N,)) for a forward travel (m): centre, unit u, length px."""
    K, pitch_deg, camera_height_m = camera.matrix(), camera.pitch_deg, camera.height_m
    n = ground_normal(pitch_deg)
    p = np.stack([xs, ys, np.ones_like(xs)])
    ends = []
    for sign in (-0.5, 0.5):
        q = ground_homography(K, n, camera_height_m, sign * travel_m, 0.0, 0.0, pitch_deg) @ p
        ends.append(q[:2] / q[2])
    d = ends[1] - ends[0]
    length = np.hypot(d[0], d[1])
    u = d / np.maximum(length, 1e-12)
    return 0.5 * (ends[0] + ends[1]), u, length


def _diff(gray: np.ndarray, cx: np.ndarray, cy: np.ndarray, u: np.ndarray) -> np.ndarray:
    """One-pixel difference of gray along unit vectors u (2, N) at pixel-centre points (cx, cy)."""
    a = ndimage.map_coordinates(gray, [cy + 0.5 * u[1] - 0.5, cx + 0.5 * u[0] - 0.5], order=1, mode="nearest")
    b = ndimage.map_coordinates(gray, [cy - 0.5 * u[1] - 0.5, cx - 0.5 * u[0] - 0.5], order=1, mode="nearest")
    return a - b


def ground_blur_speed(image: np.ndarray, camera: Camera) -> GroundBlur:
    """Ego-speed (m/s) of one (H, W[, C]) image taken by `camera` from the radial box blur of its ground plane."""
    exposure_s = camera.exposure_s
    if not (math.isfinite(exposure_s) and exposure_s > 0):
        return GroundBlur(None, 0.0, 0.0, 0, "no exposure: a zero-length shutter carries no blur")
    gray = to_gray_255(image)
    h, w = gray.shape
    check_image_size(w, h, "ground blur estimation")
    camera = camera.at_size(w, h)
    focal_px, pitch_deg = camera.focal_px, camera.pitch_deg
    # Ground pixels: rows below the horizon (focal * tan(pitch) above the centre), two rows of margin.
    horizon = h / 2 - focal_px * math.tan(math.radians(pitch_deg))
    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    ground = yy > horizon + 2
    xs, ys = xx[ground], yy[ground]
    if len(xs) < MIN_PIXELS:
        return GroundBlur(None, 0.0, 0.0, int(len(xs)), "too little ground below the horizon")
    texture = np.abs(np.diff(gray, axis=1))[ground[:, 1:]].mean()
    if texture < MIN_TEXTURE:
        return GroundBlur(None, 0.0, 0.0, int(len(xs)), f"the ground has no texture (mean difference {texture:.2f})")
    best = (0.0, 0.0, 0, None)  # (z, rho, n, speed)
    max_len = MAX_BLUR_FRAC * h
    for v in np.arange(SPEED_STEP_MPS, MAX_SPEED_MPS + 1e-9, SPEED_STEP_MPS):
        c, u, length = blur_paths(camera, xs, ys, v * exposure_s)
        keep = (length >= MIN_BLUR_PX) & (length <= max_len)
        u_k, length_k, c_k = u[:, keep], length[keep], c[:, keep]
        # The same lag across the blur (u rotated by 90 degrees) is the image's own texture, which cancels.
        rho = []
        inside = np.ones(len(length_k), bool)
        for direction in (u_k, np.stack([-u_k[1], u_k[0]])):
            a_pts = c_k - 0.5 * length_k * direction
            b_pts = c_k + 0.5 * length_k * direction
            inside &= ((a_pts >= 0.5) & (a_pts <= [[w - 0.5], [h - 0.5]]) &
                       (b_pts >= 0.5) & (b_pts <= [[w - 0.5], [h - 0.5]])).all(axis=0)
        n = int(inside.sum())
        if n < MIN_PIXELS:
            continue
        for direction in (u_k, np.stack([-u_k[1], u_k[0]])):
            dk = direction[:, inside]
            half = 0.5 * length_k[inside] * dk
            da = _diff(gray, c_k[0, inside] - half[0], c_k[1, inside] - half[1], dk)
            db = _diff(gray, c_k[0, inside] + half[0], c_k[1, inside] + half[1], dk)
            rho.append(float((da * db).sum() / (math.sqrt((da * da).sum() * (db * db).sum()) + 1e-12)))
        rho = rho[0] - rho[1]
        z = rho * math.sqrt(n)
        if z < best[0]:
            best = (z, rho, n, float(v))
    z, rho, n, v = best
    if v is None or -z < MIN_CONFIDENCE:
        return GroundBlur(None, rho, -z, n, f"no clear blur trough on the ground (confidence {-z:.1f} < "
                                              f"{MIN_CONFIDENCE}): too slow, too short an exposure or no texture")
    return GroundBlur(v, rho, -z, n)
