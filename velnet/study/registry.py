"""The study's domains and models, and the render and training configs they stand for at a study's scale.

Pure functions of the config: nothing here renders, trains or touches the disk.
"""

from __future__ import annotations

from dataclasses import replace

from data_tools.config import ConfigError
from data_tools.presets import RenderConfig, preset_config

from ..config import Config, validated
from ..experiment_config import ExperimentConfig, StudyConfig, given_keys, load_experiment
from ..experiments import EXPERIMENT_NAMES, experiment

# Shared by several experiments; an experiment module adds its own in its DOMAINS / MODELS.
# domain -> (render preset, overrides). blurred and sharp share seeds: the same scenes and poses.
DOMAINS = {
    "blurred": ("blurred", {}),
    "blurred_c0": ("blurred", {"context_coupling": 0.0}),
    "sharp": ("sharp", {}),
    "sharp_c0": ("sharp", {"context_coupling": 0.0}),
    "frame_avg": ("frame_avg", {}),
    "dusk": ("dusk", {}),
    "drone": ("drone", {}),
    "drone_c0": ("drone", {"attitude_from_speed": False}),
    "constrained": ("constrained", {}),
    "constrained_sharp": ("constrained", {"exposure_s": 0.0}),
    "places": ("places", {}),
    "blur_probe": ("blur_probe", {}),
}
# model tag -> (training domain, target) or (training domain, target, {ModelConfig key: value})
MODELS = {
    "velocity_blurred": ("blurred", "speed_mps"),
    "velocity_blurred_c0": ("blurred_c0", "speed_mps"),
    "velocity_sharp": ("sharp", "speed_mps"),
    "velocity_sharp_c0": ("sharp_c0", "speed_mps"),
    "velocity_frame_avg": ("frame_avg", "speed_mps"),
    "velocity_dusk": ("dusk", "speed_mps"),
    "velocity_drone": ("drone", "speed_mps"),
    "velocity_drone_c0": ("drone_c0", "speed_mps"),
    "velocity_constrained": ("constrained", "speed_mps"),
    "velocity_constrained_sharp": ("constrained_sharp", "speed_mps"),
    # The study's other-task baseline: the same VGG trained on an unrelated target (median scene depth).
    "othertask_depth": ("blurred", "median_depth_m"),
}


def experiment_names(s: StudyConfig) -> tuple[str, ...]:
    """The study's experiments (every registered one when the config lists none); unknown names refused."""
    for e in s.experiments:
        if e not in EXPERIMENT_NAMES:
            raise ConfigError(f"study.experiments: unknown experiment '{e}' (choose from {', '.join(EXPERIMENT_NAMES)})")
    return tuple(s.experiments) or EXPERIMENT_NAMES


def domains_and_models(experiments: tuple[str, ...]) -> tuple[dict, dict]:
    """(domain -> (preset, overrides), tag -> (domain, target)): the shared ones plus each experiment's own."""
    domains, models = dict(DOMAINS), dict(MODELS)
    for name in experiments:
        mod = experiment(name)
        domains.update(getattr(mod, "DOMAINS", {}))
        models.update(getattr(mod, "MODELS", {}))
    return domains, models


def checked_skips(s: StudyConfig) -> tuple[str, ...]:
    """study.skip_domains, each a domain of some experiment (ConfigError naming the key otherwise: a config that
    skips another experiment's sets still runs a study of fewer experiments)."""
    every = domains_and_models(EXPERIMENT_NAMES)[0]
    for d in s.skip_domains:
        if d not in every:
            raise ConfigError(f"study.skip_domains: unknown domain '{d}' (choose from {', '.join(every)})")
    return tuple(s.skip_domains)


def render_config(spec: tuple[str, dict], s: StudyConfig) -> RenderConfig:
    """The RenderConfig of a domain spec (preset, overrides) at the study's scale.

    An override `test_only = True` makes a test set alone: as many sequences as the study's test split
    has, every one of them a test sequence. `train_scale = f` makes a training set alone: f times the
    study's training sequences, and validation and test splits as large as the study's validation split
    (training needs a test split to finish; the experiment that reads such a model tests it elsewhere).
    """
    preset, over = spec
    over = dict(over)
    test_only = over.pop("test_only", False)
    train_scale = over.pop("train_scale", None)
    base = {"width": s.width, "height": s.height, "seed": s.seed, "n_sequences": s.n_sequences,
            "frames_per_sequence": s.frames_per_sequence}
    if s.test_seed is not None:
        base["test_seed"] = s.test_seed
    if s.split_fractions:
        base["split_fractions"] = tuple(s.split_fractions)
    if test_only:
        test_share = (s.split_fractions or RenderConfig.split_fractions)[2]
        base.update(n_sequences=max(3, round(s.n_sequences * test_share)), split_fractions=(0.0, 0.0, 1.0))
    if train_scale is not None:
        shares = s.split_fractions or RenderConfig.split_fractions
        n_val = round(shares[1] * s.n_sequences)
        n_train = max(1, round(train_scale * (s.n_sequences - n_val - round(shares[2] * s.n_sequences))))
        n = n_train + 2 * n_val
        base.update(n_sequences=n, split_fractions=(n_train / n, n_val / n, n_val / n))
    if preset == "places":
        base.update(n_sequences=s.probe_frames, frames_per_sequence=1)
    if preset == "blur_probe":
        # 30 % of the sequences for testing: enough motion-PSF test frames to carry a conclusion.
        base.update(n_sequences=max(3, s.blur_probe_frames // 10), frames_per_sequence=10,
                    split_fractions=(0.6, 0.1, 0.3))
    rc = preset_config(preset, {**base, **over})
    if s.exposure_scale != 1.0 and rc.exposure_s > 0:
        scaled = {"exposure_s": rc.exposure_s * s.exposure_scale}
        if rc.auto_exposure:  # the range auto exposure chooses in scales with it
            scaled.update(exposure_min_s=rc.exposure_min_s * s.exposure_scale,
                          exposure_max_s=rc.exposure_max_s * s.exposure_scale)
        if rc.readout_s > 0:  # a rolling shutter's readout is exposure time too: its shear in px scales alike
            scaled["readout_s"] = min(1.0, rc.readout_s * s.exposure_scale)
        rc = preset_config(preset, {**base, **over, **scaled})
    return rc


def train_config(cfg: ExperimentConfig, target: str, dataset: str, seed_index: int = 0,
                 model_overrides: dict | None = None) -> Config:
    """The training Config of one model, seed `seed_index` of its seeds (run folder not yet placed: Store.place).

    model_overrides: what a model tag changes from the study's settings: ModelConfig keys (e.g. exposure_input), and
    TrainConfig keys prefixed "train.", and "train.epochs_scale": the study's epochs times it (exp12's, which
    change with its training set's size).
    """
    model_keys, train_keys = split_overrides(model_overrides, cfg.train.epochs)
    data = replace(cfg.data, path=dataset, image_width=cfg.study.width, image_height=cfg.study.height, target=target)
    warmup = min(cfg.train.warmup_epochs, train_keys.get("epochs", cfg.train.epochs))
    return validated(Config(data=data, model=replace(cfg.model, **model_keys),
                            train=replace(cfg.train, **{"warmup_epochs": warmup, **train_keys},
                                          seed=cfg.train.seed + seed_index)))


def split_overrides(overrides: dict | None, epochs: int) -> tuple[dict, dict]:
    """(ModelConfig keys, TrainConfig keys) of a model tag's overrides at the study's `epochs`: "train.KEY" entries
    are the train section's; "train.epochs_scale" becomes epochs = max(1, round(epochs x scale))."""
    over = dict(overrides or {})
    train_keys = {k.removeprefix("train."): over.pop(k) for k in list(over) if k.startswith("train.")}
    if "epochs_scale" in train_keys:
        train_keys["epochs"] = max(1, round(epochs * train_keys.pop("epochs_scale")))
    return over, train_keys


def load_study(path: str | None, overrides: list[str] | tuple[str, ...] = ()) -> ExperimentConfig:
    """A study's ExperimentConfig (velnet.experiment_config.load_experiment), refused by name where a key the user set is one
    that one of its experiments' models sets otherwise (exp10's model.head, exp9_exposure's model.exposure_input):
    the model would be trained with the experiment's value, not the user's."""
    cfg = load_experiment(path, overrides)
    given = given_keys(path, overrides)
    _, models = domains_and_models(experiment_names(cfg.study))
    for tag, (_, _, *over) in models.items():
        model_keys, train_keys = split_overrides(over[0] if over else None, cfg.train.epochs)
        if over and "train.epochs_scale" in over[0]:
            train_keys.pop("epochs")  # the user's train.epochs, scaled: honoured, not replaced
        for section, keys, have in (("model", model_keys, cfg.model), ("train", train_keys, cfg.train)):
            for k, v in keys.items():
                if f"{section}.{k}" in given and getattr(have, k) != v:
                    raise ConfigError(f"{section}.{k}: model '{tag}' of this study is trained with {k} = {v!r}, "
                                      f"not {getattr(have, k)!r}; remove the key or the experiment")
    return cfg


def seeds_of(tag: str, experiments: tuple[str, ...], s: StudyConfig) -> int:
    """How many training seeds a model tag gets: the most any experiment asks of it (1 if none seeds it)."""
    n = 1
    for name in experiments:
        mod = experiment(name)
        if tag in getattr(mod, "SEEDED_MODELS", ()):
            # SEEDS_KEYS: a study key per tag, where an experiment's points need different seed counts (exp12).
            key = getattr(mod, "SEEDS_KEYS", {}).get(tag, getattr(mod, "SEEDS_KEY", "seeds"))
            n = max(n, getattr(s, key) or s.seeds)
    return n
