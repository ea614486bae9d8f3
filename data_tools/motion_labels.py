"""Dense labels of a frame: its motion field over the exposure and its depth, exact from the caster and trajectory.

Format (one file a frame, beside the image): `motion/NNNN_NNNN.npy`, a NumPy array of float16, shape (3, H, W):
  0: du_px, 1: dv_px -- the image displacement, exposure start to exposure end, of the surface point seen at the
     pixel's centre at mid-exposure (the frame time);
  2: depth_m -- that point's depth along the optical axis; +inf for the sky (where du, dv are the far point's,
     which only rotation moves).
64x64 px is 24,704 bytes. A rolling shutter's row r is displaced over its own exposure window (centred at its
row time); its point is the one seen at the frame time, which differs from the row time's by a second-order
amount. With blur_speed_scale the window is the path time the exposure integrates over (data_tools.exposure).
A frame with no exposure has a zero field.
"""

from __future__ import annotations

import io

import numpy as np

from .camera import Camera
from .exposure import T0_S
from .frame_model import (
    SequenceContext,
    blur_speed_scale,
    centre_cast,
    exposure_and_gain,
    ray_dirs,
    row_times_s,
)
from .presets import RenderConfig
from .raycast import SKY

MOTION_DIR = "motion"
LABEL_DTYPE = np.float16
CHANNELS = ("du_px", "dv_px", "depth_m")


def motion_labels(cfg: RenderConfig, ctx: SequenceContext, frame: int) -> np.ndarray:
    """Frame `frame` of sequence ctx's dense labels: (3, H, W) float16 of du_px, dv_px, depth_m (see module doc)."""
    cam = Camera.from_render_config(cfg)
    dirs = ray_dirs(cam, (0.5, 0.5))
    t_s = T0_S + frame / cfg.frame_rate_hz
    centre = centre_cast(ctx, cfg, cam, dirs, t_s)
    exposure_s, _ = exposure_and_gain(ctx, cfg, cam, centre)
    scale = blur_speed_scale(cfg, ctx, frame, t_s)  # path time, as the exposure integral takes it
    field = exposure_field_px(centre.points(), cam, ctx.trajectory, t_s, exposure_s * scale,
                              row_times_s(cam.height_px, cfg.readout_s * scale))
    depth = np.where(centre.obj == SKY, np.inf, centre.t_m * dirs[..., 2])
    return np.concatenate([field, depth[None]]).astype(LABEL_DTYPE)


def exposure_field_px(points_w: np.ndarray, cam: Camera, traj, t_s: float, exposure_s: float,
                      row_offsets_s: np.ndarray) -> np.ndarray:
    """Displacement (2, H, W) in px of world points (H, W, 3) from t - e/2 to t + e/2, t = t_s + row r's offset."""
    H, W, _ = points_w.shape
    out = np.zeros((2, H, W))
    if exposure_s <= 0:
        return out
    for r in range(H):
        uv = []
        ok = np.ones(W, dtype=bool)
        for t in (t_s + row_offsets_s[r] - exposure_s / 2, t_s + row_offsets_s[r] + exposure_s / 2):
            R, p = traj.pose(t)
            Xc = (points_w[r] - p) @ R
            ok &= Xc[:, 2] > 0.05
            uv.append(cam.project(np.where(ok[:, None], Xc, 1.0)))
        out[:, r, ok] = (uv[1][ok] - uv[0][ok]).T
    return out


def label_bytes(labels: np.ndarray) -> bytes:
    """The .npy bytes of a (3, H, W) label array (deterministic: no pickling, fixed header)."""
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(labels, dtype=LABEL_DTYPE), allow_pickle=False)
    return buf.getvalue()


def read_motion_labels(path, shape_hw: tuple[int, int] | None = None) -> np.ndarray:
    """A frame's dense labels (3, H, W) float32 from its .npy file, read as a bounded regular file (a FIFO or a huge
    file is refused, not waited on or loaded); its header is checked before its data: float16 of shape (3, H, W), of
    (H, W) = shape_hw where given (its image's size). Anything else is refused in one line."""
    from .config import ConfigError, read_bounded
    from .limits import MAX_RENDER_PIXELS

    cap = 2 * len(CHANNELS) * MAX_RENDER_PIXELS + 4096  # the largest render's labels and the .npy header
    f = io.BytesIO(read_bounded(path, "motion label file", cap))
    try:
        version = np.lib.format.read_magic(f)
        shape, fortran, dtype = (np.lib.format.read_array_header_1_0(f) if version == (1, 0)
                                 else np.lib.format.read_array_header_2_0(f))
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: not a velnet motion label file ({' '.join(str(exc).split())[:100]})") from None
    if dtype != LABEL_DTYPE or len(shape) != 3 or shape[0] != len(CHANNELS) or fortran:
        raise ConfigError(f"{path}: motion labels must be float16 of shape (3, H, W), got {dtype} {shape}")
    if shape_hw is not None and tuple(shape[1:]) != tuple(shape_hw):
        raise ConfigError(f"{path}: motion labels of {shape[2]}x{shape[1]} px for an image of {shape_hw[1]}x"
                          f"{shape_hw[0]} px")
    need = int(np.prod(shape)) * np.dtype(LABEL_DTYPE).itemsize
    data = f.read()
    if len(data) != need:
        raise ConfigError(f"{path}: motion label file holds {len(data)} bytes of data, its header says {need}")
    arr = np.frombuffer(data, dtype=LABEL_DTYPE).reshape(shape).astype(np.float32)
    if not np.isfinite(arr[:2]).all() or np.isnan(arr[2]).any() or (arr[2] <= 0).any():
        raise ConfigError(f"{path}: motion labels must have a finite field and a positive depth (+inf only for the "
                          "sky); this file holds NaN, inf or non-positive values")
    return arr
