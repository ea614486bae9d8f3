"""The non-CNN estimates of a domain's test split: speeds scored like the CNN (velnet.scoring), and ego-motion
vectors on the CNN's axes (exp8)."""

from __future__ import annotations

import math

import numpy as np

from data_tools.camera import Camera
from data_tools.ground_grid import MIN_HEIGHT_PX

from ..baselines.apply import (
    blind_ml_predictions,
    blur_physics_predictions,
    flow_motion_predictions,
    flow_predictions,
    ground_blur_motion_predictions,
    ground_blur_predictions,
)
from ..data import Split
from ..scoring import score


def _scored(y: np.ndarray, pred: np.ndarray, train_mean: float, n_possible: int) -> dict:
    """Scores on the frames a method measured (the mean baseline on those same frames) and the share it left."""
    ok = np.isfinite(pred)
    return {**score(y[ok], pred[ok], train_mean), "unmeasured_frac": float(1 - ok.sum() / max(n_possible, 1))}


def baseline_scores(train: Split, test: Split, camera: Camera, workers: int = 1, tone: str = "gamma"
                    ) -> list[tuple[str, dict]]:
    """(name, scores) of two-frame ground-plane VO and, with an exposure, blur physics, ground blur and, on frames
    of MIN_HEIGHT_PX or more (the blind reader's), the ground-grid blind ML reader (tone: the images' curve)."""
    y = test.targets.numpy()
    train_mean = float(train.targets.mean())
    pairs = set(zip(test.labels.sequence, test.labels.frame))
    has_next = np.array([(s, f + 1) in pairs for s, f in zip(test.labels.sequence, test.labels.frame)])
    rows = [("two_frame_ground_plane_vo",
             _scored(y, flow_predictions(test, camera, workers=workers), train_mean, int(has_next.sum())))]
    if camera.exposure_s > 0:
        blur, depth = blur_physics_predictions(train, test, camera)
        rows.append((f"classical_blur_physics(depth {depth:.1f} m)", _scored(y, blur, train_mean, len(y))))
        gb = ground_blur_predictions(test, camera, workers=workers)
        rows.append(("single_image_ground_blur", _scored(y, gb, train_mean, len(y))))
        if test.images.shape[-2] >= MIN_HEIGHT_PX:
            blind = blind_ml_predictions(test, camera, tone, workers)[:, 0]
            rows.append(("single_image_blind_ml", _scored(y, blind, train_mean, len(y))))
    return rows


def ego_vectors(forward_mps: np.ndarray, lateral_mps: np.ndarray, yaw_rate_dps: np.ndarray,
                pitch_deg: float) -> np.ndarray:
    """(N, 6) camera-frame (vx, vy, vz m/s, wx, wy, wz deg/s) of planar travel (forward, rightward m/s) and a turn
    about the vertical (deg/s, right) seen by a camera pitched down by pitch_deg."""
    p = math.radians(pitch_deg)
    zero = np.zeros_like(forward_mps)
    # The world's forward is (0, -sin p, cos p) in the camera frame, its downward vertical (0, cos p, sin p).
    out = np.stack([lateral_mps, -forward_mps * math.sin(p), forward_mps * math.cos(p),
                    zero, yaw_rate_dps * math.cos(p), yaw_rate_dps * math.sin(p)], axis=1)
    out[np.isnan(out).any(axis=1)] = np.nan  # a frame not measured has no axis at all
    return out


def ego_motion_baselines(test: Split, camera: Camera, rows: np.ndarray, workers: int = 1) -> dict[str, np.ndarray]:
    """Method -> (N, 6) ego-motion of the test frames `rows` (NaN elsewhere and where unmeasurable): the two-frame
    ground-plane VO (searched both ways: two frames carry the sign) and, with an exposure, the single-image ground
    blur with its turn (a speed without a sign: forward assumed)."""
    vo = flow_motion_predictions(test, camera, rows, workers=workers)
    out = {"two_frame_ground_plane_vo": ego_vectors(vo[:, 0], vo[:, 1], vo[:, 2], camera.pitch_deg)}
    if camera.exposure_s > 0:
        gb = ground_blur_motion_predictions(test, camera, rows, workers=workers)
        out["single_image_ground_blur"] = ego_vectors(gb[:, 0], np.zeros(len(gb)), gb[:, 1], camera.pitch_deg)
    return out
