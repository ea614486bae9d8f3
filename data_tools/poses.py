"""Camera geometry: world-to-camera extrinsics, positions and velocities (the study's eq. 4), focal length."""

from __future__ import annotations

import math

import numpy as np


def focal_from_fov_px(width_px: float, fov_deg: float) -> float:
    """Focal length in px of a pinhole `width_px` wide with horizontal field of view `fov_deg`."""
    return 0.5 * width_px / math.tan(math.radians(fov_deg) / 2)


def _as_rt(extrinsics: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split (N, 4, 4) or (N, 3, 4) extrinsics into R (N, 3, 3) and T (N, 3)."""
    E = np.asarray(extrinsics, dtype=np.float64)
    if E.ndim == 2:
        E = E[None]
    if E.ndim != 3 or E.shape[1:] not in ((4, 4), (3, 4)):
        raise ValueError(f"extrinsics must have shape (N, 4, 4) or (N, 3, 4), got {E.shape}")
    return E[:, :3, :3], E[:, :3, 3]


def positions_from_extrinsics(extrinsics: np.ndarray) -> np.ndarray:
    """Camera centres P = -R^T T in world metres, (N, 3), from world-to-camera extrinsics."""
    R, T = _as_rt(extrinsics)
    return -np.einsum("nji,nj->ni", R, T)


def velocities_from_extrinsics(extrinsics: np.ndarray, dt_s: float) -> np.ndarray:
    """World-frame velocity (N, 3) in m/s by temporal difference of successive camera positions.

    Frame i gets (P[i+1] - P[i]) / dt (forward difference, as the study); the last
    frame repeats the backward difference so the output has one row per frame.
    """
    if dt_s <= 0:
        raise ValueError(f"dt_s must be positive, got {dt_s}")
    P = positions_from_extrinsics(extrinsics)
    if len(P) < 2:
        raise ValueError("need at least two extrinsics to difference positions")
    v = np.diff(P, axis=0) / dt_s
    return np.concatenate([v, v[-1:]], axis=0)


def rotation_x(a: float) -> np.ndarray:
    """Rotation matrix about the x-axis by `a` radians."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rotation_y(a: float) -> np.ndarray:
    """Rotation matrix about the y-axis by `a` radians."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rotation_z(a: float) -> np.ndarray:
    """Rotation matrix about the z-axis by `a` radians."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


# World: x right, y up, z forward. Camera (KITTI): x right, y down, z forward.
_CAM_FROM_WORLD_AXES = np.diag([1.0, -1.0, 1.0])


def camera_to_world_rotation(yaw_rad: float, pitch_down_rad: float, roll_rad: float = 0.0) -> np.ndarray:
    """Rotation (3, 3) whose columns are the camera axes in world coordinates.

    Yaw turns the forward axis from +z towards +x; positive pitch tilts it down.
    """
    return rotation_y(yaw_rad) @ rotation_x(pitch_down_rad) @ rotation_z(roll_rad) @ _CAM_FROM_WORLD_AXES


def extrinsic_from_pose(R_cw: np.ndarray, position_m: np.ndarray) -> np.ndarray:
    """World-to-camera 4x4 extrinsic [R | T] from a camera-to-world rotation and camera centre."""
    R = np.asarray(R_cw).T
    E = np.eye(4)
    E[:3, :3] = R
    E[:3, 3] = -R @ np.asarray(position_m, dtype=np.float64)
    return E
