"""Per-frame baseline estimates and the process pool that maps them; torch-free, so workers start fast.

A spawned worker imports the module that defines the function it runs. Keeping these here, away from
`velnet.data` (which imports torch), saves each worker about 1.5 s of import on this 2-core machine.
"""

from __future__ import annotations

import math

import numpy as np

from data_tools.camera import Camera
from data_tools.ground_grid import MIN_HEIGHT_PX
from data_tools.limits import spawn_pool, worker_count
from data_tools.render import one_thread_worker

from .ground_blur import ground_blur_speed
from .ground_grid_blur import ground_grid_blur_speed
from .ground_vo import ground_plane_motion


def pair_speed_mps(a: np.ndarray, b: np.ndarray, camera: Camera) -> float:
    """Ground-plane speed (m/s) of one frame pair (H, W, 3) uint8; NaN when unmeasurable."""
    # The speed alone: flow_speed_mps would also run DIS flow and the ego-motion fit, unused here.
    v = ground_plane_motion(a, b, camera).speed_mps
    return np.nan if v is None else v


def pair_ground_motion(a: np.ndarray, b: np.ndarray, camera: Camera):
    """The ground-plane GroundMotion of one frame pair (H, W, 3) uint8, candidates and cost curve included."""
    return ground_plane_motion(a, b, camera)


def blur_speed_mps(img: np.ndarray, camera: Camera) -> float:
    """One-image ground-blur speed (m/s) of a frame (H, W, 3) uint8 taken by `camera`; NaN when unmeasurable."""
    r = ground_blur_speed(img, camera)
    return np.nan if r.speed_mps is None else r.speed_mps


def blind_ml_read(img: np.ndarray, camera: Camera, tone: str = "gamma") -> tuple[float, float]:
    """(speed m/s, its likelihood's Cramer-Rao bound m/s) of a frame (H, W, 3) uint8 from the ground-grid reader,
    the texture unknown (velnet.baselines.ground_grid_blur; tone: the image's tone curve); NaNs where it is
    unmeasurable, and where the reader does not read it: under MIN_HEIGHT_PX high, or no exposure."""
    if img.shape[0] < MIN_HEIGHT_PX or not camera.exposure_s > 0:
        return np.nan, np.nan
    r = ground_grid_blur_speed(img, camera, tone=tone)
    return (np.nan, np.nan) if r.speed_mps is None else (r.speed_mps, r.crb_mps)


def pair_motion(a: np.ndarray, b: np.ndarray, camera: Camera) -> tuple[float, float, float]:
    """(forward m/s, signed; rightward m/s; yaw rate deg/s, turning right) of one frame pair from the ground plane,
    searched both ways; NaNs when unmeasurable."""
    m = ground_plane_motion(a, b, camera, reverse=True)
    if m.speed_mps is None:
        return (np.nan,) * 3
    dt = camera.frame_interval_s
    # ground_homography turns about the upward normal: its positive yaw is a turn to the left
    return m.forward_m / dt, m.lateral_m / dt, -math.degrees(m.yaw_rad) / dt


def blur_motion(img: np.ndarray, camera: Camera) -> tuple[float, float]:
    """(speed m/s, yaw rate deg/s turning right) of one frame from its ground blur, speed and turn searched together;
    NaNs when unmeasurable."""
    r = ground_blur_speed(img, camera, search_yaw=True)
    return (np.nan, np.nan) if r.speed_mps is None else (r.speed_mps, r.yaw_rate_dps)


def map_frames(fn, tasks: list, workers: int) -> list:
    """[fn(*t) for t in tasks], over `workers` spawned processes when workers > 1 (same results, same order)."""
    if workers <= 1 or len(tasks) < 2:
        return [fn(*t) for t in tasks]
    with spawn_pool(worker_count(workers, len(tasks)), initializer=one_thread_worker) as pool:
        return pool.starmap(fn, tasks, chunksize=max(1, len(tasks) // (4 * workers)))
