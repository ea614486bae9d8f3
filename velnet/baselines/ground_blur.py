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

Under a turn the camera also rotates about the vertical during the exposure, and each ground pixel's
path bends (its ends are where the homography of travel and turn takes it at the start and the end
of the exposure). `search_yaw=True` fits the yaw rate with the speed: the speed search at no turn,
then speed and yaw rate together on a grid around that speed.
The box lies along each path's chord; a turn shifts every pixel by about focal x yaw over the
exposure, so the yaw-rate grid is spaced by YAW_STEP_PX of that shift and a rate whose shift stays
under a pixel is all but invisible. The blur is the same run forwards and backwards in time, so the
sign of the travel is not in one frame: the speed is a magnitude, the yaw rate is that of forward travel.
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
MAX_YAW_RATE_DPS = 60.0  # a hard turn of a car: 90 degrees in 1.5 s
YAW_STEP_PX = 0.25  # the yaw-rate grid's step, as the shift it makes at the image centre over the exposure
YAW_SPEED_FRAC = 0.2  # the joint search spans speeds within this fraction of the no-turn speed
MIN_TURN_GAIN = 3.0  # z by which a turn must deepen the no-turn trough to be reported


@dataclass
class GroundBlur:
    """Single-image estimate: speed m/s (None if unmeasurable), trough depth rho, its z-score, pixels used, and
    with search_yaw the yaw rate in deg/s (positive turning right, as the labels' yaw_rate_dps)."""

    speed_mps: float | None
    rho: float
    confidence: float
    n_pixels: int
    reason: str | None = None
    yaw_rate_dps: float | None = None


def blur_paths(camera: Camera, xs: np.ndarray, ys: np.ndarray, travel_m: float,
               turn_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exposure blur path of ground pixels (pixel-centre coords, (N,)) for a forward travel (m) and a turn to the
    right (rad) over the exposure: chord centre, unit u along the chord, chord length px."""
    K, pitch_deg, camera_height_m = camera.matrix(), camera.pitch_deg, camera.height_m
    n = ground_normal(pitch_deg)
    p = np.stack([xs, ys, np.ones_like(xs)])
    ends = []
    for sign in (-0.5, 0.5):
        # ground_homography turns about the upward normal: positive is a turn to the left
        q = ground_homography(K, n, camera_height_m, sign * travel_m, 0.0, -sign * turn_rad, pitch_deg) @ p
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


def _trough(gray: np.ndarray, camera: Camera, xs: np.ndarray, ys: np.ndarray, travel_m: float,
            turn_rad: float) -> tuple[float, float, int] | None:
    """(z, rho, pixels) of the box-blur signature for one travel (m) and turn (rad); None with too few pixels."""
    h, w = gray.shape
    c, u, length = blur_paths(camera, xs, ys, travel_m, turn_rad)
    keep = (length >= MIN_BLUR_PX) & (length <= MAX_BLUR_FRAC * h)
    u_k, length_k, c_k = u[:, keep], length[keep], c[:, keep]
    # The same lag across the blur (u rotated by 90 degrees) is the image's own texture, which cancels.
    directions = (u_k, np.stack([-u_k[1], u_k[0]]))
    inside = np.ones(len(length_k), bool)
    for direction in directions:
        a_pts = c_k - 0.5 * length_k * direction
        b_pts = c_k + 0.5 * length_k * direction
        inside &= ((a_pts >= 0.5) & (a_pts <= [[w - 0.5], [h - 0.5]]) &
                   (b_pts >= 0.5) & (b_pts <= [[w - 0.5], [h - 0.5]])).all(axis=0)
    n = int(inside.sum())
    if n < MIN_PIXELS:
        return None
    rho = []
    for direction in directions:
        dk = direction[:, inside]
        half = 0.5 * length_k[inside] * dk
        da = _diff(gray, c_k[0, inside] - half[0], c_k[1, inside] - half[1], dk)
        db = _diff(gray, c_k[0, inside] + half[0], c_k[1, inside] + half[1], dk)
        rho.append(float((da * db).sum() / (math.sqrt((da * da).sum() * (db * db).sum()) + 1e-12)))
    rho = rho[0] - rho[1]
    return rho * math.sqrt(n), rho, n


def ground_blur_speed(image: np.ndarray, camera: Camera, search_yaw: bool = False,
                      min_turn_gain: float = MIN_TURN_GAIN) -> GroundBlur:
    """Ego-speed (m/s) of one (H, W[, C]) image taken by `camera` from the radial box blur of its ground plane;
    with search_yaw the yaw rate (deg/s) too, kept where it deepens the trough by min_turn_gain in z."""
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
    scores: dict[tuple[float, float], tuple[float, float, int] | None] = {}

    def best_of(speeds, yaw_rates, by: int = 0) -> tuple[float, float, int, float | None, float]:
        """(z, rho, n, speed, yaw rate) of the deepest trough over speeds (m/s) x yaw rates (deg/s), deepest in
        z (by=0) or in rho (by=1)."""
        best = (0.0, 0.0, 0, None, 0.0)
        for yaw in yaw_rates:
            for v in speeds:
                key = (round(float(v), 9), round(float(yaw), 9))
                if key not in scores:
                    scores[key] = _trough(gray, camera, xs, ys, v * exposure_s, math.radians(yaw) * exposure_s)
                r = scores[key]
                if r is not None and r[by] < best[by]:
                    best = (*r, float(v), float(yaw))
        return best

    grid = np.arange(SPEED_STEP_MPS, MAX_SPEED_MPS + 1e-9, SPEED_STEP_MPS)
    best = best_of(grid, [0.0])
    # The turn is searched only where the speed is measured without it: a turn's extra freedom can lift a frame's
    # unclear trough over MIN_CONFIDENCE (on exp8's training frames it did so on 2 of 24, at 42-52 deg/s where the
    # labels turn under 2), so a turn never makes a frame measurable.
    if search_yaw and best[3] is not None and -best[0] >= MIN_CONFIDENCE:
        # A turn and a change of speed trade off along a ridge (a slower travel with more turn draws similar
        # paths), so speed and yaw rate are searched together around the no-turn speed: a grid of speeds within
        # YAW_SPEED_FRAC of it x yaw rates, then the speed's own step around the best. The pair is chosen by the
        # correlation, not its z: a turn lengthens every path, so more pixels pass MIN_BLUR_PX and
        # z = rho sqrt(n) would grow with |yaw| alone.
        step_dps = math.degrees(YAW_STEP_PX / (focal_px * exposure_s))
        k = int(MAX_YAW_RATE_DPS // step_dps)
        yaw_grid = np.arange(-k, k + 1) * step_dps
        v0 = best[3]
        coarse = grid[(np.abs(grid - v0) <= YAW_SPEED_FRAC * v0 + 1e-9) & (np.arange(len(grid)) % 2 == 0)]
        pair = best_of(coarse, yaw_grid, by=1)
        if pair[3] is not None:
            fine = grid[np.abs(grid - pair[3]) <= 1.5 * SPEED_STEP_MPS]
            pair = best_of(fine, [pair[4]], by=1)
            # A turn is reported only where it deepens the no-turn trough clearly (in z units), else 0: on a
            # frame that does not turn, the yaw-rate grid's best fits the texture's noise.
            if (best[1] - pair[1]) * math.sqrt(pair[2]) >= min_turn_gain:
                best = pair
    z, rho, n, v, yaw = best
    if v is None or -z < MIN_CONFIDENCE:
        return GroundBlur(None, rho, -z, n, f"no clear blur trough on the ground (confidence {-z:.1f} < "
                                              f"{MIN_CONFIDENCE}): too slow, too short an exposure or no texture")
    return GroundBlur(v, rho, -z, n, yaw_rate_dps=yaw if search_yaw else None)
