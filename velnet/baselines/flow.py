"""Two-frame optical flow (OpenCV DIS) and an ego-motion fit over a grid of regions (seed 002).

The fit models the flow of each region as translation (tx, ty), rotation about the optical
axis (r) and scaling (s) about the image centre:  u = tx + s x - r y,  v = ty + s y + r x,
by least squares; regions far from the fit (large residual) flag independently moving content.
`ground_plane_speed_mps` turns the vertical DIS flow of ground rows into metres (depth Z = f h / y
for a ground row y px below the horizon); it is kept as the weaker reference that the
benchmark measures. Metric speed itself comes from `ground_vo`: direct alignment of the whole
ground plane between the frames, which holds where DIS loses the fast near ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from data_tools.camera import Camera
from data_tools.metrics import to_gray_255


@dataclass
class EgoMotion:
    """Least-squares ego-motion of a flow field: px/frame translation, rad/frame rotation, 1/frame scale."""

    tx: float
    ty: float
    rotation: float
    scale: float
    residual_px: np.ndarray  # (gy, gx) mean residual per region


def dense_flow(frame1: np.ndarray, frame2: np.ndarray) -> np.ndarray:
    """Dense flow (H, W, 2) in px from frame1 to frame2 with OpenCV's DIS (medium preset)."""
    import cv2

    a = np.clip(to_gray_255(frame1), 0, 255).astype(np.uint8)
    b = np.clip(to_gray_255(frame2), 0, 255).astype(np.uint8)
    if a.shape != b.shape:
        raise ValueError(f"frames differ in size: {a.shape[::-1]} vs {b.shape[::-1]}")
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    if min(a.shape) < 96:
        dis.setFinestScale(0)
    return dis.calc(a, b, None)


def fit_ego_motion(flow: np.ndarray, grid: int = 8, centre: tuple[float, float] | None = None) -> EgoMotion:
    """Fit translation, rotation about the optical axis and scaling to the mean flow of grid x grid regions."""
    h, w, _ = flow.shape
    cx, cy = centre if centre is not None else (w / 2, h / 2)
    ys = np.linspace(0, h, grid + 1).astype(int)
    xs = np.linspace(0, w, grid + 1).astype(int)
    rows, rhs, pos = [], [], []
    for i in range(grid):
        for j in range(grid):
            f = flow[ys[i]:ys[i + 1], xs[j]:xs[j + 1]].reshape(-1, 2)
            if len(f) == 0:
                continue
            u, v = np.median(f, axis=0)
            x = 0.5 * (xs[j] + xs[j + 1]) - cx
            y = 0.5 * (ys[i] + ys[i + 1]) - cy
            rows += [[1, 0, -y, x], [0, 1, x, y]]
            rhs += [u, v]
            pos.append((i, j, x, y, u, v))
    A, b = np.array(rows, float), np.array(rhs, float)
    p, *_ = np.linalg.lstsq(A, b, rcond=None)
    res = np.zeros((grid, grid))
    for i, j, x, y, u, v in pos:
        pu, pv = p[0] - p[2] * y + p[3] * x, p[1] + p[2] * x + p[3] * y
        res[i, j] = math.hypot(u - pu, v - pv)
    return EgoMotion(float(p[0]), float(p[1]), float(p[2]), float(p[3]), res)


def ego_flow(em: EgoMotion, shape_hw: tuple[int, int]) -> np.ndarray:
    """The fitted ego-motion's flow field (H, W, 2)."""
    h, w = shape_hw
    y, x = np.mgrid[0:h, 0:w].astype(float)
    x -= w / 2
    y -= h / 2
    return np.stack([em.tx - em.rotation * y + em.scale * x, em.ty + em.rotation * x + em.scale * y], axis=-1)


def ground_plane_speed_mps(flow: np.ndarray, camera: Camera, band: tuple[float, float] = (0.05, 0.3)) -> float:
    """Forward speed (m/s) from the vertical flow of ground pixels in the central lower image.

    Uses rows between `band` fractions of the distance from the horizon to the bottom edge and
    the middle half of the columns (where the road usually is); the median over pixels is robust
    to the odd object standing on the ground.
    """
    h, w, _ = flow.shape
    camera = camera.at_size(w, h)
    f, pitch_deg, camera_height_m, dt_s = camera.focal_px, camera.pitch_deg, camera.height_m, camera.frame_interval_s
    horizon = h / 2 - f * math.tan(math.radians(pitch_deg))
    r0 = int(horizon + band[0] * (h - horizon))
    r1 = int(horizon + band[1] * (h - horizon))
    if r1 <= r0 + 1:
        return float("nan")
    ys = np.arange(r0, r1) + 0.5 - horizon  # px below the horizon
    dy = flow[r0:r1, w // 4: 3 * w // 4, 1]
    y = ys[:, None]
    y2 = y + dy
    ok = (y > 1) & (y2 > 1)
    travel = f * camera_height_m * (1.0 / y - 1.0 / np.where(ok, y2, np.nan))
    vals = travel[ok & np.isfinite(travel)]
    if vals.size == 0:
        return float("nan")
    return float(np.median(vals) / dt_s)


def flow_speed_mps(frame1: np.ndarray, frame2: np.ndarray, camera: Camera, reverse: bool = False) -> dict:
    """Metric speed (m/s) between two frames by direct ground-plane alignment, plus the DIS ego-motion fit.

    `speed_mps` is None with a `reason` when the pair cannot be measured (no ground texture, no
    ground in view, no clear alignment); the camera moves forward (`reverse` also searches backward travel).
    """
    from .ground_vo import ground_plane_motion

    gm = ground_plane_motion(frame1, frame2, camera, reverse)
    em = fit_ego_motion(dense_flow(frame1, frame2))
    return {"speed_mps": gm.speed_mps, "confidence": gm.confidence, "reason": gm.reason,
            "forward_m": gm.forward_m, "lateral_m": gm.lateral_m, "yaw_rad": gm.yaw_rad,
            "method": "ground_plane_direct", "tx_px": em.tx, "ty_px": em.ty, "rotation_rad": em.rotation,
            "scale": em.scale, "max_region_residual_px": float(em.residual_px.max())}
