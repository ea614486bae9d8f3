"""Where a study keeps what it builds: datasets, model runs, features and results, each under one cache key.

A key is a short hash of everything that shapes the thing it names, so a changed config or renderer
builds anew instead of reusing a stale file:
- datasets: data_dir/<preset>-<key of renderer version + render config>/
- models:   runs/<study>/models/<tag>-<key of data, model and train settings>/ (velnet.train.run_dir)
- features: runs/<study>/features/<model run>__<dataset>__<split>.npy
- results:  runs/<study>/results/<experiment>.json, calibration.json; runs/<study>/timings.json
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path

from data_tools.config import to_dict
from data_tools.files import atomic_write_json, read_json
from data_tools.presets import RenderConfig, render_config_dict
from data_tools.render import RENDERER_VERSION

from ..config import Config, model_dict, train_dict
from ..experiment_config import ExperimentConfig
from ..train import run_dir


def cache_key(obj, length: int) -> str:
    """The first `length` hex digits of the sha256 of obj as canonical JSON (sorted keys)."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:length]


class Store:
    """The paths of one study's datasets, model runs, features and results."""

    def __init__(self, cfg: ExperimentConfig):
        self.cfg = cfg
        self.root = Path(cfg.study.runs_dir) / cfg.study.name
        self.data_dir = Path(cfg.study.data_dir)

    def dataset_dir(self, rc: RenderConfig) -> Path:
        """Folder of the cached render of a render config."""
        return self.data_dir / f"{rc.preset}-{cache_key([RENDERER_VERSION, render_config_dict(rc)], 12)}"

    @property
    def models_dir(self) -> Path:
        """Parent of every model run of the study."""
        return self.root / "models"

    def place(self, tag: str, cfg: Config) -> Config:
        """cfg with its run folder set: models_dir/<tag>-<key of data, model and train settings but the place>."""
        unplaced = replace(cfg.train, name="", out_dir="")
        key = cache_key([to_dict(cfg.data), model_dict(cfg.model), train_dict(unplaced)], 8)
        return replace(cfg, train=replace(cfg.train, name=f"{tag}-{key}", out_dir=str(self.models_dir)))

    @staticmethod
    def run_dir(cfg: Config) -> Path:
        """A model's run folder (velnet.train.run_dir)."""
        return run_dir(cfg)

    def untrained_name(self) -> str:
        """The features key of the untrained network: its model config and seed."""
        return "untrained-" + cache_key([model_dict(self.cfg.model), self.cfg.train.seed], 8)

    def features_path(self, model_name: str, dataset: Path, split: str | None, layer: str = "fc7") -> Path:
        """Cache file of a model's features of a layer (fc7: no suffix, as before layers) on one split of a dataset."""
        suffix = "" if layer == "fc7" else f"__{layer}"
        return self.root / "features" / f"{model_name}__{dataset.name}__{split or 'all'}{suffix}.npy"

    def result_path(self, experiment: str) -> Path:
        """An experiment's results JSON."""
        return self.root / "results" / f"{experiment}.json"

    def result_is_current(self, experiment: str) -> bool:
        """Whether an experiment's results exist for this very config."""
        path = self.result_path(experiment)
        return path.is_file() and read_json(path, "results JSON").get("meta", {}).get("config") == to_dict(self.cfg)

    def write_result(self, experiment: str, result: dict) -> None:
        """Write an experiment's results JSON atomically."""
        atomic_write_json(self.result_path(experiment), result)

    def write(self, name: str, obj: dict) -> None:
        """Write a study-level JSON (config.json, timings.json, results/calibration.json) atomically."""
        atomic_write_json(self.root / name, obj)
