"""What an experiment may ask of the study that runs it: a small typed interface, not the study object."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np

from ..data import Split

if TYPE_CHECKING:
    import pandas as pd


class StudyContext(Protocol):
    """The study as an experiment sees it; domains and model tags are those of velnet.study.registry."""

    seed: int  # the study's seed: probes, bootstrap intervals
    saliency_images: int  # how many saliency maps a figure shows
    workers: int  # processes a CPU-bound step of an experiment may use (study.workers)
    bound_scale: tuple[int, int, int]  # exp11: (test sequences bounded, frames the oracle reads, its noise draws)
    ego_bound_sequences: int  # exp10: test sequences a set whose middle frame gets the six-axis bound (0: none)
    skip_domains: tuple[str, ...]  # domains an experiment leaves out where it can (study.skip_domains)

    def step(self, what: str) -> None:
        """Say what the experiment does now, in a few words (the run bar shows them beside its name)."""

    def split(self, domain: str, part: str | None, target: str | tuple[str, ...] = "speed_mps") -> Split:
        """One split ('train', 'val', 'test', None for all) of a domain's dataset, in memory (targets (N,) or (N, D))."""

    def dataset(self, domain: str):
        """The folder (pathlib.Path) of a domain's dataset, rendered first where it is not yet there."""

    def render_config(self, domain: str):
        """The RenderConfig (data_tools.presets) a domain is rendered with at this study's scale."""

    def train_mean(self, domain: str) -> float:
        """The mean speed (m/s) of a domain's training split: the mean baseline's one answer."""

    def domain_of(self, tag: str) -> str:
        """The domain a model tag is trained on."""

    def camera(self, domain: str):
        """The camera (data_tools.camera.Camera) of a domain's frames at this study's scale."""

    def exposure_s(self, domain: str) -> float:
        """The exposure (s) a domain is rendered with at this study's scale (0 for a sharp shutter)."""

    def model(self, tag: str):
        """A trained model (eval mode), or 'untrained' for the untrained network."""

    def predict(self, tag: str, domain: str, part: str | None = "test") -> tuple[Split, np.ndarray]:
        """(split, predictions in m/s) of a model on a domain's split."""

    def predict_seeds(self, tag: str, domain: str, part: str | None = "test") -> tuple[Split, np.ndarray]:
        """(split, predictions (n_seeds, N) in m/s) of every training seed of a model (SEEDED_MODELS) on a domain."""

    def fc7(self, tag: str, domain: str, part: str | None, layer: str = "fc7") -> np.ndarray:
        """Features (N, D) of a model on a domain's split (cached): post-ReLU fc7, or a pooled conv block
        ('conv3', 'conv4', 'conv5')."""

    def run_history(self, tag: str, seed_index: int = 0) -> pd.DataFrame:
        """metrics.csv of a model's run: one row an epoch (validation error, epoch_cpu_s)."""

    def intervals(self, tag: str) -> dict:
        """Test coverage and width of a model's calibrated prediction intervals (its summary.json)."""

    def calibration(self, tag: str, seed_index: int = 0) -> dict:
        """A trained model's calibration (velnet.calibration.fit_calibration's, from its validation split)."""

    def baselines(self, domain: str) -> list[tuple[str, dict]]:
        """(name, scores) of the non-CNN speed estimates (two-frame VO, blur physics) on a domain's test split."""

    def ego_baselines(self, domain: str, rows: np.ndarray) -> dict[str, np.ndarray]:
        """Method -> (N, 6) camera-frame ego-motion (vx, vy, vz m/s, wx, wy, wz deg/s) of the non-CNN estimates on
        the test frames `rows` of a domain; NaN rows elsewhere and where a method cannot measure."""
