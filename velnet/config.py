"""velnet's training configuration: [data], [model] and [train] sections as frozen dataclasses.

A TOML file lists only what it changes; `--set train.lr=3e-4` overrides any key.
The resolved config is written beside every output as config.json.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from data_tools.config import ConfigError, apply_overrides, check_name, check_range, from_dict, load_toml, to_dict

OPTIMIZERS = ("sgd", "adamw")
ADAMW_IMPLS = ("fused", "foreach", "for-loop")
SCHEDULES = ("cosine", "step", "constant")
PRECISIONS = ("auto", "fp32", "bf16")
VELOCITY_SOLVES = ("frame", "posterior")


# A label column's unit is its name's last part (speed_mps, wy_dps, median_depth_m): one rule for every output.
UNITS = {"mps": "m/s", "dps": "deg/s", "m": "m", "s": "s", "px": "px", "deg": "deg"}
SPEED = "speed_mps"
MOTION_UNITS = ("mps", "dps")  # targets whose blur scales with focal length x exposure


def unit_suffix(target: str) -> str:
    """The unit part of a label column's name ('mps' of speed_mps, 'm' of median_depth_m), '' if it has none."""
    tail = target.rsplit("_", 1)[-1]
    return tail if "_" in target and tail in UNITS else ""


def unit_tail(target: str) -> str:
    """The suffix a metric of the target takes ('_mps' for speed_mps, '_m' for median_depth_m), '' without a unit."""
    return f"_{unit_suffix(target)}" if unit_suffix(target) else ""


def unit_of(target: str) -> str:
    """The unit a label column is in, as printed ('m/s', 'm', 'deg/s'), '' if its name carries none."""
    return UNITS.get(unit_suffix(target), "")


def value_keys(target: str) -> tuple[str, str, str]:
    """The output keys of a target's value and interval: speed_mps, lo_mps, hi_mps for the speed (as always),
    TARGET, TARGET_lo, TARGET_hi for every other target."""
    return ("speed_mps", "lo_mps", "hi_mps") if target == SPEED else (target, f"{target}_lo", f"{target}_hi")


HEADS = ("regression", "motion_field")
# A motion_field model's decoder and the stride (input px a dense cell) of its output: "pyramid" sums blocks 2-4 at
# 1/4 resolution; "unet" fuses blocks 4 -> 1 top-down, a 3x3 fusion at each level, to 1/2 resolution.
DECODER_STRIDES = {"pyramid": 4, "unet": 2}
# The six camera-frame ego-velocities (labels): translation in m/s, rotation in deg/s.
EGO_TARGETS = ("vx_mps", "vy_mps", "vz_mps", "wx_dps", "wy_dps", "wz_dps")


def is_motion(targets: tuple[str, ...]) -> bool:
    """Whether a model predicts a motion (a speed, velocity or rate), which is what blur in px scales with."""
    return any(unit_suffix(t) in MOTION_UNITS for t in targets)


MIN_INPUT_PX = 32  # 2**5: VGG16's five max-poolings
MAX_INPUT_PIXELS = 2048 * 2048


@dataclass(frozen=True)
class DataConfig:
    """Which dataset folder to train on, the network input size, and blur-safe augmentation."""

    path: str = "data/blurred"
    image_width: int = 64
    image_height: int = 64
    # One label column, or a list of them (e.g. ["vx_mps", "vy_mps", "vz_mps", "wx_dps", "wy_dps", "wz_dps"]):
    # one output each, each normalised, the Euclidean loss over the vector.
    target: str | tuple[str, ...] = "speed_mps"
    hflip: bool = True  # safe: a mirrored scene has the same speed and mirrored, still physical, blur
    brightness: float = 0.1  # safe: photometric jitter leaves blur geometry alone
    contrast: float = 0.1

    @property
    def targets(self) -> tuple[str, ...]:
        """The target column(s) as a tuple: one output of the model each."""
        return (self.target,) if isinstance(self.target, str) else tuple(self.target)

    def validate(self) -> None:
        """Check sizes, jitter amounts and the target names."""
        if not self.targets or len(set(self.targets)) != len(self.targets) or not all(self.targets):
            raise ConfigError(f"data.target: a column name or a list of distinct ones, got {self.target!r}")
        if self.image_width < MIN_INPUT_PX or self.image_height < MIN_INPUT_PX:
            raise ConfigError(f"data.image_width/height: VGG16's five poolings need at least {MIN_INPUT_PX}x"
                              f"{MIN_INPUT_PX} px, got {self.image_width}x{self.image_height}")
        if self.image_width * self.image_height > MAX_INPUT_PIXELS:
            raise ConfigError(f"data.image_width/height: {self.image_width}x{self.image_height} is more than "
                              f"{MAX_INPUT_PIXELS} pixels")
        if not 0 <= self.brightness < 1 or not 0 <= self.contrast < 1:
            raise ConfigError("data.brightness, data.contrast: must be in [0, 1)")


@dataclass(frozen=True)
class ModelConfig:
    """VGG16 regressor: width multiplier, batch norm, dropout, optional local ImageNet weights."""

    width: float = 0.25  # 1.0 is torchvision's VGG16 exactly
    batch_norm: bool = True  # vgg16_bn; training from scratch without it is fragile
    # torchvision's VGG16 has 0.5; for this regression head 0.1 halved the validation error: best val MAE
    # 0.90 vs 1.43 m/s (constrained), 2.16 vs 2.71 (blurred_c0) at quickstart scale; 0.0 and 0.2 alike.
    dropout: float = 0.1
    pretrained: str = ""  # path to a torchvision-format ImageNet VGG16 state_dict; never downloaded
    # The frame's exposure time as a second input (labels' exposure_s; predict: EXIF or --exposure-s). Blur is
    # speed x exposure x f / Z: under auto exposure one blur length stands for many speeds without it.
    exposure_input: bool = False
    # "regression": the study's VGG16 regressor. "motion_field": VGG16 blocks 1-4, a decoder to the blur's motion
    # field and depth at 1/4 resolution and a least-squares solve for the six ego-velocities (velnet.motion_field);
    # its targets are EGO_TARGETS, its data rendered with motion_labels = true, and it takes each frame's exposure.
    head: str = "regression"
    # Trained and scored up to one global sign of the whole output (the lesser loss of y and -y, the prediction or its
    # negative, whichever is nearer): a global shutter's blur has no direction, so a signed velocity collapses to 0.
    sign_invariant: bool = False
    # The dilation of the second convolution of blocks 1 and 2 (padding alike, so sizes and weights are VGG16's):
    # 1 is VGG16. At 4 the receptive field before the second pooling grows from 16 to 34 px, so a long streak
    # is seen whole before it is pooled away (exp12's architectural intervention; the same FLOPs).
    dilation: int = 1
    # The frame's true depth map as a fourth input channel (from its motion labels: a dataset rendered with
    # motion_labels = true). An oracle for studies (exp12: does knowing the geometry close the gap to the bound?),
    # never a model for images: `velnet predict` refuses it.
    depth_input: bool = False
    # Each row's place in the readout (its time through a rolling shutter over the readout: -0.5 at the top, 0.5
    # at the bottom) as a last input channel. Convolutions are translation-equivariant: without it a rolling
    # shutter's shear (rows that moved at different times) can be told from a global shutter's blur only by the
    # borders' padding. Computed by the model from the image's height: nothing is read from the data.
    row_time_input: bool = False
    # A motion_field model's decoder (DECODER_STRIDES): the pyramid at 1/4 resolution, or a U-Net to 1/2 (4x the
    # cells: a faint field's few px, such as the forward travel's at the frame's edge, are not averaged away).
    decoder: str = "pyramid"

    @property
    def dense_stride(self) -> int:
        """Input px per cell of a motion_field model's dense field and depth (its decoder's output)."""
        return DECODER_STRIDES[self.decoder]

    @property
    def takes_exposure(self) -> bool:
        """Whether the model reads each frame's exposure time beside its image (the exposure input, or the solve)."""
        return self.exposure_input or self.head == "motion_field"

    def validate(self) -> None:
        """Check the width multiplier, dropout and head."""
        if not 0 < self.width <= 1.0:
            raise ConfigError(f"model.width: must be in (0, 1], got {self.width}")
        if not 0 <= self.dropout < 1:
            raise ConfigError(f"model.dropout: must be in [0, 1), got {self.dropout}")
        check_range("model.dilation", self.dilation, 1, 16)
        if self.depth_input and (self.head != "regression" or self.pretrained):
            raise ConfigError("model.depth_input: a regression head trained from scratch only (ImageNet's first "
                              "layer has three channels)")
        if self.row_time_input and self.pretrained:
            raise ConfigError("model.row_time_input: a model trained from scratch only (ImageNet's first layer has "
                              "three channels)")
        if self.head not in HEADS:
            raise ConfigError(f"model.head: one of {', '.join(HEADS)}, got '{self.head}'")
        if self.decoder not in DECODER_STRIDES:
            raise ConfigError(f"model.decoder: one of {', '.join(DECODER_STRIDES)}, got '{self.decoder}'")
        if self.decoder != "pyramid" and self.head != "motion_field":
            raise ConfigError(f"model.decoder: '{self.decoder}' is a motion_field model's decoder; head is "
                              f"'{self.head}'")
        if self.head == "motion_field" and (self.exposure_input or self.pretrained):
            raise ConfigError("model.head: a motion_field model takes the exposure by its solve (no exposure_input) "
                              "and trains from scratch (no pretrained)")


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation, precision, determinism and where the run is written."""

    name: str = "velocity"
    out_dir: str = "runs"
    epochs: int = 8
    batch_size: int = 32
    optimizer: str = "adamw"
    # AdamW's fused kernel: 1.10-1.13x the for-loop's training step on an AVX2 core (benchmarks.optimizer);
    # "for-loop" is the implementation runs before this key had, and their run folders' keys omit it.
    adamw_impl: str = "fused"
    lr: float = 3e-4  # without warmup; the quickstart's 1e-3 needs its one warmup epoch (experiments/quickstart.toml)
    weight_decay: float = 1e-4
    momentum: float = 0.9  # SGD only
    schedule: str = "cosine"
    warmup_epochs: int = 0
    precision: str = "auto"  # bf16 where the device has bf16 arithmetic, else fp32 (velnet.inference)
    channels_last: bool = True
    compile: bool = False  # torch.compile the training step's model (benchmarks.train measures the gain)
    seed: int = 0
    deterministic: bool = True
    normalize_targets: bool = True
    threads: int = 0  # 0: torch's default
    max_steps_per_epoch: int = 0  # 0: the whole training split every epoch
    # A velnet checkpoint (best.pt or last.pt) whose weights start the run: a second stage of a trained model, with
    # its own optimiser and schedule from step 0. Its model config must be this run's; its target normalisation,
    # camera and prior come with its weights.
    init_from: str = ""
    # A motion_field model's velocity loss through its solve (the frame's estimate, normalised Euclidean, up to one
    # global sign through a global shutter), beside the field and depth losses, which stay as its regulariser. 0 when
    # training from scratch: with it the field never forms (its correlation with the true field 0.04-0.22 at weights
    # 1 and 0.1, 0.82 without, the depth as poor as a constant's; a 64 px hand-held render's validation split, width
    # 0.25, 20 epochs). A second stage (init_from a model whose field has formed) trains end to end with it.
    velocity_weight: float = 0.0
    # What the velocity loss reads: "frame", the frame's own estimate; "posterior", the answer `velnet predict` gives
    # (that estimate shrunk axis by axis towards the training prior at the model's calibrated variance scales), so
    # an axis the frame hardly constrains passes little of its error back.
    velocity_solve: str = "frame"
    # A global-shutter motion_field model's sign-contrast loss (field_losses.sign_contrast_loss): its predicted lines
    # nearer the true field's than those of the field with its travel flipped (the wrong relative sign of v and w,
    # which sets the rotation's sign). The field loss weighs that difference little: the travel's part of a hand-held
    # field is about 1.4 px at a 128 px frame's edge, the rotation's about 8.
    sign_contrast_weight: float = 0.0

    def validate(self) -> None:
        """Check choices and ranges, naming the key."""
        if self.optimizer not in OPTIMIZERS:
            raise ConfigError(f"train.optimizer: one of {', '.join(OPTIMIZERS)}, got '{self.optimizer}'")
        if self.adamw_impl not in ADAMW_IMPLS:
            raise ConfigError(f"train.adamw_impl: one of {', '.join(ADAMW_IMPLS)}, got '{self.adamw_impl}'")
        if self.schedule not in SCHEDULES:
            raise ConfigError(f"train.schedule: one of {', '.join(SCHEDULES)}, got '{self.schedule}'")
        if self.precision not in PRECISIONS:
            raise ConfigError(f"train.precision: one of {', '.join(PRECISIONS)}, got '{self.precision}'")
        check_range("train.lr", self.lr, 0.0, 10.0, lo_open=True)
        check_range("train.weight_decay", self.weight_decay, 0.0, 10.0)
        check_range("train.momentum", self.momentum, 0.0, 1.0)
        check_range("train.threads", self.threads, 0, 1024)
        check_range("train.epochs", self.epochs, 1, 100_000)
        check_range("train.batch_size", self.batch_size, 1, 65_536)
        check_range("train.warmup_epochs", self.warmup_epochs, 0, self.epochs)
        check_range("train.max_steps_per_epoch", self.max_steps_per_epoch, 0, 10 ** 9)
        check_range("train.velocity_weight", self.velocity_weight, 0.0, 1e6)
        check_range("train.sign_contrast_weight", self.sign_contrast_weight, 0.0, 1e6)
        if self.velocity_solve not in VELOCITY_SOLVES:
            raise ConfigError(f"train.velocity_solve: one of {', '.join(VELOCITY_SOLVES)}, got '{self.velocity_solve}'")
        check_name("train.name", self.name)


@dataclass(frozen=True)
class Config:
    """A training run: data, model and train sections."""

    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def validate(self) -> None:
        """What one section cannot check alone: a motion_field model's targets are the six ego-velocities."""
        if self.model.head == "motion_field" and self.data.targets != EGO_TARGETS:
            raise ConfigError(f"data.target: a motion_field model predicts {list(EGO_TARGETS)}, got "
                              f"{list(self.data.targets)}")
        if self.train.sign_contrast_weight and not (self.model.head == "motion_field" and self.model.sign_invariant):
            raise ConfigError("train.sign_contrast_weight: a global-shutter (sign_invariant) motion_field model's loss")
        if self.train.velocity_weight and self.model.head != "motion_field":
            raise ConfigError(f"train.velocity_weight: the velocity loss through a motion_field model's solve; head is "
                              f"'{self.model.head}'")


def load_config(path: str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Config from an optional TOML file plus `section.key=value` overrides."""
    data = load_toml(path) if path else {}
    data = apply_overrides(data, overrides)
    model, given = data.get("model"), data.get("data")
    if isinstance(model, dict) and model.get("head") == "motion_field" and not (isinstance(given, dict)
                                                                                and "target" in given):
        # The six ego-velocities are the only targets a motion_field model can have: its default.
        data = {**data, "data": {**(given if isinstance(given, dict) else {}), "target": list(EGO_TARGETS)}}
    return from_dict(Config, data)


def config_from_dict(data: dict) -> Config:
    """Config from a nested dict (e.g. a checkpoint's)."""
    return from_dict(Config, data)


# Model keys added after models were trained and cached: left out at their defaults, so a run folder's cache key
# (velnet.study.store), a checkpoint's config and a resume's check stay what they were before the key existed.
MODEL_KEYS_OMITTED_AT_DEFAULT = {"head": "regression", "sign_invariant": False, "dilation": 1,
                                 "depth_input": False, "row_time_input": False, "decoder": "pyramid"}


# The behaviour of runs made before the key.
TRAIN_KEYS_OMITTED_AT = {"adamw_impl": "for-loop", "init_from": "", "velocity_weight": 0.0,
                         "velocity_solve": "frame", "sign_contrast_weight": 0.0}


def _omitting(cfg, omitted: dict) -> dict:
    """A config dataclass as a plain dict without the keys of `omitted` that hold the value given there."""
    return {k: v for k, v in to_dict(cfg).items() if k not in omitted or v != omitted[k]}


def model_dict(model: ModelConfig) -> dict:
    """A ModelConfig as a plain dict, the keys of MODEL_KEYS_OMITTED_AT_DEFAULT only where they are set."""
    return _omitting(model, MODEL_KEYS_OMITTED_AT_DEFAULT)


def train_dict(train: TrainConfig) -> dict:
    """A TrainConfig as a plain dict, the keys of TRAIN_KEYS_OMITTED_AT left out at the value runs had before them."""
    return _omitting(train, TRAIN_KEYS_OMITTED_AT)


def config_to_dict(cfg) -> dict:
    """Plain nested dict of any config dataclass (new model and train keys only where set: model_dict, train_dict)."""
    if isinstance(cfg, ModelConfig):
        return model_dict(cfg)
    if isinstance(cfg, TrainConfig):
        return train_dict(cfg)
    d = to_dict(cfg)
    if isinstance(cfg, Config):
        d["model"], d["train"] = model_dict(cfg.model), train_dict(cfg.train)
    return d


def validated(cfg: Config) -> Config:
    """cfg after every section's validate(): for configs built with dataclasses.replace (a study's models)."""
    for part in (cfg.data, cfg.model, cfg.train, cfg):
        part.validate()
    return cfg
