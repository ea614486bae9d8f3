"""Render configuration and the domain presets of the study (DESIGN.md, Domains)."""

from __future__ import annotations

from dataclasses import dataclass

from .camera import FOV_DEG, FRAME_INTERVAL_S, HEIGHT_M, PITCH_DEG
from .config import ConfigError, check_range, from_dict, to_dict
from .imaging import CFAS, DEMOSAICS, SENSORS, TONES
from .limits import MAX_FRAMES, MAX_RENDER_PIXELS, MAX_SEQUENCE_S

MOTIONS = ("car", "drone", "to_and_fro", "handheld", "car_turning", "drone_agile")
# What of the trajectory moves the camera: both, its rotations alone (held at its mean position), or its path alone
# (held at its mean attitude): the interventions that tell the rotational motion field from the translational.
MOTION_PARTS = ("all", "rotation", "translation")
ILLUMINATIONS = ("day", "dusk")


@dataclass(frozen=True)
class RenderConfig:
    """Everything that determines a rendered dataset; frame i depends only on (seed, i) and this."""

    preset: str = "blurred"
    n_sequences: int = 12
    frames_per_sequence: int = 20
    width: int = 128
    height: int = 128
    seed: int = 0
    # The test sequences' worlds (class, speed, trajectory, scene, noise) from their own seed, so a test split can
    # be drawn that no recipe was tuned on; None: the dataset's seed. Which sequences are test still follows `seed`.
    test_seed: int | None = None
    frame_rate_hz: float = 1.0 / FRAME_INTERVAL_S  # KITTI's 10 Hz
    fov_deg: float = FOV_DEG  # horizontal field of view
    camera_height_m: float = HEIGHT_M  # KITTI's camera height
    pitch_deg: float = PITCH_DEG  # downward tilt
    exposure_s: float = 0.012  # 0 means a sharp (instantaneous) shutter
    exposure_jitter: float = 0.0  # per-sequence exposure varies by +- this fraction
    # Rolling shutter: seconds between the first and the last row's exposure (0: a global shutter). Row r
    # (of H, top first) is exposed over its own window, centred (r + 0.5) / H - 0.5 readouts from the frame time.
    readout_s: float = 0.0
    # The chance that a sequence is travelled backwards (the same path and poses, time reversed: a car
    # reversing, a drone flying tail first), drawn from its own stream; 0: every sequence forwards.
    reverse_fraction: float = 0.0
    max_subframe_px: float = 1.0  # no pixel moves more than this between sub-frames
    max_subframes: int = 64
    aa_samples: int = 4  # rays per pixel at least (stratified), so sharp frames keep pixel-scale detail
    # Control: a frame casts the samples its motion would need, all at mid-exposure (no blur), so what
    # the sample count alone leaves in an image (smoother aliasing, texture footprint) can be tested.
    freeze_exposure: bool = False
    # Causal blur swap (exp7): the camera moves during the exposure at this multiple of the sequence's own
    # velocity, while the pose, scene and labels follow the sequence (1: the ordinary render; 0: no motion
    # during the exposure, the sharp twin). With blur_speed_swap each frame's exposure speed is drawn instead,
    # uniformly from global_speed_mps, in the direction of travel. The label blur_speed_mps says what moved it.
    blur_speed_scale: float = 1.0
    blur_speed_swap: bool = False
    # Spread the aa_samples over the exposure also when no pixel moves max_subframe_px (sub-pixel blur, as at
    # KITTI's 2 ms); off: such a frame renders as its still twin (the presets before the camera stage).
    subpixel_blur: bool = False
    texture_lod_bias: float = 0.0  # mip levels added to the footprint's level (1 = textures twice as blurred)
    scene_classes: tuple[str, ...] = ("highway", "rural", "residential", "city", "campus")
    context_coupling: float = 1.0  # 1: speed from the class's range, 0: from the global range
    global_speed_mps: tuple[float, float] = (0.5, 30.0)
    speed_variation: float = 0.3  # amplitude of the smooth speed profile, fraction of the range
    lateral_sway_m: float = 0.6  # lane keeping: lateral offset amplitude along the road
    sway_wavelength_m: tuple[float, float] = (60.0, 200.0)  # sway varies with distance, not time
    far_m: float = 160.0
    illumination: str = "day"
    gain: float = 1.0
    read_noise: float = 0.003  # std in linear units at gain 1
    shot_noise: float = 0.004  # variance per unit linear signal at gain 1
    # The camera after the lens opening (data_tools.imaging), every part off in the clean presets:
    lens_sigma_px: float = 0.0  # Gaussian lens-and-pixel PSF, in render pixels
    cfa: str = "none"  # "bayer_rggb": one colour per pixel, then demosaiced
    demosaic: str = "bilinear"  # or "edge_aware" (OpenCV's)
    # "simple": noise in signal units whatever the exposure (read_noise, shot_noise, gain above);
    # "photon": electrons collected over the exposure, Poisson shot and Gaussian read noise, a full well.
    sensor: str = "simple"
    light_per_s: float = 1000.0  # photon sensor: signal (1 = full well) a rendered signal of 1 gives per second
    # Scene light per sequence: light_per_s x light_spread ** u, u uniform in [-1, 1] (dusk to noon under auto
    # exposure); 1: every sequence under the same light. Drawn from its own stream: the other draws stay.
    light_spread: float = 1.0
    full_well_e: float = 10000.0
    read_noise_e: float = 10.0
    adc_bits: int = 12
    # Auto exposure: each frame's exposure (and the gain a dark scene needs) chosen from the scene's mean
    # level at mid-exposure, as a camera meters; `exposure_s` is then unused and the label says what was used.
    auto_exposure: bool = False
    exposure_min_s: float = 0.0001
    exposure_max_s: float = 0.002
    ae_target: float = 0.18  # mean linear signal auto exposure aims for
    max_gain: float = 8.0
    tone: str = "gamma"  # "gamma": x ** (1 / 2.2); "srgb": the sRGB curve
    jpeg_quality: int = 0  # 0: none; 1-95: every frame JPEG-compressed and decoded before it is stored
    motion: str = "car"
    # drone: the tilt follows the acceleration of this flight (True), or of the same flight at a peak speed drawn
    # on its own (False: attitude carries nothing about speed, the `drone_c0` control)
    attitude_from_speed: bool = True
    # handheld and drone_agile: the RMS angular velocity about each camera axis (peaks about 3x); car_turning: the
    # largest peak yaw rate a sequence may draw.
    shake_rms_rps: float = 1.0
    yaw_rate_max_dps: float = 30.0
    motion_parts: str = "all"
    # Dense labels beside each image (motion/NNNN_NNNN.npy, data_tools.motion_labels): the motion field over the
    # exposure (px) and the depth (m). Off: the dataset is what it was without the key, byte for byte.
    motion_labels: bool = False
    frame_avg: bool = False  # average two successive sharp frames, speed averaged
    fixed_scene: bool = False  # every sequence in the same scene (constrained context)
    blur_probe: bool = False  # sharp frames convolved with synthetic PSFs
    psf_lengths_px: tuple[float, ...] = (5.0, 9.0, 13.0, 17.0, 21.0, 25.0)
    psf_angles_deg: tuple[float, ...] = (0.0, 30.0, 60.0, 90.0, 120.0, 150.0)
    gauss_sigmas_px: tuple[float, ...] = (1.0, 2.0, 3.0)
    blur_probe_mix: tuple[float, float, float] = (0.7, 0.2, 0.1)  # motion, gaussian, none
    split_fractions: tuple[float, float, float] = (0.7, 0.15, 0.15)  # train, val, test sequences

    def validate(self) -> None:
        """Reject values no renderer could honour, naming the key."""
        self._check_size()
        self._check_ranges()
        self._check_choices()

    def _check_size(self) -> None:
        """Counts, image size and the frame budget."""
        if self.preset not in PRESETS:
            raise ConfigError(f"preset: unknown preset '{self.preset}' (choose from {', '.join(PRESETS)})")
        for key in ("n_sequences", "frames_per_sequence", "width", "height", "max_subframes", "aa_samples"):
            if getattr(self, key) < 1:
                raise ConfigError(f"{key}: must be at least 1, got {getattr(self, key)}")
        if self.width < 8 or self.height < 8:
            raise ConfigError(f"size: at least 8x8 pixels, got {self.width}x{self.height}")
        if self.width * self.height > MAX_RENDER_PIXELS:
            raise ConfigError(f"size: {self.width}x{self.height} is larger than {MAX_RENDER_PIXELS} pixels")
        if self.n_frames > MAX_FRAMES:
            raise ConfigError(f"n_sequences x frames_per_sequence: {self.n_frames} frames is more than the "
                              f"{MAX_FRAMES} one dataset may hold")

    def _check_ranges(self) -> None:
        """Physical and numerical ranges of the scalar keys."""
        check_range("seed", self.seed, 0, 2 ** 32 - 1)
        if self.test_seed is not None:
            check_range("test_seed", self.test_seed, 0, 2 ** 32 - 1)
        check_range("frame_rate_hz", self.frame_rate_hz, 0.5, 1000.0)
        duration_s = self.frames_per_sequence / self.frame_rate_hz
        if duration_s > MAX_SEQUENCE_S:
            raise ConfigError(f"frames_per_sequence: {self.frames_per_sequence} frames at {self.frame_rate_hz} Hz "
                              f"last {duration_s:.0f} s, longer than the {MAX_SEQUENCE_S:.0f} s one sequence may last; "
                              "render more sequences instead")
        check_range("camera_height_m", self.camera_height_m, 0.05, 100.0)
        check_range("pitch_deg", self.pitch_deg, -45.0, 45.0)
        check_range("far_m", self.far_m, 5.0, 10000.0)
        check_range("gain", self.gain, 0.0, 64.0, lo_open=True)
        check_range("read_noise", self.read_noise, 0.0, 1.0)
        check_range("shot_noise", self.shot_noise, 0.0, 1.0)
        check_range("speed_variation", self.speed_variation, 0.0, 1.0)
        check_range("lateral_sway_m", self.lateral_sway_m, 0.0, 10.0)
        check_range("max_subframes", self.max_subframes, 1, 4096)
        check_range("aa_samples", self.aa_samples, 1, 256)
        check_range("fov_deg", self.fov_deg, 1.0, 150.0)
        check_range("texture_lod_bias", self.texture_lod_bias, -2.0, 6.0)
        check_range("exposure_s", self.exposure_s, 0.0, 0.5)
        check_range("blur_speed_scale", self.blur_speed_scale, 0.0, 20.0)
        check_range("readout_s", self.readout_s, 0.0, 1.0)
        check_range("reverse_fraction", self.reverse_fraction, 0.0, 1.0)
        check_range("shake_rms_rps", self.shake_rms_rps, 0.0, 20.0)
        check_range("yaw_rate_max_dps", self.yaw_rate_max_dps, 0.0, 180.0)
        self._check_camera()
        check_range("global_speed_mps[1]", self.global_speed_mps[1], 0.0, 200.0)
        for v in self.psf_lengths_px:
            check_range("psf_lengths_px", v, 0.0, 512.0, lo_open=True)
        for v in self.gauss_sigmas_px:
            check_range("gauss_sigmas_px", v, 0.0, 128.0, lo_open=True)
        check_range("context_coupling", self.context_coupling, 0.0, 1.0)
        if not 0 <= self.exposure_jitter < 1:
            raise ConfigError(f"exposure_jitter: must be in [0, 1), got {self.exposure_jitter}")
        if self.max_subframe_px <= 0:
            raise ConfigError(f"max_subframe_px: must be positive, got {self.max_subframe_px}")
        lo, hi = self.global_speed_mps
        if not 0 <= lo <= hi:
            raise ConfigError(f"global_speed_mps: need 0 <= min <= max, got {self.global_speed_mps}")
        if not 0 < self.sway_wavelength_m[0] <= self.sway_wavelength_m[1]:
            raise ConfigError(f"sway_wavelength_m: need 0 < min <= max, got {self.sway_wavelength_m}")

    def _check_camera(self) -> None:
        """The camera stage's ranges, and the sensor and exposure keys that only work together."""
        check_range("lens_sigma_px", self.lens_sigma_px, 0.0, 20.0)
        check_range("light_per_s", self.light_per_s, 0.0, 1e7, lo_open=True)
        check_range("light_spread", self.light_spread, 1.0, 1000.0)
        if self.light_spread != 1.0 and self.sensor != "photon":
            raise ConfigError("light_spread: only the 'photon' sensor collects light; set sensor = 'photon'")
        check_range("full_well_e", self.full_well_e, 10.0, 1e7)
        check_range("read_noise_e", self.read_noise_e, 0.0, 1e4)
        check_range("adc_bits", self.adc_bits, 8, 16)
        check_range("exposure_min_s", self.exposure_min_s, 0.0, 0.5, lo_open=True)
        check_range("exposure_max_s", self.exposure_max_s, self.exposure_min_s, 0.5)
        check_range("ae_target", self.ae_target, 0.0, 1.0, lo_open=True)
        check_range("max_gain", self.max_gain, 1.0, 256.0)
        if self.jpeg_quality != 0:
            check_range("jpeg_quality", self.jpeg_quality, 1, 95)
        if self.sensor == "photon" and self.exposure_s <= 0 and not self.auto_exposure:
            raise ConfigError("sensor: 'photon' collects light over the exposure; set exposure_s > 0 or "
                              "auto_exposure = true (blur_speed_scale = 0 gives a still exposure)")
        if self.motion_labels and (self.frame_avg or self.blur_probe):
            raise ConfigError("motion_labels: the labels are the exposure's motion field, and a "
                              f"{'frame_avg' if self.frame_avg else 'blur_probe'} frame's blur is not the camera's "
                              "motion over an exposure (two frames averaged, or a synthetic PSF); render it without")
        if self.sensor == "photon" and self.frame_avg:
            raise ConfigError("sensor: 'photon' cannot average frames of an instantaneous shutter (frame_avg)")

    def _check_choices(self) -> None:
        """Named choices and the fractions that must sum to one."""
        from .scene import SCENE_CLASSES

        for key, choices in (("motion", MOTIONS), ("motion_parts", MOTION_PARTS), ("illumination", ILLUMINATIONS), ("cfa", CFAS),
                             ("demosaic", DEMOSAICS), ("sensor", SENSORS), ("tone", TONES)):
            if getattr(self, key) not in choices:
                raise ConfigError(f"{key}: must be one of {', '.join(choices)}, got '{getattr(self, key)}'")
        if not self.scene_classes:
            raise ConfigError("scene_classes: must not be empty")
        for c in self.scene_classes:
            if c not in SCENE_CLASSES:
                raise ConfigError(f"scene_classes: unknown class '{c}' (choose from {', '.join(SCENE_CLASSES)})")
        if any(f < 0 for f in self.split_fractions) or abs(sum(self.split_fractions) - 1) > 1e-6:
            raise ConfigError(f"split_fractions: must be non-negative and sum to 1, got {self.split_fractions}")
        if any(f < 0 for f in self.blur_probe_mix) or sum(self.blur_probe_mix) <= 0:
            raise ConfigError(f"blur_probe_mix: must be non-negative with a positive sum, got {self.blur_probe_mix}")

    @property
    def n_frames(self) -> int:
        """Total number of frames in the dataset."""
        return self.n_sequences * self.frames_per_sequence


# Each preset lists only what differs from RenderConfig's defaults (which are `blurred`).
PRESETS: dict[str, dict] = {
    # KITTI: a real camera, exposure on, blur integrated over the shutter.
    "blurred": {},
    # virtual KITTI: the same scenes through an instantaneous shutter.
    "sharp": {"exposure_s": 0.0},
    # the study's blurred vKITTI: two successive sharp frames averaged, speed averaged.
    "frame_avg": {"exposure_s": 0.0, "frame_avg": True},
    # Oxford RobotCar: dusk light, warm white balance, high gain and noise, longer exposure.
    "dusk": {"illumination": "dusk", "exposure_s": 0.025, "gain": 4.0, "read_noise": 0.004, "shot_noise": 0.006},
    # the UAV log: an indoor flight arena, 3-D motion with tilt, 0-2 m/s.
    "drone": {"motion": "drone", "scene_classes": ("arena",), "global_speed_mps": (0.0, 2.0),
              "exposure_s": 0.02, "pitch_deg": 0.0},
    # MIT Places: sharp single frames of every scene class, with class labels.
    "places": {"exposure_s": 0.0, "frames_per_sequence": 1, "n_sequences": 120,
               "scene_classes": ("highway", "rural", "residential", "city", "campus", "indoor")},
    # the study's blur probe: sharp frames convolved with linear-motion and Gaussian PSFs.
    "blur_probe": {"exposure_s": 0.0, "blur_probe": True},
    # KITTI's colour camera as a camera, not a renderer: the field of view of its rectified frames (focal
    # 721.5 px at 1242 px wide: 81.45 deg), a global shutter whose exposure auto exposure sets per frame up to
    # KITTI's 2 ms limit, a Bayer filter demosaiced bilinearly, Poisson-Gaussian sensor noise and the sRGB
    # curve; stored losslessly as KITTI's PNGs are. Assumed, not measured from KITTI: lens sigma 0.5 px (the
    # figure benchmarks.blur_visibility uses), full well 10,000 e-, read noise 10 e-, gain up to 8x, and the
    # light level (a median day scene of this renderer meters at about 1 ms).
    "kitti_camera": {"fov_deg": 81.45, "lens_sigma_px": 0.5, "cfa": "bayer_rggb", "sensor": "photon",
                     "light_per_s": 400.0, "auto_exposure": True, "exposure_min_s": 0.0001, "exposure_max_s": 0.002,
                     "exposure_s": 0.002, "tone": "srgb", "subpixel_blur": True},
    # virtual KITTI beside it: the same scenes and field of view through an instantaneous shutter, clean.
    "vkitti_like": {"fov_deg": 81.45, "exposure_s": 0.0},
    # A camera carried by a walking person, indoors and out: 0.5-2 m/s with step bob and sway, hand-held shake of
    # 1 rad/s RMS about each axis (peaks about 3 rad/s), exposures of 10-30 ms (20 ms +- 50 % per sequence).
    "handheld": {"motion": "handheld", "scene_classes": ("indoor", "campus", "residential"), "context_coupling": 0.0,
                 "global_speed_mps": (0.5, 2.0), "camera_height_m": 1.5, "pitch_deg": 0.0, "exposure_s": 0.02,
                 "exposure_jitter": 0.5},
    # A car through S-bends at 3-15 m/s, yaw rates up to +-30 deg/s, on the road.
    "car_turning": {"motion": "car_turning", "scene_classes": ("rural", "residential", "city"),
                    "context_coupling": 0.0, "global_speed_mps": (3.0, 15.0)},
    # The arena drone with aggressive attitude changes (the hand-held rates).
    "drone_agile": {"motion": "drone_agile", "scene_classes": ("arena",), "global_speed_mps": (0.0, 2.0),
                    "exposure_s": 0.02, "pitch_deg": 0.0},
    # the study's proposed future work: one fixed scene, to-and-fro motion, only speed varies.
    "constrained": {"motion": "to_and_fro", "fixed_scene": True, "scene_classes": ("residential",),
                    "global_speed_mps": (0.0, 20.0), "context_coupling": 0.0},
}


# kitti_camera's light_per_s meters the renderer's median day scene at about this exposure (docs/renderer.md).
KITTI_CAMERA_METERED_S = 0.001


def camera_at_exposure(exposure_s: float) -> dict:
    """kitti_camera's camera keys (not its field of view) with the exposure fixed at exposure_s.

    The light is scaled so the median day scene meters at exposure_s with gain about 1: the same blur as a
    clean render at that exposure, through a camera's lens, filter, noise and tone curve.
    """
    keys = {k: v for k, v in PRESETS["kitti_camera"].items() if k not in ("fov_deg", "exposure_s")}
    return {**keys, "exposure_s": exposure_s, "exposure_min_s": exposure_s, "exposure_max_s": exposure_s,
            "light_per_s": keys["light_per_s"] * KITTI_CAMERA_METERED_S / exposure_s}


def preset_config(name: str, overrides: dict | None = None) -> RenderConfig:
    """RenderConfig of preset `name` with `overrides` (a flat dict of RenderConfig keys) applied."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset '{name}' (choose from {', '.join(PRESETS)})")
    data = dict(PRESETS[name])
    data.update(overrides or {})
    data["preset"] = name
    return from_dict(RenderConfig, data)


# Keys added after datasets were cached: written only when they differ from their defaults.
OMITTED_AT_DEFAULT = ("test_seed", "readout_s", "reverse_fraction", "attitude_from_speed", "subpixel_blur",
                      "lens_sigma_px", "cfa", "demosaic", "sensor", "light_per_s", "light_spread", "full_well_e",
                      "read_noise_e", "adc_bits", "auto_exposure", "exposure_min_s", "exposure_max_s", "ae_target",
                      "max_gain", "tone", "jpeg_quality", "shake_rms_rps", "yaw_rate_max_dps", "motion_parts",
                      "motion_labels")


def render_config_dict(cfg: RenderConfig) -> dict:
    """Plain-dict form of a RenderConfig (for manifests and hashing); keys of OMITTED_AT_DEFAULT only when set.

    Left out at their defaults, so datasets rendered before the key existed keep their cache keys and manifests.
    """
    d = to_dict(cfg)
    defaults = to_dict(RenderConfig())
    for key in OMITTED_AT_DEFAULT:
        if key in d and d[key] == defaults[key]:
            d.pop(key)
    return d

