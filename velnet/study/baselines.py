"""The non-CNN speed estimates of a domain's test split, scored like the CNN (velnet.scoring)."""

from __future__ import annotations

import numpy as np

from data_tools.camera import Camera

from ..baselines.apply import blur_physics_predictions, flow_predictions, ground_blur_predictions
from ..data import Split
from ..scoring import score


def _scored(y: np.ndarray, pred: np.ndarray, train_mean: float, n_possible: int) -> dict:
    """Scores on the frames a method measured (the mean baseline on those same frames) and the share it left."""
    ok = np.isfinite(pred)
    return {**score(y[ok], pred[ok], train_mean), "unmeasured_frac": float(1 - ok.sum() / max(n_possible, 1))}


def baseline_scores(train: Split, test: Split, camera: Camera, workers: int = 1) -> list[tuple[str, dict]]:
    """(name, scores) of two-frame ground-plane VO and, with an exposure, blur physics and ground blur."""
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
    return rows
