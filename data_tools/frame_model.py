"""The frame model: a frame's exposure integral (distribution ray tracing over the exposure and the pixel, through a
global or a rolling shutter), its exposure and gain, and the per-pixel blur of its motion.

One public model of a frame that three consumers share: the renderer (data_tools.exposure adds the camera stage
and the labels), the Cramer-Rao bound (data_tools.bound re-renders a frame at neighbouring speeds) and the motion
labels (data_tools.motion_labels project the scene points it casts).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .imaging import SIGNAL_SCALE, auto_exposure
from .presets import RenderConfig
from .raycast import SKY, Hit, cast, cast_stack, shade
from .scene import Scene
from .trajectory import Trajectory

SAMPLE_BATCH = 16  # samples cast together (memory grows with it; Python overhead shrinks)


ROLLING_ROWS = 16  # a rolling shutter's rows cast together (each with its own poses)


WHITE_BALANCE = {"day": (1.0, 1.0, 1.0), "dusk": (1.25, 1.0, 0.75)}

@dataclass
class SequenceContext:
    """Everything shared by the frames of one sequence: class, speed range, trajectory, scene."""

    index: int
    scene_class: str
    speed_range: tuple[float, float]
    exposure_s: float
    trajectory: Trajectory
    scene: Scene
    world_seed: int  # what drew all of the above and the frames' noise: the seed, or test_seed for a test sequence
    light_per_s: float  # the photon sensor's light this sequence (light_per_s x light_spread ** u)
    trajectory_reversed: bool = False  # travelled backwards (reverse_fraction)

def signal_per_s(radiance: np.ndarray, cfg: RenderConfig, light_per_s: float) -> np.ndarray:
    """Linear radiance (H, W, 3) -> the signal per second (1 = full well) the photon sensor collects, white-balanced."""
    wb = np.array(WHITE_BALANCE[cfg.illumination])
    return np.clip(radiance.astype(np.float64) * SIGNAL_SCALE * wb * light_per_s, 0, None)


def exposure_and_gain(ctx: SequenceContext, cfg: RenderConfig, cam: Camera,
                       centre: Hit | None) -> tuple[float, float]:
    """(exposure_s, analog gain) of a frame: the sequence's own, or auto exposure's from the mid-exposure cast.

    Metering shades the frame's one-ray-per-pixel cast at mid-exposure (`centre`) and takes the mean
    signal per second the sensor would collect (before the lens: a lens keeps the mean).
    """
    if not cfg.auto_exposure:
        return ctx.exposure_s, cfg.gain
    rad = shade(ctx.scene, centre, cam, cfg.illumination, 1, cfg.texture_lod_bias)
    level = float(signal_per_s(rad, cfg, ctx.light_per_s).mean())
    return auto_exposure(level, cfg.ae_target, cfg.exposure_min_s, cfg.exposure_max_s, cfg.max_gain)

def blur_extent_px(hit: Hit, cam: Camera, traj: Trajectory, t_a: float, t_b: float) -> np.ndarray:
    """Per-pixel image displacement (H, W) in px of the scene point seen at the centre pose, between t_a and t_b."""
    X = hit.points().reshape(-1, 3)
    out = np.zeros(len(X))
    uv = []
    ok = np.ones(len(X), dtype=bool)
    for t in (t_a, t_b):
        R, p = traj.pose(t)
        Xc = (X - p) @ R
        ok &= Xc[:, 2] > 0.05
        uv.append(cam.project(np.where(ok[:, None], Xc, 1.0)))
    out[ok] = np.linalg.norm(uv[1][ok] - uv[0][ok], axis=1)
    return out.reshape(hit.t_m.shape)


def sample_offsets_px(n: int) -> list[tuple[float, float]]:
    """n stratified positions inside a pixel ((0.5, 0.5) is the centre): the R2 low-discrepancy sequence."""
    if n == 1:
        return [(0.5, 0.5)]
    g = 1.32471795724474602596  # plastic number: R2 has the best-known 2-D discrepancy of additive sequences
    return [((0.5 + k / g) % 1.0, (0.5 + k / g ** 2) % 1.0) for k in range(n)]


@functools.lru_cache(maxsize=64)
def ray_dirs(cam: Camera, offset_px: tuple[float, float]) -> np.ndarray:
    """cam.ray_dirs(offset_px), computed once per camera and in-pixel position (read-only): every frame casts them."""
    d = cam.ray_dirs(offset_px)
    d.flags.writeable = False
    return d


def centre_cast(ctx: SequenceContext, cfg: RenderConfig, cam: Camera, dirs: np.ndarray, t_s: float) -> Hit:
    """One ray per pixel through `dirs` from the camera's pose at t_s."""
    R, p = ctx.trajectory.pose(t_s)
    return cast(ctx.scene, cam, dirs, R, p, cfg.far_m)


def render_linear(ctx: SequenceContext, cfg: RenderConfig, cam: Camera, dirs: np.ndarray, t_s: float,
                   exposure_s: float, centre: Hit | None = None, readout_s: float = 0.0,
                   n_samples: int | None = None, reverse: bool = False) -> tuple[np.ndarray, dict]:
    """Render linear radiance at time t_s integrated over the exposure and the pixel area; blur/depth statistics.

    Distribution ray tracing: sample k of n is cast at the centre of the k-th of n equal slices of
    the exposure, through position k mod `aa_samples` of one stratified in-pixel pattern. n is
    `aa_samples` (anti-aliasing, so sharp frames are not pre-blurred by coarse texture filtering)
    or, when the motion needs more, the sub-frame count that keeps every pixel's motion under
    `max_subframe_px` between samples, rounded up to whole cycles of the pattern. Every frame
    therefore samples each pixel at the same positions with the same texture footprint, fast or
    slow: what does not move during the exposure renders as in the sharp twin, so the number of
    samples (which grows with speed) leaves nothing but the blur itself in the image (docs/renderer.md
    says what a position per sample did). A frame at zero speed equals its sharp twin exactly.
    `centre` is the one-ray-per-pixel cast at t_s through `dirs` where the caller has it already.
    `n_samples` fixes the sample count (spread over any exposure), so renders at neighbouring speeds differ
    by the physics alone (data_tools.bound's derivatives), not by a jump in the sampling.
    With `readout_s` > 0 (a rolling shutter) row r's samples are cast from the poses of its own window,
    offset by its row time; the statistics stay those of the frame time's exposure window.
    `reverse` pairs pattern position k mod aa with the slices taken in reverse (slice n - 1 - k): the same
    exposure integral sampled the other way round, whose mean with the forward render cancels the part of the
    sampling error that is odd in time (data_tools.ego_bound's sign, where the two ways of a path must render alike).
    """
    illum = cfg.illumination
    if centre is None:
        centre = centre_cast(ctx, cfg, cam, dirs, t_s)
    zc = centre.t_m * (dirs[..., 2])
    solid = centre.obj != SKY
    median_depth = float(np.median(zc[solid])) if solid.any() else float("inf")
    stats = {"median_depth_m": median_depth, "blur_px_max": 0.0, "n_subframes": 1}
    n_time, blur = 1, 0.0
    if exposure_s > 0:
        disp = blur_extent_px(centre, cam, ctx.trajectory, t_s - exposure_s / 2, t_s + exposure_s / 2)
        blur = float(disp.max())
        n_time = int(min(cfg.max_subframes, max(1, math.ceil(blur / cfg.max_subframe_px))))
        stats.update(blur_px_max=blur, n_subframes=n_time)
    aa = cfg.aa_samples
    n = aa * math.ceil(n_time / aa) if n_time > aa else aa
    # Samples spread over the exposure (motion blur): with subpixel_blur also motion under max_subframe_px,
    # which otherwise renders as the still frame (the clean presets' renders, kept byte for byte).
    spread = (n_time > 1 or (cfg.subpixel_blur and blur > 0)) and not cfg.freeze_exposure
    if n_samples is not None:
        n, spread = n_samples, exposure_s > 0 and not cfg.freeze_exposure
    if readout_s > 0:
        return render_rolling(ctx, cfg, cam, t_s, exposure_s if spread else 0.0, readout_s, n, reverse), stats
    if n == 1:
        return shade(ctx.scene, centre, cam, illum, 1, cfg.texture_lod_bias), stats
    acc = np.zeros((cam.height_px, cam.width_px, 3), dtype=np.float64)
    offsets = sample_offsets_px(aa)
    # Samples go through the ray caster in batches: one Python pass over the boxes per batch.
    for k0 in range(0, n, SAMPLE_BATCH):
        ks = range(k0, min(n, k0 + SAMPLE_BATCH))
        poses = [ctx.trajectory.pose(sample_time_s(t_s, exposure_s, n - 1 - k if reverse else k, n) if spread
                                     else t_s) for k in ks]
        dirs_k = np.stack([ray_dirs(cam, offsets[k % aa]) for k in ks])
        hit = cast_stack(ctx.scene, cam, dirs_k, np.stack([R for R, _ in poses]), np.stack([p for _, p in poses]),
                         cfg.far_m)
        rad = shade(ctx.scene, hit, cam, illum, aa, cfg.texture_lod_bias)  # footprint of one pattern position
        for r in rad.reshape(len(ks), cam.height_px, cam.width_px, 3):
            acc += r  # one sample at a time, in order: the same sums as casting them one by one
    return (acc / n).astype(np.float32), stats


def sample_time_s(t_s: float, exposure_s: float, k: int, n: int) -> float:
    """The time of sample k of n of an exposure centred at t_s: the centre of the k-th of n equal slices."""
    return t_s - exposure_s / 2 + (k + 0.5) / n * exposure_s


def row_times_s(height_px: int, readout_s: float) -> np.ndarray:
    """Each row's exposure centre (H,) in s relative to the frame time: a rolling shutter reads top to bottom."""
    return ((np.arange(height_px) + 0.5) / height_px - 0.5) * readout_s


def render_rolling(ctx: SequenceContext, cfg: RenderConfig, cam: Camera, t_s: float, exposure_s: float,
                    readout_s: float, n: int, reverse: bool = False) -> np.ndarray:
    """Linear radiance (H, W, 3) through a rolling shutter: sample k of row r cast from the pose at row r's time.

    The samples are those of render_linear (slice k of the exposure, pattern position k mod aa_samples),
    every row its own one-row band of the ray caster, so the arithmetic of a ray is a global shutter's
    at that ray's time (at zero speed the frame is the global shutter's, pixel for pixel).
    reverse: the slices in reverse order against the pattern (render_linear's).
    """
    H, W, aa = cam.height_px, cam.width_px, cfg.aa_samples
    rows = row_times_s(H, readout_s)
    offsets = sample_offsets_px(aa)
    rad = np.empty((n, H, W, 3), dtype=np.float32)
    dirs = np.stack([ray_dirs(cam, offsets[j]) for j in range(aa)])  # one per pattern position (n >= aa)
    # Each (row, sample) is its own one-row band with its own pose; ROLLING_ROWS rows go through the ray caster
    # together. A box is tested against every band of a call inside the union of their screen rectangles: a
    # band's misses outside its own rectangle are misses either way, so the hits are those of one call per row.
    for r0 in range(0, H, ROLLING_ROWS):
        rs = range(r0, min(H, r0 + ROLLING_ROWS))
        poses = [ctx.trajectory.pose(sample_time_s(t_s + rows[r], exposure_s, n - 1 - k if reverse else k, n))
                 for r in rs for k in range(n)]
        dirs_k = np.stack([dirs[k % aa, r:r + 1] for r in rs for k in range(n)])
        hit = cast_stack(ctx.scene, cam, dirs_k, np.stack([R for R, _ in poses]), np.stack([p for _, p in poses]),
                         cfg.far_m, row0=np.repeat(np.asarray(rs), n))
        band = shade(ctx.scene, hit, cam, cfg.illumination, aa, cfg.texture_lod_bias).reshape(len(rs), n, W, 3)
        rad[:, r0:r0 + len(rs)] = band.transpose(1, 0, 2, 3)
    acc = np.zeros((H, W, 3), dtype=np.float64)
    for k in range(n):
        acc += rad[k]  # one sample at a time, in order: the same sums as a global shutter's
    return (acc / n).astype(np.float32)

def blur_speed_scale(cfg: RenderConfig, ctx: SequenceContext, frame: int, t_s: float) -> float:
    """How many times the sequence's own velocity moves the camera during frame's exposure (blur swap keys).

    The swap draws the exposure speed from its own stream (seed, sequence, frame, 5): the sensor noise and
    everything else of the frame are drawn as without it.
    """
    if not cfg.blur_speed_swap:
        return cfg.blur_speed_scale
    speed = float(np.linalg.norm(ctx.trajectory.velocity(t_s)))
    lo, hi = cfg.global_speed_mps
    blur_speed = float(np.random.default_rng([ctx.world_seed, ctx.index, frame, 5]).uniform(lo, hi))
    return blur_speed / speed if speed > 1e-6 else 0.0  # standing still: no direction of travel to move along
