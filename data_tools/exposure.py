"""One frame: a sequence's world (class, speeds, trajectory, scene), the frame's exposure integral (its model in
data_tools.frame_model), the camera stage (data_tools.imaging) and the frame's labels.

Frame (s, i) depends only on (config, seed, s, i): every random draw comes from a generator seeded with those
numbers, so a frame is the same whatever the worker count or order (data_tools.render writes datasets of them).
"""

from __future__ import annotations

import math

import numpy as np

from .camera import Camera
from .dataset import split_sequences
from .frame_model import (
    WHITE_BALANCE,
    SequenceContext,
    blur_speed_scale,
    centre_cast,
    exposure_and_gain,
    ray_dirs,
    render_linear,
    signal_per_s,
)
from .imaging import (
    SIGNAL_SCALE,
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
from .scene import INDOOR_CLASSES, SPEED_RANGES_MPS, build_scene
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


def camera_stage(radiance: np.ndarray, cfg: RenderConfig, rng: np.random.Generator, exposure_s: float = 0.0,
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
        x = signal_per_s(radiance, cfg, cfg.light_per_s if light_per_s is None else light_per_s)
    x = lens_mtf(x, cfg.lens_sigma_px)
    return mosaic_rggb(x) if cfg.cfa == "bayer_rggb" else x


def _quantise(display: np.ndarray) -> np.ndarray:
    """Display-referred [0, 1] float to uint8."""
    return np.clip(np.round(display * 255.0), 0, 255).astype(np.uint8)


def render_frame(cfg: RenderConfig, ctx: SequenceContext, frame: int) -> tuple[np.ndarray, dict]:
    """Render frame `frame` of sequence ctx: uint8 image (H, W, 3) and its label row."""
    cam = Camera.from_render_config(cfg)
    dirs = ray_dirs(cam, (0.5, 0.5))
    rng = np.random.default_rng([ctx.world_seed, ctx.index, frame, 3])
    t_s = T0_S + frame / cfg.frame_rate_hz
    traj = ctx.trajectory
    scale = blur_speed_scale(cfg, ctx, frame, t_s)
    # Auto exposure meters on the mid-exposure cast, which the exposure integral then reuses.
    centre = centre_cast(ctx, cfg, cam, dirs, t_s) if cfg.auto_exposure else None
    exposure_s, gain = exposure_and_gain(ctx, cfg, cam, centre)
    # Moving `scale` times as fast over the exposure crosses the path the sequence covers in scale x the
    # time: the exposure is integrated over that interval around t_s (exact for constant velocity).
    # The shutter stays open exposure_s whatever the scale: the sensor collects that much light.
    # The rows' readout is path time too: scaled with the exposure (a still exposure reads every row at t_s).
    radiance, stats = render_linear(ctx, cfg, cam, dirs, t_s, exposure_s * scale, centre, cfg.readout_s * scale)
    vel_w = traj.velocity(t_s)
    probe = {"blur_kind": "", "psf_length_px": "", "psf_angle_deg": "", "gauss_sigma_px": ""}
    if cfg.frame_avg:
        # Two successive sharp frames averaged after the camera pipeline, labels averaged (as the study).
        t2 = t_s + 1.0 / cfg.frame_rate_hz
        radiance2, _ = render_linear(ctx, cfg, cam, dirs, t2, 0.0, readout_s=cfg.readout_s)
        display = 0.5 * (camera_stage(radiance, cfg, rng, light_per_s=ctx.light_per_s)
                         + camera_stage(radiance2, cfg, rng, light_per_s=ctx.light_per_s))
        vel_w = 0.5 * (vel_w + traj.velocity(t2))
        speed = 0.5 * (np.linalg.norm(traj.velocity(t_s)) + np.linalg.norm(traj.velocity(t2)))
    else:
        if cfg.blur_probe:
            radiance, probe = _apply_probe_psf(radiance, cfg, rng)
        display = camera_stage(radiance, cfg, rng, exposure_s, gain, ctx.light_per_s)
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
