"""A study's experiment file: its [study] section (scale, places, seeds) beside the [data], [model] and [train]
settings every model of it takes (velnet.config), and the keys a study sets for each model itself."""

from __future__ import annotations

from dataclasses import dataclass, field

from data_tools.config import ConfigError, apply_overrides, check_name, check_range, from_dict, load_toml

from .config import MAX_INPUT_PIXELS, MIN_INPUT_PX, DataConfig, ModelConfig, TrainConfig


@dataclass(frozen=True)
class StudyConfig:
    """Scale and places of a study run: which experiments, dataset sizes, where data/runs/reports go."""

    name: str = "quickstart"
    experiments: tuple[str, ...] = ()  # names from velnet.experiments; empty: every one
    width: int = 64  # render size = network input size (no resize, so blur keeps its pixel scale)
    height: int = 64
    n_sequences: int = 60
    frames_per_sequence: int = 25
    probe_frames: int = 600  # frames of the places dataset
    blur_probe_frames: int = 1500  # frames of the blur_probe dataset (30 % of its sequences are the test split)
    seed: int = 0
    # Training seeds of every model an experiment lists in SEEDED_MODELS (the controls, exp6, exp7): a second
    # seed moves a result as much as an effect does, so those numbers are seed means with a seed-and-sequence
    # interval. ladder_seeds: the same for exp6's ladder-only rungs (0: `seeds`).
    seeds: int = 1
    ladder_seeds: int = 0
    # Train, val and test shares of every rendered domain's sequences (empty: the renderer's 0.7/0.15/0.15).
    # Frames of one sequence add little, so a powered study renders many short sequences.
    split_fractions: tuple[float, ...] = ()
    # The test sequences' worlds from their own seed (a test split no recipe was tuned on); None: `seed`.
    test_seed: int | None = None
    workers: int = 2
    # Models trained at once, each in its own process on torch's threads // train_jobs (CPU only;
    # with a GPU they train one after another). 1: one at a time in this process. Models left over
    # after full rounds share all the threads; a model's numbers depend (slightly) on its thread count,
    # so a study resumed with other models missing can differ from one run from empty.
    train_jobs: int = 1
    data_dir: str = "data/cache"
    runs_dir: str = "runs"
    reports_dir: str = "reports"
    saliency_images: int = 3
    # Multiplies every domain's exposure (zero stays zero). Blur in px scales with focal length x exposure,
    # so at low resolution a longer exposure keeps blur comparable to a full-resolution camera.
    exposure_scale: float = 1.0
    # exp11 (the Cramér–Rao bound): the middle frame of each of at most bound_sequences test sequences a domain gets
    # its bound (a few noise-free renders each); the oracle ML reads bound_oracle_frames of them, bound_draws draws each.
    bound_sequences: int = 200
    bound_oracle_frames: int = 50
    bound_draws: int = 50
    # exp10: the per-axis Cramér–Rao bound of the six ego-velocities (velnet bound --ego, 10-20 CPU-s a 64 px frame)
    # on the middle frame of at most ego_bound_sequences test sequences a set, its `bound` row; 0 leaves it out.
    ego_bound_sequences: int = 50
    # Domains left out, with the models trained on them, where an experiment can do without them: exp6's inner
    # rungs, exp8's and exp10's sets (e.g. "mf_car_turning"). An experiment keeps what it cannot do without.
    skip_domains: tuple[str, ...] = ()
    # Real data in place of a render: "domain=PATH" items, e.g. "blurred=data/kitti" (from `velnet import`).
    datasets: tuple[str, ...] = ()

    def validate(self) -> None:
        """Check the sizes (the experiment names are checked against the registry by velnet.study.registry)."""
        if self.n_sequences < 3 or self.frames_per_sequence < 1 or self.probe_frames < 6 or self.blur_probe_frames < 30:
            raise ConfigError("study.n_sequences >= 3, study.frames_per_sequence >= 1, study.probe_frames >= 6, "
                              "study.blur_probe_frames >= 30")
        check_name("study.name", self.name)
        if min(self.width, self.height) < MIN_INPUT_PX or self.width * self.height > MAX_INPUT_PIXELS:
            raise ConfigError(f"study.width/height: renders are the network's input, so at least {MIN_INPUT_PX}x"
                              f"{MIN_INPUT_PX} px (VGG16's five poolings) and at most {MAX_INPUT_PIXELS} pixels, got "
                              f"{self.width}x{self.height}")
        check_range("study.workers", self.workers, 1, 256)
        check_range("study.train_jobs", self.train_jobs, 1, 256)
        check_range("study.seeds", self.seeds, 1, 100)
        check_range("study.ladder_seeds", self.ladder_seeds, 0, 100)
        check_range("study.bound_sequences", self.bound_sequences, 1, 100000)
        check_range("study.bound_oracle_frames", self.bound_oracle_frames, 0, 100000)
        check_range("study.bound_draws", self.bound_draws, 2, 10000)
        check_range("study.ego_bound_sequences", self.ego_bound_sequences, 0, 100000)
        if self.split_fractions and len(self.split_fractions) != 3:
            raise ConfigError(f"study.split_fractions: three shares (train, val, test), got {list(self.split_fractions)}")
        if self.exposure_scale <= 0:
            raise ConfigError(f"study.exposure_scale: must be positive, got {self.exposure_scale}")
        for item in self.datasets:
            if "=" not in item:
                raise ConfigError(f"study.datasets: items are 'domain=PATH', got '{item}'")

    def dataset_paths(self) -> dict[str, str]:
        """domain -> folder of the datasets given in place of renders."""
        return dict(item.split("=", 1) for item in self.datasets)


@dataclass(frozen=True)
class ExperimentConfig:
    """An experiment file: [study] scale plus the [data], [model] and [train] settings of every model."""

    study: StudyConfig = field(default_factory=StudyConfig)
    data: DataConfig = field(default_factory=DataConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


# Keys a study sets for each model itself (its domain's dataset, its target, the study's size, its run folder):
# given in an experiment file or --set they would be silently replaced, so they are refused by name.
STUDY_SETS = {"data": ("path", "target", "image_width", "image_height"), "train": ("name", "out_dir")}


def load_experiment(path: str | None, overrides: list[str] | tuple[str, ...] = ()) -> ExperimentConfig:
    """ExperimentConfig from a TOML file plus overrides; keys the study sets per model (STUDY_SETS) are refused."""
    data = apply_overrides(load_toml(path) if path else {}, overrides)
    for section, keys in STUDY_SETS.items():
        for key in keys:
            if isinstance(data.get(section), dict) and key in data[section]:
                raise ConfigError(f"{section}.{key}: a study sets it for each model itself (study.width/height for "
                                  "the size, the experiment for the domain and target); remove it")
    return from_dict(ExperimentConfig, data)


def given_keys(path: str | None, overrides: list[str] | tuple[str, ...] = ()) -> frozenset[str]:
    """The "section.key" names an experiment file and its overrides set in [data], [model] and [train] (what a
    study must honour or refuse by name, never replace: velnet.study.registry.load_study)."""
    data = apply_overrides(load_toml(path) if path else {}, overrides)
    return frozenset(f"{sec}.{k}" for sec in ("data", "model", "train") if isinstance(data.get(sec), dict)
                     for k in data[sec])
