"""The one camera: a pinhole on a vehicle mount with a shutter, used by the renderer, the baselines and predict.

Camera frame (KITTI): x right, y down, z forward; the principal point is the image centre and pixel
centres sit at +0.5. Blur in pixels scales with focal_px x exposure_s, so both travel together.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .config import ConfigError
from .poses import focal_from_fov_px

# velnet's render camera, which stands for KITTI's: 80° horizontal field of view, 1.65 m high,
# pitched down 2°, 10 frames per second.
FOV_DEG = 80.0
HEIGHT_M = 1.65
PITCH_DEG = 2.0
FRAME_INTERVAL_S = 0.1


def ground_normal(pitch_deg: float) -> np.ndarray:
    """Downward unit normal (3,) of the ground in the camera frame of a camera pitched down by pitch_deg."""
    p = math.radians(pitch_deg)
    return np.array([0.0, math.cos(p), math.sin(p)])


@dataclass(frozen=True)
class Camera:
    """Image size (px), focal length (px), mount height (m) and downward pitch (deg), exposure and frame interval (s)."""

    width_px: int
    height_px: int
    focal_px: float
    height_m: float = HEIGHT_M
    pitch_deg: float = PITCH_DEG
    exposure_s: float = 0.0
    frame_interval_s: float = FRAME_INTERVAL_S

    @classmethod
    def from_fov(cls, width_px: int, height_px: int, fov_deg: float = FOV_DEG, **kw) -> Camera:
        """A camera whose focal length follows from its horizontal field of view."""
        return cls(int(width_px), int(height_px), focal_from_fov_px(width_px, fov_deg), **kw)

    @classmethod
    def from_render_config(cls, rc) -> Camera:
        """The camera a RenderConfig renders with."""
        return cls.from_fov(rc.width, rc.height, rc.fov_deg, height_m=rc.camera_height_m, pitch_deg=rc.pitch_deg,
                            exposure_s=rc.exposure_s, frame_interval_s=1.0 / rc.frame_rate_hz)

    def at_size(self, width_px: int, height_px: int) -> Camera:
        """The same camera with its image resized to width_px x height_px (the focal length scales with the width)."""
        if (width_px, height_px) == (self.width_px, self.height_px):
            return self
        return replace(self, width_px=int(width_px), height_px=int(height_px),
                       focal_px=self.focal_px * width_px / self.width_px)

    def with_exposure(self, exposure_s: float) -> Camera:
        """The same camera with another exposure."""
        return replace(self, exposure_s=float(exposure_s))

    def validate(self) -> None:
        """Refuse non-finite or unphysical values, naming the field."""
        for name in ("focal_px", "height_m", "pitch_deg", "exposure_s", "frame_interval_s"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"camera {name} must be a finite number, got {getattr(self, name)}")
        if self.width_px < 1 or self.height_px < 1:
            raise ConfigError(f"camera size must be positive, got {self.width_px}x{self.height_px}")
        # Bounds wide enough for any real camera, narrow enough that the geometry stays well conditioned
        # (a focal length of 1e-300 px makes the ground-plane homography singular).
        lo_f, hi_f = 0.01 * self.width_px, 1000.0 * self.width_px  # fields of view from ~179° to ~0.06°
        if not lo_f <= self.focal_px <= hi_f:
            raise ConfigError(f"camera focal_px must be in [{lo_f:g}, {hi_f:g}] for a {self.width_px} px wide image, "
                              f"got {self.focal_px:g}")
        if not 0.01 <= self.height_m <= 1000:
            raise ConfigError(f"camera height_m must be in [0.01, 1000] m, got {self.height_m:g}")
        if not -60 <= self.pitch_deg <= 60:
            raise ConfigError(f"camera pitch_deg must be in [-60, 60], got {self.pitch_deg}")
        if not 0 <= self.exposure_s <= 10 or not 0 < self.frame_interval_s <= 3600:
            raise ConfigError("camera exposure_s must be in [0, 10] s and frame_interval_s in (0, 3600] s")

    def matrix(self) -> np.ndarray:
        """The intrinsic matrix K (3, 3)."""
        return np.array([[self.focal_px, 0, self.width_px / 2], [0, self.focal_px, self.height_px / 2], [0, 0, 1.0]])

    def ray_dirs(self, offset_px: tuple[float, float] = (0.5, 0.5)) -> np.ndarray:
        """Unit ray directions (H, W, 3) in the camera frame; `offset_px` is where in each pixel the ray passes."""
        f = self.focal_px
        u = (np.arange(self.width_px) + offset_px[0] - self.width_px / 2) / f
        v = (np.arange(self.height_px) + offset_px[1] - self.height_px / 2) / f
        d = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((1, 1))), axis=-1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def ground_depth_m(self, u_px: np.ndarray, v_px: np.ndarray) -> np.ndarray:
        """Depth Z (m, along the optical axis) of the flat ground at pixel coordinates (u, v); inf above the horizon.

        The camera stands height_m above the ground, pitched down by pitch_deg, unrolled.
        """
        _, v = np.broadcast_arrays(np.asarray(u_px, np.float64), np.asarray(v_px, np.float64))
        th = np.radians(self.pitch_deg)
        y = (v - self.height_px / 2) / self.focal_px
        den = np.cos(th) * y + np.sin(th)
        with np.errstate(divide="ignore"):
            return np.where(den > 1e-9, self.height_m / np.maximum(den, 1e-9), np.inf)

    def motion_field_px_per_s(self, u_px: np.ndarray, v_px: np.ndarray, depth_m: np.ndarray, v_mps,
                              w_rps) -> tuple[np.ndarray, np.ndarray]:
        """Image velocity (du/dt, dv/dt) in px/s of static points at (u, v) and depth Z under ego-motion.

        v_mps (3,) and w_rps (3,) are the camera-frame velocity and angular velocity (the labels' vx..vz and
        wx..wz, the latter in rad/s): a static point moves as dX/dt = -v - w x X in the camera frame.
        """
        f = self.focal_px
        x = (np.asarray(u_px, np.float64) - self.width_px / 2) / f
        y = (np.asarray(v_px, np.float64) - self.height_px / 2) / f
        inv = 1.0 / np.asarray(depth_m, np.float64)
        (vx, vy, vz), (wx, wy, wz) = v_mps, w_rps
        xd = (-vx + x * vz) * inv + x * y * wx - (1 + x ** 2) * wy + y * wz
        yd = (-vy + y * vz) * inv + (1 + y ** 2) * wx - x * y * wy - x * wz
        return f * xd, f * yd

    def project(self, X_cam: np.ndarray) -> np.ndarray:
        """Pixel coordinates (..., 2) of camera-frame points (..., 3)."""
        f = self.focal_px
        z = X_cam[..., 2]
        return np.stack([f * X_cam[..., 0] / z + self.width_px / 2, f * X_cam[..., 1] / z + self.height_px / 2],
                        axis=-1)
