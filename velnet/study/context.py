"""What experiments read from a study (velnet.experiments.context.StudyContext), built on first use and memoised.

Datasets are rendered when missing, models trained (or resumed) when their run is incomplete, fc7
features cached per (model run, dataset, split); everything lands where velnet.study.store says.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from data_tools.camera import Camera
from data_tools.files import read_json
from data_tools.render import render_dataset

from ..checkpoint import load_checkpoint, model_from_checkpoint
from ..config import Config
from ..data import Split, load_split
from ..errors import VelnetError
from ..experiment_config import ExperimentConfig
from ..experiments import experiment, uses_models
from ..features import cached_fc7
from ..inference import predict_batches
from ..model import build_model
from ..train import train
from . import registry
from .baselines import baseline_scores, ego_motion_baselines
from .plan import run_key
from .progress import RunBar
from .store import Store
from .timing import StageTimer


class Context:
    """One study's datasets, models, splits, features and baselines; implements StudyContext."""

    def __init__(self, cfg: ExperimentConfig, progress: bool = True, timer: StageTimer | None = None):
        self.cfg, self.s, self.progress = cfg, cfg.study, progress
        self.experiments = registry.experiment_names(cfg.study)
        self.domains, self.models = registry.domains_and_models(self.experiments)
        unknown = sorted(set(self.s.dataset_paths()) - set(self.domains))
        if unknown:
            raise VelnetError(f"study.datasets: unknown domain '{unknown[0]}' (choose from {', '.join(self.domains)})")
        for domain, path in self.s.dataset_paths().items():  # checked now, not when the last experiment reads it
            if not (Path(path) / "labels.csv").is_file():
                raise VelnetError(f"study.datasets: {path} (for '{domain}') is not a velnet dataset folder")
        for name in self.experiments:  # checked now, not after the renders and trainings before the experiment
            for domain in set(getattr(experiment(name), "RENDERED_DOMAINS", ())) & set(self.s.dataset_paths()):
                raise VelnetError(f"study.datasets: {name} re-renders the frames of '{domain}' from their scene (the "
                                  f"bound), which only a velnet render has; leave '{domain}' to be rendered")
        self.store = Store(cfg)
        self.timed = timer or StageTimer()
        self.bar = RunBar({}, enabled=False)  # velnet run sets the run's bar; inner bars show only without one
        self.seed, self.saliency_images = self.s.seed, self.s.saliency_images
        self.bound_scale = (self.s.bound_sequences, self.s.bound_oracle_frames, self.s.bound_draws)
        self.ego_bound_sequences = self.s.ego_bound_sequences
        self.workers = self.s.workers
        self.skip_domains = registry.checked_skips(self.s)
        self.built = {"rendered": [], "trained": [], "features": []}
        self.running: str | None = None  # the experiment being run, for the USES_MODELS check
        self._splits: dict = {}
        self._models: dict = {}
        self._baselines: dict = {}

    # ------------------------------------------------------------ datasets
    def render_config(self, domain: str):
        """The RenderConfig of a domain at this study's scale."""
        return registry.render_config(self.domains[domain], self.s)

    def exposure_s(self, domain: str) -> float:
        """The exposure (s) a domain is rendered with at this study's scale."""
        return self.render_config(domain).exposure_s

    def camera(self, domain: str) -> Camera:
        """The camera of a domain's frames at this study's scale."""
        return Camera.from_render_config(self.render_config(domain))

    def dataset_path(self, domain: str) -> Path:
        """Where a domain's dataset is or will be: a given folder, or its cached render's folder."""
        given = self.s.dataset_paths()
        return Path(given[domain]) if domain in given else self.store.dataset_dir(self.render_config(domain))

    def dataset(self, domain: str) -> Path:
        """Path of a domain's dataset: a given folder, or a cached render (rendered when missing)."""
        path = self.dataset_path(domain)
        if domain in self.s.dataset_paths():
            if not (path / "labels.csv").is_file():
                raise VelnetError(f"study.datasets: {path} (for '{domain}') is not a velnet dataset folder")
            return path
        if not (path / "manifest.json").is_file():
            if path.exists() and not any(path.iterdir()):
                path.rmdir()
            self.bar.stage(f"render {domain}")
            with self.timed(f"render {domain}"):
                render_dataset(self.render_config(domain), path, workers=self.s.workers, progress=self.inner_progress,
                               reuse_complete=True)
            self.built["rendered"].append(domain)
            self.bar.done(f"render {domain}")
        return path

    def split(self, domain: str, part: str | None, target: str | tuple[str, ...] = "speed_mps",
              depth: bool = False) -> Split:
        """A loaded split of a domain's dataset (memoised); with `depth` its frames' true depth as a fourth channel."""
        key = (domain, part, target, depth)
        if key not in self._splits:
            root = self.dataset(domain)
            with self.timed("load images"):
                self._splits[key] = load_split(root, part, (self.s.height, self.s.width), target, depth=depth)
        return self._splits[key]

    def train_mean(self, domain: str) -> float:
        """The mean speed (m/s) of a domain's training split."""
        return float(self.split(domain, "train").targets.mean())

    def used_domains(self) -> list[str]:
        """Domains whose splits this process loaded."""
        return sorted({k[0] for k in self._splits})

    # ------------------------------------------------------------ models
    def domain_of(self, tag: str) -> str:
        """The domain a model tag is trained on."""
        return self.models[tag][0]

    def n_seeds(self, tag: str) -> int:
        """How many training seeds a model tag gets in this study (velnet.study.registry.seeds_of)."""
        return registry.seeds_of(tag, self.experiments, self.s)

    def train_config(self, tag: str, seed_index: int = 0, render: bool = True) -> Config:
        """The training Config of a model tag's seed `seed_index` at this study's scale, its run folder keyed by it.

        With render False a missing dataset is not rendered (the run folder's key holds its path, not its frames)."""
        domain, target, *model_overrides = self.models[tag]
        data = self.dataset(domain) if render else self.dataset_path(domain)
        cfg = registry.train_config(self.cfg, target, str(data), seed_index, *model_overrides)
        return self.store.place(run_key(tag, seed_index), cfg)

    def summary_path(self, tag: str, seed_index: int = 0) -> Path:
        """Where a model's run writes summary.json (nothing rendered to find it)."""
        return self.store.run_dir(self.train_config(tag, seed_index, render=False)) / "summary.json"

    def run_history(self, tag: str, seed_index: int = 0):
        """metrics.csv of a model's run (one row an epoch: validation error, epoch_cpu_s), training it first if needed."""
        import pandas as pd

        self.model(tag, seed_index)
        return pd.read_csv(self.summary_path(tag, seed_index).parent / "metrics.csv")

    def step(self, what: str) -> None:
        """Show what the running experiment does now beside its name on the run bar."""
        self.bar.stage(f"{self.running}: {what}" if self.running else what)

    @property
    def inner_progress(self) -> bool:
        """Whether a render or a training shows a bar of its own (only where no run bar is shown)."""
        return self.progress and not self.bar.enabled

    def model(self, tag: str, seed_index: int = 0):
        """A trained model (eval mode), training or resuming it when its run is incomplete."""
        key = (tag, seed_index)
        if key in self._models:
            return self._models[key]
        if tag == "untrained":
            torch.manual_seed(self.cfg.train.seed)
            m = build_model(self.cfg.model).eval()
        else:
            cfg = self.train_config(tag, seed_index)
            run = self.store.run_dir(cfg)
            if not (run / "summary.json").is_file():
                if self.running and tag not in uses_models(experiment(self.running), self.s):
                    # A programming error, not bad input: the runner trains only what is declared.
                    raise RuntimeError(f"{self.running} uses model '{tag}' without listing it in USES_MODELS")
                self.bar.stage(f"train {run_key(tag, seed_index)}")
                with self.timed(f"train {tag}"):
                    train(cfg, resume=(run / "last.pt").is_file(), progress=self.inner_progress)
                self.built["trained"].append(cfg.train.name)
                self.bar.done(f"train {run_key(tag, seed_index)}")
            m, _ = model_from_checkpoint(run / "best.pt")
        self._models[key] = m
        return m

    def intervals(self, tag: str) -> dict:
        """Test coverage and width of a model's prediction intervals, from its summary.json."""
        self.model(tag)
        return read_json(self.summary_path(tag), "summary.json")["intervals"]

    def calibration(self, tag: str, seed_index: int = 0) -> dict:
        """A trained model's calibration (fitted on its validation split at the end of training; its best.pt)."""
        self.model(tag, seed_index)
        return load_checkpoint(self.summary_path(tag, seed_index).with_name("best.pt"))["calibration"]

    def predict(self, tag: str, domain: str, part: str | None = "test", seed_index: int = 0) -> tuple[Split, np.ndarray]:
        """(split, predictions in the model's target units) of a model on a domain."""
        model = self.model(tag, seed_index)
        s = self.split(domain, part, depth=bool(model.cfg.depth_input))  # a depth oracle reads the true depth too
        return s, predict_batches(model, s.images, batch_size=128, precision="auto",
                                  channels_last=True, exposure_s=s.exposure_s)

    def predict_seeds(self, tag: str, domain: str, part: str | None = "test") -> tuple[Split, np.ndarray]:
        """(split, predictions (n_seeds, N)) of every training seed of a model tag on a domain."""
        preds = [self.predict(tag, domain, part, k) for k in range(self.n_seeds(tag))]
        return preds[0][0], np.stack([p for _, p in preds])

    def model_runs(self, tags) -> list[tuple[str, int]]:
        """(tag, seed index) of every run the given tags need in this study."""
        return [(t, k) for t in tags for k in range(1 if t == "untrained" else self.n_seeds(t))]

    def fc7(self, tag: str, domain: str, part: str | None, layer: str = "fc7") -> np.ndarray:
        """Cached features of a model on a domain split: post-ReLU fc7, or a pooled conv block (inference.LAYERS)."""
        # Keyed by the exact model run and dataset, so a retrained model or re-rendered data never reuses features.
        name = self.store.untrained_name() if tag == "untrained" else self.train_config(tag).train.name
        path = self.store.features_path(name, self.dataset(domain), part, layer)
        existed = path.is_file()
        model, data = self.model(tag), self.split(domain, part)
        with self.timed("features"):
            feats = cached_fc7(path, model, data, layer)
        if not existed:
            self.built["features"].append(path.name)
        return feats

    # ------------------------------------------------------------ non-CNN baselines
    def baselines(self, domain: str) -> list[tuple[str, dict]]:
        """(name, scores) of the non-CNN speed estimates on a domain's test split (memoised)."""
        if domain not in self._baselines:
            te, tr = self.split(domain, "test"), self.split(domain, "train")
            with self.timed("baselines (flow, blur physics)"):
                self._baselines[domain] = baseline_scores(tr, te, self.camera(domain), workers=self.s.workers,
                                                          tone=self.render_config(domain).tone)
        return self._baselines[domain]

    def ego_baselines(self, domain: str, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Method -> (N, 6) ego-motion of the non-CNN estimates on the test frames `rows` of a domain (memoised)."""
        key = ("ego", domain, tuple(int(r) for r in rows))
        if key not in self._baselines:
            with self.timed("baselines (flow, blur physics)"):
                self._baselines[key] = ego_motion_baselines(self.split(domain, "test"), self.camera(domain), rows,
                                                            workers=self.s.workers)
        return self._baselines[key]

    def calibration_rows(self) -> list[dict]:
        """Test coverage and mean width of the 90 % intervals of every finished velocity model of this study."""
        rows = []
        for tag, (domain, target, *_) in self.models.items():
            # Only models whose dataset exists: asking for a run's path must not render a domain.
            if target != "speed_mps" or not (self.dataset_path(domain) / "labels.csv").is_file():
                continue
            path = self.summary_path(tag)  # seed 0: the model `velnet predict` users get
            if not path.is_file():
                continue
            iv = read_json(path, "summary.json").get("intervals")
            if not iv:
                continue
            rows.append({"model": tag, "coverage_target": iv["coverage_target"], "n": iv["n"],
                         **{f"{m}_{k}": iv[m][k] for m in ("absolute", "mc_dropout")
                            for k in ("coverage", "mean_width_mps")}})
        return rows

