"""`velnet run`: the study's experiments end to end, cached and resumable.

Datasets are rendered once per render config (cached by its hash under data_dir),
models trained once per (domain, target) (resumed from last.pt when interrupted),
fc7 features extracted once per (model, dataset), and each experiment's results
written to runs/<study>/results/<exp>.json, from which `velnet report` builds the reports.
What each experiment computes and reports lives in its own module (velnet/experiments/);
this module holds what they share: domains, models, caches and the non-CNN baselines.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import multiprocessing as mp
import subprocess
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from data_tools.config import atomic_write_json, to_dict
from data_tools.presets import preset_config, render_config_dict
from data_tools.render import RENDERER_VERSION, render_dataset

from .checkpoint import model_from_checkpoint
from .config import Config, ExperimentConfig
from .data import Split, load_split
from .errors import VelnetError
from .experiments import experiment
from .features import cached_fc7
from .model import build_model
from .train import predict_batches, regression_metrics, train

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
    "constrained": ("constrained", {}),
    "constrained_sharp": ("constrained", {"exposure_s": 0.0}),
    "places": ("places", {}),
    "blur_probe": ("blur_probe", {}),
}
# model tag -> (training domain, target)
MODELS = {
    "velocity_blurred": ("blurred", "speed_mps"),
    "velocity_blurred_c0": ("blurred_c0", "speed_mps"),
    "velocity_sharp": ("sharp", "speed_mps"),
    "velocity_sharp_c0": ("sharp_c0", "speed_mps"),
    "velocity_frame_avg": ("frame_avg", "speed_mps"),
    "velocity_dusk": ("dusk", "speed_mps"),
    "velocity_drone": ("drone", "speed_mps"),
    "velocity_constrained": ("constrained", "speed_mps"),
    "velocity_constrained_sharp": ("constrained_sharp", "speed_mps"),
    # The study's other-task baseline: the same VGG trained on an unrelated target (median scene depth).
    "othertask_depth": ("blurred", "median_depth_m"),
}



def git_revision() -> str:
    """The current git commit (with +dirty when the tree has changes), or 'unknown'."""
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).parent, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, cwd=Path(__file__).parent, timeout=10).stdout.strip()
        return (rev + ("+dirty" if dirty else "")) or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _train_job(cfg: Config, resume: bool, threads: int) -> str:
    """Train one model in a worker process on `threads` threads; returns its run name."""
    torch.set_num_threads(threads)
    train(cfg, resume=resume, progress=False)
    return cfg.train.name


def _star_train_job(args: tuple) -> str:
    """_train_job(*args), for Pool.imap_unordered."""
    return _train_job(*args)


class Study:
    """One study run: knows where everything lives and builds what is missing."""

    def __init__(self, cfg: ExperimentConfig, progress: bool = True):
        self.domains, self.models = dict(DOMAINS), dict(MODELS)
        for name in cfg.study.experiments:
            mod = experiment(name)
            self.domains.update(getattr(mod, "DOMAINS", {}))
            self.models.update(getattr(mod, "MODELS", {}))
        unknown = sorted(set(cfg.study.dataset_paths()) - set(self.domains))
        if unknown:
            raise VelnetError(f"study.datasets: unknown domain '{unknown[0]}' (choose from {', '.join(self.domains)})")
        self.cfg = cfg
        self.s = cfg.study
        self.progress = progress
        self.root = Path(self.s.runs_dir) / self.s.name
        self.actions = {"rendered": [], "trained": [], "features": []}
        self.timings: dict[str, float] = {}  # stage -> seconds, exclusive of the stages nested inside it
        self._stack: list[list] = []
        self._splits: dict = {}
        self._models: dict = {}
        self._baselines: dict = {}
        self._running: str | None = None  # the experiment being run, for the USES_MODELS check

    @contextlib.contextmanager
    def timed(self, stage: str):
        """Add the wall time spent inside, minus nested timed stages, to self.timings[stage]."""
        frame = [stage, time.perf_counter(), 0.0]
        self._stack.append(frame)
        try:
            yield
        finally:
            self._stack.pop()
            spent = time.perf_counter() - frame[1]
            self.timings[stage] = self.timings.get(stage, 0.0) + spent - frame[2]
            if self._stack:
                self._stack[-1][2] += spent

    # ------------------------------------------------------------ datasets
    def render_config(self, domain: str):
        """The RenderConfig of a domain at this study's scale."""
        preset, over = self.domains[domain]
        base = {"width": self.s.width, "height": self.s.height, "seed": self.s.seed,
                "n_sequences": self.s.n_sequences, "frames_per_sequence": self.s.frames_per_sequence}
        if preset == "places":
            base.update(n_sequences=self.s.probe_frames, frames_per_sequence=1)
        if preset == "blur_probe":
            # 30 % of the sequences for testing: enough motion-PSF test frames to carry a conclusion.
            base.update(n_sequences=max(3, self.s.blur_probe_frames // 10), frames_per_sequence=10,
                        split_fractions=(0.6, 0.1, 0.3))
        rc = preset_config(preset, {**base, **over})
        if self.s.exposure_scale != 1.0 and rc.exposure_s > 0:
            rc = preset_config(preset, {**base, **over, "exposure_s": rc.exposure_s * self.s.exposure_scale})
        return rc

    def dataset(self, domain: str) -> Path:
        """Path of a domain's dataset: a given folder, or a cached render (rendered when missing)."""
        given = self.s.dataset_paths()
        if domain in given:
            path = Path(given[domain])
            if not (path / "labels.csv").is_file():
                raise VelnetError(f"study.datasets: {path} (for '{domain}') is not a velnet dataset folder")
            return path
        rc = self.render_config(domain)
        key = hashlib.sha256(json.dumps([RENDERER_VERSION, render_config_dict(rc)], sort_keys=True).encode()
                             ).hexdigest()[:12]
        path = Path(self.s.data_dir) / f"{rc.preset}-{key}"
        if not (path / "manifest.json").is_file():
            if path.exists() and not any(path.iterdir()):
                path.rmdir()
            with self.timed(f"render {domain}"):
                render_dataset(rc, path, workers=self.s.workers, progress=self.progress, reuse_complete=True)
            self.actions["rendered"].append(domain)
        return path

    def split(self, domain: str, split: str | None, target: str = "speed_mps") -> Split:
        """A loaded split of a domain's dataset (memoised)."""
        key = (domain, split, target)
        if key not in self._splits:
            root = self.dataset(domain)
            with self.timed("load images"):
                self._splits[key] = load_split(root, split, (self.s.height, self.s.width), target)
        return self._splits[key]

    # ------------------------------------------------------------ models
    def train_config(self, tag: str) -> Config:
        """The training Config of a model tag at this study's scale."""
        domain, target = self.models[tag]
        c = self.cfg
        data = replace(c.data, path=str(self.dataset(domain)), image_width=self.s.width, image_height=self.s.height,
                       target=target)
        # The run folder is keyed by everything that shapes the model, so a changed config retrains.
        key = hashlib.sha256(json.dumps([to_dict(data), to_dict(c.model), to_dict(replace(c.train, name="", out_dir=""))],
                                        sort_keys=True).encode()).hexdigest()[:8]
        return Config(data=data, model=c.model,
                      train=replace(c.train, name=f"{tag}-{key}", out_dir=str(self.root / "models")))

    def model(self, tag: str):
        """A trained model (eval mode), training or resuming it when its run is incomplete."""
        if tag in self._models:
            return self._models[tag]
        if tag == "untrained":
            torch.manual_seed(self.cfg.train.seed)
            m = build_model(replace(self.cfg.model, pretrained=self.cfg.model.pretrained)).eval()
        else:
            cfg = self.train_config(tag)
            run = Path(cfg.train.out_dir) / cfg.train.name
            if not (run / "summary.json").is_file():
                if self._running and tag not in experiment(self._running).USES_MODELS:
                    # A programming error, not bad input: prepare_models trains only what is declared.
                    raise RuntimeError(f"{self._running} uses model '{tag}' without listing it in USES_MODELS")
                with self.timed(f"train {tag}"):
                    train(cfg, resume=(run / "last.pt").is_file(), progress=self.progress)
                self.actions["trained"].append(tag)
            m, _ = model_from_checkpoint(run / "best.pt")
        self._models[tag] = m
        return m

    def prepare_models(self, experiments: list[str]) -> None:
        """Render the datasets of, and train, every model the experiments use that has no finished run.

        With study.train_jobs > 1 on a CPU the models train side by side, each in its own process
        on torch's thread count // train_jobs threads: on a 2-core machine two one-thread runs train 1.4x the
        images per second of one two-thread run (small 64 px batches keep two threads half idle).
        """
        tags = list(dict.fromkeys(t for e in experiments for t in experiment(e).USES_MODELS))
        todo = [t for t in tags if not self._summary_path(t).is_file()]
        jobs = min(self.s.train_jobs, len(todo))
        if jobs <= 1 or torch.cuda.is_available():
            return  # each model is trained on first use, in this process
        cfgs = [self.train_config(t) for t in todo]  # renders any missing dataset first
        total = torch.get_num_threads()
        # Full rounds of `jobs` side by side; the models left over (fewer than `jobs`) share all the
        # threads instead of leaving cores idle while one one-thread run finishes.
        full = len(cfgs) - len(cfgs) % jobs
        rounds = [(cfgs[:full], jobs), (cfgs[full:], len(cfgs) - full)]
        from tqdm import tqdm

        with self.timed(f"train ({jobs} jobs, {len(todo)} models)"):
            bar = tqdm(total=len(cfgs), desc="train models", disable=not self.progress, dynamic_ncols=True)
            for group, n in rounds:
                if not group:
                    continue
                args = [(c, (Path(c.train.out_dir) / c.train.name / "last.pt").is_file(), max(1, total // n))
                        for c in group]
                with mp.get_context("spawn").Pool(n) as pool:
                    for _ in pool.imap_unordered(_star_train_job, args):
                        bar.update(1)
            bar.close()
        self.actions["trained"].extend(todo)

    def _summary_path(self, tag: str) -> Path:
        """Where a model's run writes summary.json."""
        cfg = self.train_config(tag)
        return Path(cfg.train.out_dir) / cfg.train.name / "summary.json"

    def run_summary(self, tag: str) -> dict:
        """summary.json of a model's finished run (training it first when needed)."""
        self.model(tag)
        return json.loads(self._summary_path(tag).read_text())

    def calibration_rows(self) -> list[dict]:
        """Test coverage and mean width of the 90 % intervals of every finished velocity model of this study."""
        rows = []
        for tag, (_, target) in self.models.items():
            path = self._summary_path(tag)
            if target != "speed_mps" or not path.is_file():
                continue
            iv = json.loads(path.read_text()).get("intervals")
            if not iv:
                continue
            rows.append({"model": tag, "coverage_target": iv["coverage_target"], "n": iv["n"],
                         **{f"{m}_{k}": iv[m][k] for m in ("absolute", "mc_dropout")
                            for k in ("coverage", "mean_width_mps")}})
        return rows

    def predict(self, tag: str, domain: str, split: str | None = "test") -> tuple[Split, np.ndarray]:
        """(split, predictions in the model's target units) of a model on a domain."""
        s = self.split(domain, split)
        return s, predict_batches(self.model(tag), s.images, batch_size=128, precision="bf16", channels_last=True)

    def fc7(self, tag: str, domain: str, split: str | None) -> np.ndarray:
        """Cached post-ReLU fc7 features of a model on a domain split."""
        # Keyed by the exact model run and dataset, so a retrained model or re-rendered data never reuses features.
        if tag == "untrained":
            model_key = "untrained-" + hashlib.sha256(json.dumps([to_dict(self.cfg.model), self.cfg.train.seed],
                                                                  sort_keys=True).encode()).hexdigest()[:8]
        else:
            model_key = self.train_config(tag).train.name
        path = self.root / "features" / f"{model_key}__{self.dataset(domain).name}__{split or 'all'}.npy"
        existed = path.is_file()
        model, data = self.model(tag), self.split(domain, split)
        with self.timed("features"):
            feats = cached_fc7(path, model, data)
        if not existed:
            self.actions["features"].append(path.name)
        return feats

    # ------------------------------------------------------------ shared by experiments
    def baseline_rows(self, domain: str, name_key: str, domain_key: str) -> list[dict]:
        """Rows for the non-CNN speed estimates (two-frame VO, blur physics) on a domain (memoised)."""
        if domain not in self._baselines:
            self.split(domain, "test")
            self.split(domain, "train")
            with self.timed("baselines (flow, blur physics)"):
                self._baselines[domain] = self._baseline_metrics(domain)
        return [{name_key: name, domain_key: domain, **m} for name, m in self._baselines[domain]]

    def _baseline_metrics(self, domain: str) -> list[tuple[str, dict]]:
        """(name, metrics) of the non-CNN speed estimates on a domain's test split."""
        from .baselines.apply import blur_physics_predictions, flow_predictions, ground_blur_predictions

        rc = self.render_config(domain)
        te = self.split(domain, "test")
        y = te.targets.numpy()
        train_mean = float(self.split(domain, "train").targets.mean())

        def metrics(pred: np.ndarray, n_possible: int) -> dict:
            """Metrics on the frames a method measured, the mean baseline on those same frames, and the share left."""
            ok = np.isfinite(pred)
            corr = (float(np.corrcoef(y[ok], pred[ok])[0, 1]) if ok.sum() > 2 and np.std(pred[ok]) > 0
                    and np.std(y[ok]) > 0 else float("nan"))
            return {**regression_metrics(y[ok], pred[ok]), "corr": corr,
                    "baseline_mae_mps": regression_metrics(y[ok], np.full(int(ok.sum()), train_mean))["mae_mps"],
                    "unmeasured_frac": float(1 - ok.sum() / max(n_possible, 1))}

        rows = []
        flow = flow_predictions(te, 1.0 / rc.frame_rate_hz, rc.camera_height_m, rc.fov_deg, rc.pitch_deg,
                                workers=self.s.workers)
        pairs = set(zip(te.labels.sequence, te.labels.frame))
        has_next = np.array([(s, f + 1) in pairs for s, f in zip(te.labels.sequence, te.labels.frame)])
        rows.append(("two_frame_ground_plane_vo", metrics(flow, int(has_next.sum()))))
        if rc.exposure_s > 0:
            blur, depth = blur_physics_predictions(self.split(domain, "train"), te, rc.fov_deg)
            rows.append((f"classical_blur_physics(depth {depth:.1f} m)", metrics(blur, len(y))))
            gb = ground_blur_predictions(te, rc.camera_height_m, rc.fov_deg, rc.pitch_deg, workers=self.s.workers)
            rows.append(("single_image_ground_blur", metrics(gb, len(y))))
        return rows

    # ------------------------------------------------------------ the run
    def run(self) -> dict:
        """Run every listed experiment whose results are missing, then write the reports."""
        from .report import write_reports

        results_dir = self.root / "results"

        def done(exp: str) -> bool:
            """Whether exp's results exist for this very config."""
            path = results_dir / f"{exp}.json"
            return path.is_file() and json.loads(path.read_text()).get("meta", {}).get("config") == to_dict(self.cfg)

        pending = [e for e in self.s.experiments if not done(e)]
        self.prepare_models(pending)
        for exp in pending:
            path = results_dir / f"{exp}.json"
            if self.progress:
                print(f"[{self.s.name}] {exp}", flush=True)
            with self.timed(f"{exp} (probes, metrics)"):
                self._running = exp
                try:
                    result = experiment(exp).run(self)
                finally:
                    self._running = None
            result["meta"] = {"experiment": exp, "study": to_dict(self.s), "config": to_dict(self.cfg),
                              "git_revision": git_revision(),
                              "datasets": {d: str(self.dataset(d)) for d in self._used_domains()}}
            atomic_write_json(path, result)
        atomic_write_json(results_dir / "calibration.json", {"intervals": self.calibration_rows()})
        atomic_write_json(self.root / "config.json", to_dict(self.cfg))
        with self.timed("reports"):
            write_reports(self.root, Path(self.s.reports_dir))
        atomic_write_json(self.root / "timings.json", {"stages_s": self.timings, "total_s": sum(self.timings.values())})
        return self.actions

    def timing_lines(self) -> list[str]:
        """The stage breakdown of this run, longest first, with render and train stages summed too."""
        total = sum(self.timings.values())
        lines = [f"stage timings ({total:.0f} s in all):"]
        for group in ("render", "train"):
            t = sum(v for k, v in self.timings.items() if k.startswith(group + " "))
            if t:
                lines.append(f"  {group + ' (all)':<40} {t:8.1f} s  {t / max(total, 1e-9):6.1%}")
        for k, v in sorted(self.timings.items(), key=lambda kv: -kv[1]):
            lines.append(f"  {k:<40} {v:8.1f} s  {v / max(total, 1e-9):6.1%}")
        return lines

    def _used_domains(self) -> list[str]:
        """Domains whose splits this process loaded."""
        return sorted({k[0] for k in self._splits})


def run_study(cfg: ExperimentConfig, progress: bool = True) -> tuple[dict, list[str]]:
    """Run a study config (the `velnet run` library function); returns what it built and the stage timings."""
    study = Study(cfg, progress)
    actions = study.run()
    return actions, study.timing_lines()
