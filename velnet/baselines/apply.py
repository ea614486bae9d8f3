"""The non-CNN baselines run over dataset splits, for the Experiment 1 and 4 tables.

Each takes the camera the split was taken with (at the split's image size): focal length, mount,
frame interval; the exposure comes from each frame's label.
"""

from __future__ import annotations

import numpy as np

from data_tools.camera import Camera

from ..data import Split
from .blur import estimate_linear_blur, fit_depth_constant, physics_speed_mps
from .per_frame import blind_ml_read, blur_motion, blur_speed_mps, map_frames, pair_ground_motion, pair_motion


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


def _split_camera(split: Split, camera: Camera) -> Camera:
    """The camera at the split's image size."""
    return camera.at_size(split.images.shape[-1], split.images.shape[-2])


def blur_physics_predictions(train: Split, test: Split, camera: Camera) -> tuple[np.ndarray, float]:
    """Physics speed from blur length, speed = L * depth / (f * exposure), depth fitted on the training frames."""
    f = _split_camera(train, camera).focal_px
    depth = fit_depth_constant(blur_lengths_px(train), train.targets.numpy(), f,
                               train.labels.exposure_s.to_numpy(float))
    return physics_speed_mps(blur_lengths_px(test), depth, f, test.labels.exposure_s.to_numpy(float)), depth


def _pair_tasks(test: Split, camera: Camera, rows: np.ndarray | None = None) -> tuple[list[int], list[tuple]]:
    """Frames (indices into the split, among `rows` if given) whose successor is in the split, and their
    (frame, next frame, camera) tasks."""
    cam = _split_camera(test, camera)
    lab = test.labels.reset_index(drop=True)
    index = {(s, fr): i for i, (s, fr) in enumerate(zip(lab.sequence, lab.frame))}
    wanted = None if rows is None else {int(r) for r in rows}
    pairs = [(i, index[(s, fr + 1)]) for i, (s, fr) in enumerate(zip(lab.sequence, lab.frame))
             if (s, fr + 1) in index and (wanted is None or i in wanted)]
    return [i for i, _ in pairs], [(test.images[i].permute(1, 2, 0).numpy(), test.images[j].permute(1, 2, 0).numpy(),
                                    cam) for i, j in pairs]


def flow_predictions(test: Split, camera: Camera, workers: int = 1) -> np.ndarray:
    """Two-frame ground-plane speed for every frame whose successor is in the split.

    NaN for the last frame of a sequence and for pairs the method reports as unmeasurable.
    """
    from .ground_vo import resolve_aliases

    out = np.full(len(test), np.nan)
    firsts, tasks = _pair_tasks(test, camera)
    motions = dict(zip(firsts, map_frames(pair_ground_motion, tasks, workers)))
    lab = test.labels.reset_index(drop=True)
    dt = _split_camera(test, camera).frame_interval_s
    # A sequence's pairs in frame order, with None where a frame is missing: periodic ground resolved across pairs.
    for _, g in lab.loc[firsts].groupby("sequence", sort=False):
        rows = list(g.sort_values("frame").index)
        chain = [rows[0]]
        for prev, i in zip(rows[:-1], rows[1:]):
            chain += [None] * int(lab.frame[i] - lab.frame[prev] - 1) + [i]
        resolved = resolve_aliases([None if i is None else motions[i] for i in chain], [dt] * len(chain))
        for i, (v, _) in zip(chain, resolved):
            if i is not None and v is not None:
                out[i] = v
    return out


def flow_motion_predictions(test: Split, camera: Camera, rows: np.ndarray, workers: int = 1) -> np.ndarray:
    """(N, 3) two-frame ground-plane forward (signed) and rightward speed (m/s) and yaw rate (deg/s, turning right) of
    the frames `rows` whose successor is in the split, searched both ways; NaN elsewhere and where unmeasurable."""
    out = np.full((len(test), 3), np.nan)
    firsts, tasks = _pair_tasks(test, camera, rows)
    for i, v in zip(firsts, map_frames(pair_motion, tasks, workers)):
        out[i] = v
    return out


def ground_blur_motion_predictions(test: Split, camera: Camera, rows: np.ndarray, workers: int = 1) -> np.ndarray:
    """(N, 2) single-image speed (m/s) and yaw rate (deg/s, turning right) of the frames `rows` from the blur of
    their ground plane, searched together; NaN elsewhere and where unmeasurable."""
    cam = _split_camera(test, camera)
    exposure = test.labels.exposure_s.to_numpy(float)
    out = np.full((len(test), 2), np.nan)
    tasks = [(test.images[i].permute(1, 2, 0).numpy(), cam.with_exposure(exposure[i])) for i in rows]
    if len(rows):
        out[np.asarray(rows)] = np.asarray(map_frames(blur_motion, tasks, workers), dtype=np.float64).reshape(-1, 2)
    return out


def ground_blur_predictions(test: Split, camera: Camera, workers: int = 1) -> np.ndarray:
    """Single-image speed (m/s) of every frame from the radial blur of its ground plane; NaN where unmeasurable."""
    return _per_image(blur_speed_mps, test, camera, workers).reshape(len(test))


def blind_ml_predictions(test: Split, camera: Camera, tone: str = "gamma", workers: int = 1) -> np.ndarray:
    """(N, 2) single-image blind ML speed (m/s) of every frame from its ground grid's Whittle likelihood, and that
    likelihood's Cramer-Rao bound (m/s); NaN where unmeasurable or under the reader's 64 px (per_frame.blind_ml_read).
    tone: the images' tone curve (their render config's)."""
    return _per_image(blind_ml_read, test, camera, workers, (tone,)).reshape(len(test), 2)


def _per_image(fn, test: Split, camera: Camera, workers: int, extra: tuple = ()) -> np.ndarray:
    """fn(image (H, W, 3), camera at the frame's exposure, *extra) over every frame of test: (N,) float64, or (N, k)
    where fn returns k values."""
    cam = _split_camera(test, camera)
    exposure = test.labels.exposure_s.to_numpy(float)
    tasks = [(test.images[i].permute(1, 2, 0).numpy(), cam.with_exposure(exposure[i]), *extra)
             for i in range(len(test))]
    return np.asarray(map_frames(fn, tasks, workers), dtype=np.float64)
