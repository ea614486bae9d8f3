"""One frame: the exposure integral (distribution ray tracing over the exposure and the pixel), a global or
rolling shutter, the camera stage (data_tools.imaging) and the frame's labels.

Frame (s, i) depends only on (config, seed, s, i): every random draw comes from a generator seeded with those
numbers, so a frame is the same whatever the worker count or order (data_tools.render writes datasets of them).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .dataset import split_sequences
from .imaging import (
    SIGNAL_SCALE,
    auto_exposure,
    demosaic_rggb,
    jpeg_roundtrip,
    lens_mtf,
    mosaic_rggb,
    photon_sensor,
    simple_sensor,
    tone_curve,
)
from .poses import extrinsic_from_pose
from .presets import RenderConfig
from .psf import convolve_image, gaussian_psf, linear_motion_psf
from .raycast import SKY, Hit, cast, cast_stack, shade
from .scene import INDOOR_CLASSES, SPEED_RANGES_MPS, Scene, build_scene
from .trajectory import (
    Trajectory,
    agile_drone_trajectory,
    car_trajectory,
    drone_trajectory,
    handheld_trajectory,
    to_and_fro_trajectory,
    turning_car_trajectory,
)

T0_S = 1.0  # time of frame 0; leaves room for sub-frames before it


# Bumped whenever the same config would render different pixels or labels; part of dataset cache keys.
# 5: the blur_speed_mps label (pixels of version 4 unchanged); 6: the camera-frame angular velocity labels
# wx_dps, wy_dps, wz_dps (pixels unchanged)
RENDERER_VERSION = 6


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


def world_seed(cfg: RenderConfig, seq: int) -> int:
    """The seed of sequence `seq`'s world: cfg.test_seed where set and the sequence is in the test split, else cfg.seed."""
    if cfg.test_seed is None or cfg.test_seed == cfg.seed or assign_splits(cfg)[seq] != "test":
        return cfg.seed
    return cfg.test_seed


def sequence_context(cfg: RenderConfig, seq: int) -> SequenceContext:
    """Draw sequence `seq`'s class, speed range, exposure, trajectory and scene from (world seed, seq)."""
    seed = world_seed(cfg, seq)
    rng = np.random.default_rng([seed, seq, 0])
    # Draw in a fixed order whatever the preset, so presets share scenes and poses.
    cls = cfg.scene_classes[int(rng.integers(len(cfg.scene_classes)))]
    coupled = rng.random() < cfg.context_coupling
    speed_range = SPEED_RANGES_MPS[cls] if coupled else tuple(cfg.global_speed_mps)
    jitter = rng.uniform(-1, 1) * cfg.exposure_jitter
    exposure = cfg.exposure_s * (1 + jitter)
    duration = T0_S + cfg.frames_per_sequence / cfg.frame_rate_hz + 1.0
    traj_rng = np.random.default_rng([seed, seq, 1])
    # The constrained domain's one scene is the same for every split: only the motion may differ.
    scene_seed = [cfg.seed, 0, 2] if cfg.fixed_scene else [seed, seq, 2]
    scene_rng = np.random.default_rng(scene_seed)
    lane_x = build_scene(cls, np.random.default_rng(scene_seed), 0.0, 1.0).lane_x_m
    pitch = math.radians(cfg.pitch_deg)
    traj = _trajectory(cfg, traj_rng, duration, speed_range, cls, pitch, lane_x)
    backwards = cfg.reverse_fraction > 0 and np.random.default_rng([seed, seq, 7]).random() < cfg.reverse_fraction
    if backwards:
        traj = traj.reversed()
    z_lo, z_hi = traj.z_extent_m
    if cfg.fixed_scene:
        z_lo, z_hi = -80.0, 80.0
    scene = build_scene(cls, scene_rng, z_lo - 40.0, z_hi + cfg.far_m)
    light = cfg.light_per_s
    if cfg.light_spread != 1.0:
        light *= cfg.light_spread ** np.random.default_rng([seed, seq, 6]).uniform(-1.0, 1.0)
    return SequenceContext(seq, cls, speed_range, exposure, traj, scene, seed, float(light), bool(backwards))


def _trajectory(cfg: RenderConfig, rng: np.random.Generator, duration_s: float, speed_range: tuple[float, float],
                cls: str, pitch_rad: float, lane_x_m: float) -> Trajectory:
    """The sequence's trajectory for cfg.motion, with motion_parts applied (rotation or translation alone)."""
    height = min(cfg.camera_height_m, 1.6) if cls == "indoor" else cfg.camera_height_m
    if cfg.motion == "drone":
        traj = drone_trajectory(rng, duration_s, speed_range, attitude_from_speed=cfg.attitude_from_speed)
    elif cfg.motion == "to_and_fro":
        traj = to_and_fro_trajectory(rng, duration_s, speed_range, cfg.camera_height_m, pitch_rad, lane_x_m)
    elif cfg.motion == "handheld":
        traj = handheld_trajectory(rng, duration_s, speed_range, height, pitch_rad, lane_x_m, cfg.shake_rms_rps)
    elif cfg.motion == "car_turning":
        traj = turning_car_trajectory(rng, duration_s, speed_range, math.radians(cfg.yaw_rate_max_dps), height,
                                      pitch_rad, lane_x_m)
    elif cfg.motion == "drone_agile":
        traj = agile_drone_trajectory(rng, duration_s, speed_range, cfg.shake_rms_rps)
    else:
        traj = car_trajectory(rng, duration_s, speed_range, cfg.speed_variation, cfg.lateral_sway_m,
                              cfg.sway_wavelength_m, height, pitch_rad, lane_x_m)
    if cfg.motion_parts == "rotation":
        return traj.rotation_only()
    if cfg.motion_parts == "translation":
        return traj.translation_only()
    return traj


def _sensor(radiance: np.ndarray, cfg: RenderConfig, rng: np.random.Generator, exposure_s: float = 0.0,
            gain: float | None = None, light_per_s: float | None = None) -> np.ndarray:
    """Linear radiance (H, W, 3) -> display-referred float (H, W, 3) in [0, 1] through the camera stage.

    White balance and lens, then the colour filter, the sensor (`simple`: noise in signal units;
    `photon`: electrons collected over exposure_s at analog `gain`), demosaicing and the tone curve.
    With every camera key at its default this is the clean presets' sensor, operation for operation.
    """
    x = sensor_light(radiance, cfg, light_per_s)
    if cfg.sensor == "simple":
        x = simple_sensor(x, cfg.gain, cfg.read_noise, cfg.shot_noise, rng)
    else:
        x = photon_sensor(x, exposure_s, cfg.gain if gain is None else gain, cfg.full_well_e, cfg.read_noise_e,
                          cfg.adc_bits, rng)
    if cfg.cfa == "bayer_rggb":
        x = demosaic_rggb(x, cfg.demosaic)
    return tone_curve(x, cfg.tone)


def sensor_light(radiance: np.ndarray, cfg: RenderConfig, light_per_s: float | None = None) -> np.ndarray:
    """Linear radiance (H, W, 3) -> the noise-free light at the sensor: (H, W, 3), or (H, W) behind a Bayer filter.

    White balance and the `simple` sensor's gain (signal units), or the photon sensor's signal per second,
    then the lens and the colour filter: what the sensor's noise acts on (data_tools.bound reads it too).
    """
    if cfg.sensor == "simple":
        wb = np.array(WHITE_BALANCE[cfg.illumination])
        x = np.clip(radiance.astype(np.float64) * SIGNAL_SCALE * cfg.gain * wb, 0, None)
    else:
        x = _signal_per_s(radiance, cfg, cfg.light_per_s if light_per_s is None else light_per_s)
    x = lens_mtf(x, cfg.lens_sigma_px)
    return mosaic_rggb(x) if cfg.cfa == "bayer_rggb" else x


def _signal_per_s(radiance: np.ndarray, cfg: RenderConfig, light_per_s: float) -> np.ndarray:
    """Linear radiance (H, W, 3) -> the signal per second (1 = full well) the photon sensor collects, white-balanced."""
    wb = np.array(WHITE_BALANCE[cfg.illumination])
    return np.clip(radiance.astype(np.float64) * SIGNAL_SCALE * wb * light_per_s, 0, None)


def _exposure_and_gain(ctx: SequenceContext, cfg: RenderConfig, cam: Camera,
                       centre: Hit | None) -> tuple[float, float]:
    """(exposure_s, analog gain) of a frame: the sequence's own, or auto exposure's from the mid-exposure cast.

    Metering shades the frame's one-ray-per-pixel cast at mid-exposure (`centre`) and takes the mean
    signal per second the sensor would collect (before the lens: a lens keeps the mean).
    """
    if not cfg.auto_exposure:
        return ctx.exposure_s, cfg.gain
    rad = shade(ctx.scene, centre, cam, cfg.illumination, 1, cfg.texture_lod_bias)
    level = float(_signal_per_s(rad, cfg, ctx.light_per_s).mean())
    return auto_exposure(level, cfg.ae_target, cfg.exposure_min_s, cfg.exposure_max_s, cfg.max_gain)


def _quantise(display: np.ndarray) -> np.ndarray:
    """Display-referred [0, 1] float to uint8."""
    return np.clip(np.round(display * 255.0), 0, 255).astype(np.uint8)


def _blur_extent_px(hit: Hit, cam: Camera, traj: Trajectory, t_a: float, t_b: float) -> np.ndarray:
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
def _ray_dirs(cam: Camera, offset_px: tuple[float, float]) -> np.ndarray:
    """cam.ray_dirs(offset_px), computed once per camera and in-pixel position (read-only): every frame casts them."""
    d = cam.ray_dirs(offset_px)
    d.flags.writeable = False
    return d


def _centre_cast(ctx: SequenceContext, cfg: RenderConfig, cam: Camera, dirs: np.ndarray, t_s: float) -> Hit:
    """One ray per pixel through `dirs` from the camera's pose at t_s."""
    R, p = ctx.trajectory.pose(t_s)
    return cast(ctx.scene, cam, dirs, R, p, cfg.far_m)


def _render_linear(ctx: SequenceContext, cfg: RenderConfig, cam: Camera, dirs: np.ndarray, t_s: float,
                   exposure_s: float, centre: Hit | None = None, readout_s: float = 0.0,
                   n_samples: int | None = None) -> tuple[np.ndarray, dict]:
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
    """
    illum = cfg.illumination
    if centre is None:
        centre = _centre_cast(ctx, cfg, cam, dirs, t_s)
    zc = centre.t_m * (dirs[..., 2])
    solid = centre.obj != SKY
    median_depth = float(np.median(zc[solid])) if solid.any() else float("inf")
    stats = {"median_depth_m": median_depth, "blur_px_max": 0.0, "n_subframes": 1}
    n_time, blur = 1, 0.0
    if exposure_s > 0:
        disp = _blur_extent_px(centre, cam, ctx.trajectory, t_s - exposure_s / 2, t_s + exposure_s / 2)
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
        return _render_rolling(ctx, cfg, cam, t_s, exposure_s if spread else 0.0, readout_s, n), stats
    if n == 1:
        return shade(ctx.scene, centre, cam, illum, 1, cfg.texture_lod_bias), stats
    acc = np.zeros((cam.height_px, cam.width_px, 3), dtype=np.float64)
    offsets = sample_offsets_px(aa)
    # Samples go through the ray caster in batches: one Python pass over the boxes per batch.
    for k0 in range(0, n, SAMPLE_BATCH):
        ks = range(k0, min(n, k0 + SAMPLE_BATCH))
        poses = [ctx.trajectory.pose(_sample_time_s(t_s, exposure_s, k, n) if spread else t_s) for k in ks]
        dirs_k = np.stack([_ray_dirs(cam, offsets[k % aa]) for k in ks])
        hit = cast_stack(ctx.scene, cam, dirs_k, np.stack([R for R, _ in poses]), np.stack([p for _, p in poses]),
                         cfg.far_m)
        rad = shade(ctx.scene, hit, cam, illum, aa, cfg.texture_lod_bias)  # footprint of one pattern position
        for r in rad.reshape(len(ks), cam.height_px, cam.width_px, 3):
            acc += r  # one sample at a time, in order: the same sums as casting them one by one
    return (acc / n).astype(np.float32), stats


def _sample_time_s(t_s: float, exposure_s: float, k: int, n: int) -> float:
    """The time of sample k of n of an exposure centred at t_s: the centre of the k-th of n equal slices."""
    return t_s - exposure_s / 2 + (k + 0.5) / n * exposure_s


def row_times_s(height_px: int, readout_s: float) -> np.ndarray:
    """Each row's exposure centre (H,) in s relative to the frame time: a rolling shutter reads top to bottom."""
    return ((np.arange(height_px) + 0.5) / height_px - 0.5) * readout_s


def _render_rolling(ctx: SequenceContext, cfg: RenderConfig, cam: Camera, t_s: float, exposure_s: float,
                    readout_s: float, n: int) -> np.ndarray:
    """Linear radiance (H, W, 3) through a rolling shutter: sample k of row r cast from the pose at row r's time.

    The samples are those of _render_linear (slice k of the exposure, pattern position k mod aa_samples),
    every row its own one-row band of the ray caster, so the arithmetic of a ray is a global shutter's
    at that ray's time (at zero speed the frame is the global shutter's, pixel for pixel).
    """
    H, W, aa = cam.height_px, cam.width_px, cfg.aa_samples
    rows = row_times_s(H, readout_s)
    offsets = sample_offsets_px(aa)
    rad = np.empty((n, H, W, 3), dtype=np.float32)
    dirs = np.stack([_ray_dirs(cam, offsets[j]) for j in range(aa)])  # one per pattern position (n >= aa)
    # Each (row, sample) is its own one-row band with its own pose; ROLLING_ROWS rows go through the ray caster
    # together. A box is tested against every band of a call inside the union of their screen rectangles: a
    # band's misses outside its own rectangle are misses either way, so the hits are those of one call per row.
    for r0 in range(0, H, ROLLING_ROWS):
        rs = range(r0, min(H, r0 + ROLLING_ROWS))
        poses = [ctx.trajectory.pose(_sample_time_s(t_s + rows[r], exposure_s, k, n)) for r in rs for k in range(n)]
        dirs_k = np.stack([dirs[k % aa, r:r + 1] for r in rs for k in range(n)])
        hit = cast_stack(ctx.scene, cam, dirs_k, np.stack([R for R, _ in poses]), np.stack([p for _, p in poses]),
                         cfg.far_m, row0=np.repeat(np.asarray(rs), n))
        band = shade(ctx.scene, hit, cam, cfg.illumination, aa, cfg.texture_lod_bias).reshape(len(rs), n, W, 3)
        rad[:, r0:r0 + len(rs)] = band.transpose(1, 0, 2, 3)
    acc = np.zeros((H, W, 3), dtype=np.float64)
    for k in range(n):
        acc += rad[k]  # one sample at a time, in order: the same sums as a global shutter's
    return (acc / n).astype(np.float32)


def render_frame(cfg: RenderConfig, ctx: SequenceContext, frame: int) -> tuple[np.ndarray, dict]:
    """Render frame `frame` of sequence ctx: uint8 image (H, W, 3) and its label row."""
    cam = Camera.from_render_config(cfg)
    dirs = _ray_dirs(cam, (0.5, 0.5))
    rng = np.random.default_rng([ctx.world_seed, ctx.index, frame, 3])
    t_s = T0_S + frame / cfg.frame_rate_hz
    traj = ctx.trajectory
    scale = _blur_speed_scale(cfg, ctx, frame, t_s)
    # Auto exposure meters on the mid-exposure cast, which the exposure integral then reuses.
    centre = _centre_cast(ctx, cfg, cam, dirs, t_s) if cfg.auto_exposure else None
    exposure_s, gain = _exposure_and_gain(ctx, cfg, cam, centre)
    # Moving `scale` times as fast over the exposure crosses the path the sequence covers in scale x the
    # time: the exposure is integrated over that interval around t_s (exact for constant velocity).
    # The shutter stays open exposure_s whatever the scale: the sensor collects that much light.
    # The rows' readout is path time too: scaled with the exposure (a still exposure reads every row at t_s).
    radiance, stats = _render_linear(ctx, cfg, cam, dirs, t_s, exposure_s * scale, centre, cfg.readout_s * scale)
    vel_w = traj.velocity(t_s)
    probe = {"blur_kind": "", "psf_length_px": "", "psf_angle_deg": "", "gauss_sigma_px": ""}
    if cfg.frame_avg:
        # Two successive sharp frames averaged after the camera pipeline, labels averaged (as the study).
        t2 = t_s + 1.0 / cfg.frame_rate_hz
        radiance2, _ = _render_linear(ctx, cfg, cam, dirs, t2, 0.0, readout_s=cfg.readout_s)
        display = 0.5 * (_sensor(radiance, cfg, rng, light_per_s=ctx.light_per_s)
                         + _sensor(radiance2, cfg, rng, light_per_s=ctx.light_per_s))
        vel_w = 0.5 * (vel_w + traj.velocity(t2))
        speed = 0.5 * (np.linalg.norm(traj.velocity(t_s)) + np.linalg.norm(traj.velocity(t2)))
    else:
        if cfg.blur_probe:
            radiance, probe = _apply_probe_psf(radiance, cfg, rng)
        display = _sensor(radiance, cfg, rng, exposure_s, gain, ctx.light_per_s)
        speed = float(np.linalg.norm(vel_w))
    R, p = traj.pose(t_s)
    E = extrinsic_from_pose(R, p)
    v_cam = E[:3, :3] @ vel_w
    row = {
        "image": f"images/{ctx.index:04d}_{frame:04d}.png", "sequence": ctx.index, "frame": frame,
        "scene_class": ctx.scene_class, "indoor": int(ctx.scene_class in INDOOR_CLASSES),
        "speed_mps": float(speed), "vx_mps": float(v_cam[0]), "vy_mps": float(v_cam[1]), "vz_mps": float(v_cam[2]),
        "yaw_rate_dps": math.degrees(traj.yaw_rate(t_s)),
        **dict(zip(("wx_dps", "wy_dps", "wz_dps"), map(math.degrees, traj.angular_velocity_cam(t_s)))),
        "exposure_s": exposure_s if not cfg.frame_avg else 0.0,
        "blur_speed_mps": float(np.linalg.norm(traj.velocity(t_s))) * scale if exposure_s > 0 and not cfg.frame_avg
        else 0.0,
        **stats,
    }
    if cfg.light_spread != 1.0:
        row["light_per_s"] = ctx.light_per_s
    if cfg.readout_s > 0:
        row["readout_s"] = cfg.readout_s
    if cfg.reverse_fraction > 0:
        row["reversed"] = int(ctx.trajectory_reversed)
    for r in range(3):
        for c in range(4):
            row[f"e{r}{c}"] = float(E[r, c])
    row.update(probe)
    image = _quantise(display)
    return (jpeg_roundtrip(image, cfg.jpeg_quality) if cfg.jpeg_quality else image), row


def _blur_speed_scale(cfg: RenderConfig, ctx: SequenceContext, frame: int, t_s: float) -> float:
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


def _apply_probe_psf(radiance: np.ndarray, cfg: RenderConfig, rng: np.random.Generator):
    """Convolve a sharp frame with a motion or Gaussian PSF (or none) drawn for this frame."""
    mix = np.array(cfg.blur_probe_mix, dtype=np.float64)
    kind = ("motion", "gaussian", "none")[int(rng.choice(3, p=mix / mix.sum()))]
    labels = {"blur_kind": kind, "psf_length_px": "", "psf_angle_deg": "", "gauss_sigma_px": ""}
    if kind == "motion":
        length = float(rng.choice(cfg.psf_lengths_px))
        angle = float(rng.choice(cfg.psf_angles_deg))
        radiance = convolve_image(radiance, linear_motion_psf(length, angle))
        labels.update(psf_length_px=length, psf_angle_deg=angle)
    elif kind == "gaussian":
        sigma = float(rng.choice(cfg.gauss_sigmas_px))
        radiance = convolve_image(radiance, gaussian_psf(sigma))
        labels.update(gauss_sigma_px=sigma)
    return radiance.astype(np.float32), labels


def assign_splits(cfg: RenderConfig) -> dict[int, str]:
    """Sequence id -> split for a rendered dataset, drawn from its seed."""
    return split_sequences(range(cfg.n_sequences), cfg.split_fractions, cfg.seed)
