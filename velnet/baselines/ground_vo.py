"""Two-frame metric ego-speed by direct alignment of the ground plane (known camera height, pitch, focal).

A ground point X1 (camera-1 frame: x right, y down, z forward) satisfies n.X1 = h, with n the
downward unit normal (0, cos p, sin p) for a camera pitched down by p and h its height. After the
camera moves by c (camera-1 frame) and turns by R, the point is X2 = R (X1 - c), so ground pixels
map between the frames through the homography  H = K R (I - c n^T / h) K^-1.  Every ground
pixel takes part, so there is no feature to lose at high speed: the forward travel D, lateral
shift L and yaw psi are found by a coarse search over D (the whole 0-40 m/s range at once,
forward, or backwards too on request) and a local refinement of (D, L, psi), minimising the robust photometric error
between frame 1 and frame 2 warped back onto it. Pixels that do not fit the ground model
(cars, poles, facades, independently moving objects) are outliers the trimmed error ignores,
which is seed 002's residual test in photometric form.

A pair is reported as unmeasurable, never as a number, when the ground has too little texture,
too few ground pixels stay in view, or the error minimum is not clearly below the rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from data_tools.camera import Camera
from data_tools.metrics import to_gray_255

MAX_SPEED_MPS = 40.0
MIN_GROUND_PX = 60
MIN_TEXTURE = 0.8  # grey levels: mean gradient over the ground below this is blank
MIN_CONFIDENCE = 0.15
TRIM = 0.95  # the best 95 % of pixel errors count: off-ground outliers out, lane markings in


@dataclass
class GroundMotion:
    """Result of a two-frame ground-plane alignment: metres per frame, radians, and a confidence in [0, 1]."""

    speed_mps: float | None
    forward_m: float
    lateral_m: float
    yaw_rad: float
    confidence: float
    n_ground_px: int
    reason: str | None = None


def ground_normal(pitch_deg: float) -> np.ndarray:
    """Downward unit normal of the ground in the camera frame of a camera pitched down by pitch_deg."""
    p = math.radians(pitch_deg)
    return np.array([0.0, math.cos(p), math.sin(p)])


def ground_homography(K: np.ndarray, normal: np.ndarray, height_m: float, forward_m: float, lateral_m: float,
                      yaw_rad: float, pitch_deg: float) -> np.ndarray:
    """Homography taking frame-1 ground pixels to frame 2 for a move of forward/lateral metres and a yaw turn."""
    p = math.radians(pitch_deg)
    fwd = np.array([0.0, -math.sin(p), math.cos(p)])  # world forward in the camera frame
    c = forward_m * fwd + lateral_m * np.array([1.0, 0.0, 0.0])
    up = -normal
    # Rotation of the camera about the world vertical (Rodrigues), applied as X2 = R^T (X1 - c).
    ux = np.array([[0, -up[2], up[1]], [up[2], 0, -up[0]], [-up[1], up[0], 0]])
    R = np.eye(3) + math.sin(yaw_rad) * ux + (1 - math.cos(yaw_rad)) * ux @ ux
    return K @ R.T @ (np.eye(3) - np.outer(c, normal) / height_m) @ np.linalg.inv(K)


def _sample(img: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear samples of img at pixel-centre coordinates (x, y) and which lie inside it."""
    h, w = img.shape
    ok = (x >= 0.5) & (x <= w - 0.5) & (y >= 0.5) & (y <= h - 0.5)
    vals = ndimage.map_coordinates(img, [y - 0.5, x - 0.5], order=1, mode="nearest")
    return vals, ok


class GroundAligner:
    """Photometric error of the ground under candidate motions, for one pair of frames."""

    def __init__(self, frame1, frame2, dt_s: float, camera_height_m: float, focal_px: float, pitch_deg: float,
                 max_depth_m: float = 60.0, smooth_px: float | None = None):
        if smooth_px is None:  # about 0.7 px at 64 px wide, growing with resolution against sensor noise
            smooth_px = 0.7 * math.sqrt(max(np.shape(frame1)[1], 1) / 64)
        g1 = ndimage.gaussian_filter(to_gray_255(frame1), smooth_px)
        g2 = ndimage.gaussian_filter(to_gray_255(frame2), smooth_px)
        if g1.shape != g2.shape:
            raise ValueError(f"frames differ in size: {g1.shape[::-1]} vs {g2.shape[::-1]}")
        h, w = g1.shape
        self.g1, self.g2, self.dt_s, self.h_m, self.pitch = g1, g2, dt_s, camera_height_m, pitch_deg
        self.K = Camera(w, h, focal_px).matrix()
        self.n = ground_normal(pitch_deg)
        ys, xs = np.mgrid[0:h, 0:w].astype(np.float64) + 0.5
        rays = np.stack([(xs - w / 2) / focal_px, (ys - h / 2) / focal_px, np.ones_like(xs)], axis=-1)
        down = rays @ self.n
        with np.errstate(divide="ignore"):
            depth = np.where(down > 1e-6, camera_height_m / down, np.inf)  # along z: rays have z = 1
        mask = np.isfinite(depth) & (depth < max_depth_m)
        grad = np.hypot(*np.gradient(g1))
        self.texture = float(grad[mask].mean()) if mask.any() else 0.0
        self.x, self.y = xs[mask], ys[mask]
        self.v1, self.v2 = g1[mask], g2[mask]
        self.n_ground = int(mask.sum())

    def _warp_errors(self, H: np.ndarray, src_vals: np.ndarray, dst_img: np.ndarray) -> np.ndarray:
        """|src - dst(H p)| for the ground pixels p of the source frame that land inside the destination."""
        p = H @ np.stack([self.x, self.y, np.ones_like(self.x)])
        z = p[2]
        front = z > 1e-6
        safe = np.where(front, z, 1.0)
        vals, ok = _sample(dst_img, np.where(front, p[0] / safe, -1e9), np.where(front, p[1] / safe, -1e9))
        ok &= front
        return np.abs(vals[ok] - src_vals[ok])

    def error(self, forward_m: float, lateral_m: float = 0.0, yaw_rad: float = 0.0) -> tuple[float, float]:
        """(trimmed mean absolute grey error, fraction of ground pixels in view) of one motion, both ways.

        Frame 1's ground is warped into frame 2 and frame 2's back into frame 1: moving forward,
        the near ground of frame 1 leaves the view, but all of frame 2's ground is still in frame 1,
        so the compared set, and with it the error's meaning, stays the same across candidates.
        """
        H = ground_homography(self.K, self.n, self.h_m, forward_m, lateral_m, yaw_rad, self.pitch)
        e = np.concatenate([self._warp_errors(H, self.v1, self.g2),
                            self._warp_errors(np.linalg.inv(H), self.v2, self.g1)])
        k = len(e)
        if k < 2 * MIN_GROUND_PX:
            return float("inf"), k / max(2 * self.n_ground, 1)
        e = np.sort(e)
        return float(e[: max(1, int(TRIM * k))].mean()), k / (2 * self.n_ground)


def ground_plane_motion(frame1, frame2, camera: Camera, reverse: bool = False) -> GroundMotion:
    """Metric ego-motion between two frames of `camera` (frame_interval_s apart) from the ground plane, or why not.

    A vehicle camera moves forward, and the search covers 0 to MAX_SPEED_MPS forward only: at 20-30 m/s a
    backward move can fit slightly better than the true forward travel D (in the failing pairs the two
    summed to ~3.1 m, where periodic ground structure lines up again), so a both-ways search picks it
    (benchmarks.ego_speed, 64 px: 90th-percentile error 50 % both ways, 6 % forward only).
    `reverse=True` searches backwards too.
    """
    h, w = np.shape(frame1)[:2]
    camera = camera.at_size(w, h)
    dt_s = camera.frame_interval_s
    al = GroundAligner(frame1, frame2, dt_s, camera.height_m, camera.focal_px, camera.pitch_deg)
    if al.n_ground < MIN_GROUND_PX:
        return GroundMotion(None, 0, 0, 0, 0.0, al.n_ground, "too little ground in view")
    if al.texture < MIN_TEXTURE:
        return GroundMotion(None, 0, 0, 0, 0.0, al.n_ground, f"ground has no texture (mean gradient "
                            f"{al.texture:.2f} grey levels)")
    d_max = MAX_SPEED_MPS * dt_s
    grid = np.linspace(-d_max, d_max, 161) if reverse else np.linspace(-d_max / 40, d_max, 82)
    errs = np.array([al.error(d)[0] for d in grid])
    if not np.isfinite(errs).any():
        return GroundMotion(None, 0, 0, 0, 0.0, al.n_ground, "the ground leaves the view at every candidate motion")
    i = int(np.nanargmin(np.where(np.isfinite(errs), errs, np.nan)))
    best = (grid[i], 0.0, 0.0)
    e_best = errs[i]
    # Local refinement of (forward, lateral, yaw) by shrinking coordinate steps.
    steps = [grid[1] - grid[0], 0.1 * max(abs(best[0]), 0.2), math.radians(1.0)]
    for _ in range(6):
        improved = False
        for dim in range(3):
            for sgn in (-1, 1):
                cand = list(best)
                cand[dim] += sgn * steps[dim]
                e = al.error(*cand)[0]
                if e < e_best:
                    best, e_best, improved = tuple(cand), e, True
        if not improved:
            steps = [s / 2 for s in steps]
    fine = np.linspace(best[0] - steps[0] * 2, best[0] + steps[0] * 2, 9)
    fe = np.array([al.error(d, best[1], best[2])[0] for d in fine])
    j = int(np.argmin(fe))
    if 0 < j < len(fine) - 1 and np.isfinite(fe[j - 1:j + 2]).all():
        a, b, c = fe[j - 1], fe[j], fe[j + 1]
        den = a - 2 * b + c
        off = 0.5 * (a - c) / den if den > 0 else 0.0
        forward = float(fine[j] + np.clip(off, -1, 1) * (fine[1] - fine[0]))
    else:
        forward = float(fine[j])
    finite = errs[np.isfinite(errs)]
    typical = float(np.median(finite))
    confidence = float(np.clip(1 - min(e_best, fe[j]) / max(typical, 1e-9), 0, 1))
    _, in_view = al.error(forward, best[1], best[2])
    speed = math.hypot(forward, best[1]) / dt_s
    if confidence < MIN_CONFIDENCE:
        return GroundMotion(None, forward, best[1], best[2], confidence, al.n_ground,
                            f"no clear alignment of the ground (confidence {confidence:.2f})")
    if in_view < 0.1:
        return GroundMotion(None, forward, best[1], best[2], confidence, al.n_ground,
                            "too little of the ground stays in view between the frames")
    return GroundMotion(speed, forward, best[1], best[2], confidence, al.n_ground)
