"""The non-CNN baselines run over dataset splits, for the Experiment 1 and 4 tables."""

from __future__ import annotations

import numpy as np

from data_tools.poses import focal_from_fov_px

from ..data import Split
from .blur import estimate_linear_blur, fit_depth_constant
from .per_frame import blur_speed_mps, map_frames, pair_speed_mps


def blur_lengths_px(split: Split) -> np.ndarray:
    """Blur length per frame: mean of the estimates on the left and right image halves.

    Forward motion blurs radially; the side halves are where that blur is closest to one
    direction (near horizontal), so the uniform-blur estimator has its best chance there.
    """
    out = np.full(len(split), np.nan)
    for k in range(len(split)):
        img = split.images[k].permute(1, 2, 0).numpy()
        w = img.shape[1]
        try:
            ests = [estimate_linear_blur(img[:, :w // 2], min_length_px=1.5),
                    estimate_linear_blur(img[:, w - w // 2:], min_length_px=1.5)]
        except ValueError:
            continue
        out[k] = float(np.mean([e.length_px for e in ests]))
    return out


def blur_physics_predictions(train: Split, test: Split, fov_deg: float = 80.0) -> tuple[np.ndarray, float]:
    """Physics speed from blur length, speed = L * depth / (f * exposure), depth fitted on the training frames."""
    f = focal_from_fov_px(train.images.shape[-1], fov_deg)
    tr_len = blur_lengths_px(train)
    depth = fit_depth_constant(tr_len, train.targets.numpy(), f, train.labels.exposure_s.to_numpy(float))
    te_len = blur_lengths_px(test)
    exp = test.labels.exposure_s.to_numpy(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        pred = np.where(exp > 0, te_len * depth / (f * exp), np.nan)
    return pred, depth


def flow_predictions(test: Split, dt_s: float = 0.1, camera_height_m: float = 1.65, fov_deg: float = 80.0,
                     pitch_deg: float = 2.0, workers: int = 1) -> np.ndarray:
    """Two-frame ground-plane speed for every frame whose successor is in the split.

    NaN for the last frame of a sequence and for pairs the method reports as unmeasurable.
    """
    f = focal_from_fov_px(test.images.shape[-1], fov_deg)
    lab = test.labels.reset_index(drop=True)
    index = {(s, fr): i for i, (s, fr) in enumerate(zip(lab.sequence, lab.frame))}
    out = np.full(len(lab), np.nan)
    pairs = [(i, index[(s, fr + 1)]) for i, (s, fr) in enumerate(zip(lab.sequence, lab.frame))
             if (s, fr + 1) in index]
    tasks = [(test.images[i].permute(1, 2, 0).numpy(), test.images[j].permute(1, 2, 0).numpy(), dt_s,
              camera_height_m, f, pitch_deg) for i, j in pairs]
    for (i, _), v in zip(pairs, map_frames(pair_speed_mps, tasks, workers)):
        out[i] = v
    return out


def ground_blur_predictions(test: Split, camera_height_m: float = 1.65, fov_deg: float = 80.0,
                            pitch_deg: float = 2.0, workers: int = 1) -> np.ndarray:
    """Single-image speed (m/s) of every frame from the radial blur of its ground plane; NaN where unmeasurable."""
    f = focal_from_fov_px(test.images.shape[-1], fov_deg)
    exposure = test.labels.exposure_s.to_numpy(float)
    tasks = [(test.images[i].permute(1, 2, 0).numpy(), float(exposure[i]), camera_height_m, f, pitch_deg)
             for i in range(len(test))]
    return np.asarray(map_frames(blur_speed_mps, tasks, workers), dtype=np.float64).reshape(len(test))
