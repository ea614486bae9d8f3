"""Render configuration and the domain presets of the study (DESIGN.md, Domains)."""

from __future__ import annotations

from dataclasses import dataclass

from .camera import FOV_DEG, FRAME_INTERVAL_S, HEIGHT_M, PITCH_DEG
from .config import ConfigError, check_range, from_dict, to_dict
from .limits import MAX_FRAMES, MAX_RENDER_PIXELS, MAX_SEQUENCE_S

MOTIONS = ("car", "drone", "to_and_fro")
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
    motion: str = "car"
    # drone: the tilt follows the acceleration of this flight (True), or of the same flight at a peak speed drawn
    # on its own (False: attitude carries nothing about speed, the `drone_c0` control)
    attitude_from_speed: bool = True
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

    def _check_choices(self) -> None:
        """Named choices and the fractions that must sum to one."""
        from .scene import SCENE_CLASSES

        if self.motion not in MOTIONS:
            raise ConfigError(f"motion: must be one of {', '.join(MOTIONS)}, got '{self.motion}'")
        if self.illumination not in ILLUMINATIONS:
            raise ConfigError(f"illumination: must be one of {', '.join(ILLUMINATIONS)}, got '{self.illumination}'")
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
    # the study's proposed future work: one fixed scene, to-and-fro motion, only speed varies.
    "constrained": {"motion": "to_and_fro", "fixed_scene": True, "scene_classes": ("residential",),
                    "global_speed_mps": (0.0, 20.0), "context_coupling": 0.0},
}


def preset_config(name: str, overrides: dict | None = None) -> RenderConfig:
    """RenderConfig of preset `name` with `overrides` (a flat dict of RenderConfig keys) applied."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset '{name}' (choose from {', '.join(PRESETS)})")
    data = dict(PRESETS[name])
    data.update(overrides or {})
    data["preset"] = name
    return from_dict(RenderConfig, data)


def render_config_dict(cfg: RenderConfig) -> dict:
    """Plain-dict form of a RenderConfig (for manifests and hashing); test_seed, attitude_from_speed only when set.

    Left out at their defaults, so datasets rendered before the key existed keep their cache keys and manifests.
    """
    d = to_dict(cfg)
    if d.get("test_seed") is None:
        d.pop("test_seed", None)
    if d.get("attitude_from_speed") is True:
        d.pop("attitude_from_speed", None)
    return d

