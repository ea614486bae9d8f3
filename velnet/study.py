"""`velnet run`: the study's experiments 1-5 end to end, cached and resumable.

Datasets are rendered once per render config (cached by its hash under data_dir),
models trained once per (domain, target) (resumed from last.pt when interrupted),
fc7 features extracted once per (model, dataset), and each experiment's results
written to runs/<study>/results/<exp>.json, from which `velnet report` builds the reports.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from data_tools.config import atomic_write_json, to_dict
from data_tools.metrics import gradient_blur_metric
from data_tools.presets import preset_config, render_config_dict
from data_tools.render import RENDERER_VERSION, render_dataset
from data_tools.scene import INDOOR_CLASSES

from .checkpoint import model_from_checkpoint
from .config import Config, ExperimentConfig
from .data import Split, load_split
from .errors import VelnetError
from .features import cached_fc7, input_saliency, periphery_fraction
from .model import build_model
from .probes import (REGRESSORS, angle_error_deg, angle_to_target, fit_predict, linear_class_probe, r2_score,
                     target_to_angle)
from .train import predict_batches, regression_metrics, train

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
# The study's numbers (seed 001): MAE in m/s.
STUDY_MAE = {("blurred", "blurred"): 3.15, ("sharp", "sharp"): 4.83, ("blurred", "sharp"): 6.70,
             ("sharp", "blurred"): 6.81, ("dusk", "dusk"): 4.06, ("drone", "drone"): 0.51,
             ("frame_avg", "frame_avg"): 5.3}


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


class Study:
    """One study run: knows where everything lives and builds what is missing."""

    def __init__(self, cfg: ExperimentConfig, progress: bool = True):
        unknown = sorted(set(cfg.study.dataset_paths()) - set(DOMAINS))
        if unknown:
            raise VelnetError(f"study.datasets: unknown domain '{unknown[0]}' (choose from {', '.join(DOMAINS)})")
        self.cfg = cfg
        self.s = cfg.study
        self.progress = progress
        self.root = Path(self.s.runs_dir) / self.s.name
        self.actions = {"rendered": [], "trained": [], "features": []}
        self._splits: dict = {}
        self._models: dict = {}
        self._baselines: dict = {}

    # ------------------------------------------------------------ datasets
    def render_config(self, domain: str):
        """The RenderConfig of a domain at this study's scale."""
        preset, over = DOMAINS[domain]
        base = {"width": self.s.width, "height": self.s.height, "seed": self.s.seed,
                "n_sequences": self.s.n_sequences, "frames_per_sequence": self.s.frames_per_sequence}
        if preset == "places":
            base.update(n_sequences=self.s.probe_frames, frames_per_sequence=1)
        if preset == "blur_probe":
            base.update(n_sequences=max(3, self.s.probe_frames // 10), frames_per_sequence=10)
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
            render_dataset(rc, path, workers=self.s.workers, progress=self.progress)
            self.actions["rendered"].append(domain)
        return path

    def split(self, domain: str, split: str | None, target: str = "speed_mps") -> Split:
        """A loaded split of a domain's dataset (memoised)."""
        key = (domain, split, target)
        if key not in self._splits:
            self._splits[key] = load_split(self.dataset(domain), split, (self.s.height, self.s.width), target)
        return self._splits[key]

    # ------------------------------------------------------------ models
    def train_config(self, tag: str) -> Config:
        """The training Config of a model tag at this study's scale."""
        domain, target = MODELS[tag]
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
                train(cfg, resume=(run / "last.pt").is_file(), progress=self.progress)
                self.actions["trained"].append(tag)
            m, _ = model_from_checkpoint(run / "best.pt")
        self._models[tag] = m
        return m

    def predict(self, tag: str, domain: str, split: str | None = "test") -> tuple[Split, np.ndarray]:
        """(split, predictions in the model's target units) of a model on a domain."""
        s = self.split(domain, split)
        return s, predict_batches(self.model(tag), s.images, batch_size=128, precision="bf16")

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
        feats = cached_fc7(path, self.model(tag), self.split(domain, split))
        if not existed:
            self.actions["features"].append(path.name)
        return feats

    # ------------------------------------------------------------ experiments
    def exp1(self) -> dict:
        """Velocity regression on blurred, against the mean and other-task fc7 baselines."""
        rows, seq = [], {}
        for tag in ("velocity_blurred", "velocity_blurred_c0"):
            domain = MODELS[tag][0]
            s, pred = self.predict(tag, domain)
            rows.append({"model": tag, "test_domain": domain, **regression_metrics(s.targets.numpy(), pred)})
            train_mean = float(self.split(domain, "train").targets.mean())
            rows.append({"model": f"mean_baseline({domain})", "test_domain": domain,
                         **regression_metrics(s.targets.numpy(), np.full(len(s), train_mean))})
            seq[tag] = {"sequence": s.labels.sequence.tolist(), "frame": s.labels.frame.tolist(),
                        "speed_mps": s.targets.tolist(), "pred_mps": pred.tolist()}
        tr, te = self.split("blurred", "train"), self.split("blurred", "test")
        Xtr, Xte = self.fc7("othertask_depth", "blurred", "train"), self.fc7("othertask_depth", "blurred", "test")
        for reg in REGRESSORS:
            pred = fit_predict(reg, Xtr, tr.targets.numpy(), Xte, seed=self.s.seed)
            rows.append({"model": f"othertask_depth_fc7+{reg}", "test_domain": "blurred",
                         **regression_metrics(te.targets.numpy(), pred)})
            if reg == "mlp":
                seq["othertask_depth_fc7+mlp"] = {"sequence": te.labels.sequence.tolist(),
                                                  "frame": te.labels.frame.tolist(),
                                                  "speed_mps": te.targets.tolist(), "pred_mps": pred.tolist()}
        rows += self._baseline_rows("blurred", "model", "test_domain")
        return {"metrics": rows, "sequences": seq, "needles": self._needles("blurred")}

    def _needles(self, domain: str, step: int = 4) -> dict:
        """Flow between the first two test frames, and the flow left after removing the fitted ego-motion."""
        from .baselines.flow import dense_flow, ego_flow, fit_ego_motion

        te = self.split(domain, "test")
        a = te.images[0].permute(1, 2, 0).numpy()
        b = te.images[1].permute(1, 2, 0).numpy()
        flow = dense_flow(a, b)
        em = fit_ego_motion(flow)
        resid = flow - ego_flow(em, flow.shape[:2])
        sl = (slice(step // 2, None, step), slice(step // 2, None, step))
        return {"image": te.labels.image[0], "frame_png": a.tolist(), "step": step,
                "flow": flow[sl].round(3).tolist(), "residual": resid[sl].round(3).tolist(),
                "ego": {"tx_px": em.tx, "ty_px": em.ty, "rotation_rad": em.rotation, "scale": em.scale},
                "speed_mps": float(te.targets[0])}

    def _baseline_rows(self, domain: str, name_key: str, domain_key: str) -> list[dict]:
        """Rows for the classical blur-physics and two-frame optical-flow speed estimates on a domain (memoised)."""
        if domain not in self._baselines:
            self._baselines[domain] = self._baseline_metrics(domain)
        return [{name_key: name, domain_key: domain, **m} for name, m in self._baselines[domain]]

    def _baseline_metrics(self, domain: str) -> list[tuple[str, dict]]:
        """(name, metrics) of the non-CNN speed estimates on a domain's test split."""
        from .baselines.apply import blur_physics_predictions, flow_predictions

        rc = self.render_config(domain)
        te = self.split(domain, "test")
        y = te.targets.numpy()
        rows = []
        flow = flow_predictions(te, 1.0 / rc.frame_rate_hz, rc.camera_height_m, rc.fov_deg, rc.pitch_deg)
        ok = np.isfinite(flow)
        rows.append(("two_frame_optical_flow", regression_metrics(y[ok], flow[ok])))
        if rc.exposure_s > 0:
            blur, depth = blur_physics_predictions(self.split(domain, "train"), te, rc.fov_deg)
            ok = np.isfinite(blur)
            rows.append((f"classical_blur_physics(depth {depth:.1f} m)", regression_metrics(y[ok], blur[ok])))
        return rows

    def exp2(self) -> dict:
        """Blur probe: PSF length, angle and Gaussian sigma regressed from frozen fc7 features."""
        tr, te = self.split("blur_probe", "train"), self.split("blur_probe", "test")
        rows, per_kernel = [], []
        for feats in ("velocity_blurred", "untrained", "othertask_depth"):
            Xtr, Xte = self.fc7(feats, "blur_probe", "train"), self.fc7(feats, "blur_probe", "test")
            for target, kind in (("psf_length_px", "motion"), ("psf_angle_deg", "motion"),
                                 ("gauss_sigma_px", "gaussian")):
                mtr = (tr.labels.blur_kind == kind).to_numpy()
                mte = (te.labels.blur_kind == kind).to_numpy()
                if mtr.sum() < 4 or mte.sum() < 2:
                    continue
                ytr = tr.labels[target].to_numpy(float)[mtr]
                yte = te.labels[target].to_numpy(float)[mte]
                for reg in REGRESSORS:
                    if target == "psf_angle_deg":
                        pred = target_to_angle(fit_predict(reg, Xtr[mtr], angle_to_target(ytr), Xte[mte],
                                                           seed=self.s.seed))
                        err = angle_error_deg(pred, yte)
                        r2 = r2_score(angle_to_target(yte).ravel(), angle_to_target(pred).ravel())
                    else:
                        pred = fit_predict(reg, Xtr[mtr], ytr, Xte[mte], seed=self.s.seed)
                        err = np.abs(pred - yte)
                        r2 = r2_score(yte, pred)
                    rows.append({"features": feats, "target": target, "regressor": reg, "mae": float(err.mean()),
                                 "r2": r2, "n": int(mte.sum())})
                    for k in np.unique(yte):
                        p = pred[yte == k]
                        per_kernel.append({"features": feats, "target": target, "regressor": reg,
                                           "true": float(k), "mean_pred": float(p.mean()),
                                           "std_pred": float(p.std()), "n": int(len(p))})
        return {"metrics": rows, "per_kernel": per_kernel}

    def exp3(self) -> dict:
        """Context probe: velocity networks on places; per-class predicted speed; linear class probe."""
        rows, probes = [], []
        for tag in ("velocity_blurred", "velocity_blurred_c0"):
            s, pred = self.predict(tag, "places", None)
            for cls, g in s.labels.assign(pred=pred).groupby("scene_class"):
                rows.append({"model": tag, "scene_class": cls, "indoor": bool(cls in INDOOR_CLASSES),
                             "mean_pred_mps": float(g.pred.mean()), "std_pred_mps": float(g.pred.std(ddof=0)),
                             "true_mean_mps": float(g.speed_mps.mean()), "true_min_mps": float(g.speed_mps.min()),
                             "true_max_mps": float(g.speed_mps.max()), "n": int(len(g))})
            tr, te = self.split("places", "train"), self.split("places", "test")
            probe = linear_class_probe(self.fc7(tag, "places", "train"), tr.labels.scene_class.to_numpy(),
                                       self.fc7(tag, "places", "test"), te.labels.scene_class.to_numpy(),
                                       seed=self.s.seed)
            probes.append({"model": tag, **probe})
        return {"context": rows, "class_probe": probes}

    def exp4(self) -> dict:
        """Cross-domain grid, validity controls, the gradient blur metric, and saliency."""
        pairs = [("blurred", "blurred"), ("blurred", "sharp"), ("sharp", "sharp"), ("sharp", "blurred"),
                 ("frame_avg", "frame_avg"), ("blurred", "dusk"), ("dusk", "dusk"), ("drone", "drone"),
                 ("blurred_c0", "blurred_c0"), ("sharp_c0", "sharp_c0")]
        rows = []
        for train_d, test_d in pairs:
            s, pred = self.predict(f"velocity_{train_d}", test_d)
            m = regression_metrics(s.targets.numpy(), pred)
            y = s.targets.numpy()
            rng = float(y.max() - y.min()) if len(y) else float("nan")
            base = regression_metrics(y, np.full(len(y), float(self.split(test_d, "train").targets.mean())))
            corr = float(np.corrcoef(y, pred)[0, 1]) if len(y) > 2 and np.std(pred) > 0 and np.std(y) > 0 else 0.0
            rows.append({"train_domain": train_d, "test_domain": test_d, "mae_mps": m["mae_mps"], "corr": corr,
                         "pred_std_mps": float(np.std(pred)), "true_std_mps": float(np.std(y)),
                         "n_sequences": int(s.labels.sequence.nunique()),
                         "mae_frac_range": m["mae_mps"] / rng if rng > 0 else float("nan"),
                         "study_mae_mps": STUDY_MAE.get((train_d, test_d)), "rmse_mps": m["rmse_mps"], "r2": m["r2"],
                         "baseline_mae_mps": base["mae_mps"], "n": m["n"]})
        for d in ("blurred", "sharp", "dusk"):
            for r in self._baseline_rows(d, "train_domain", "test_domain"):
                y = self.split(d, "test").targets.numpy()
                rng = float(y.max() - y.min())
                mean = float(self.split(d, "train").targets.mean())
                rows.append({**r, "mae_frac_range": r["mae_mps"] / rng if rng > 0 else float("nan"),
                             "study_mae_mps": None,
                             "baseline_mae_mps": regression_metrics(y, np.full(len(y), mean))["mae_mps"]})
        grad = []
        for d in ("blurred", "sharp", "frame_avg", "dusk", "drone"):
            s = self.split(d, "test")
            vals = [gradient_blur_metric(s.images[i].permute(1, 2, 0).numpy()) for i in range(len(s))]
            grad.append({"domain": d, "gradient_metric": float(np.median(vals)), "n": len(vals)})
        sal = {}
        for tag, d in (("velocity_blurred", "blurred"), ("velocity_sharp", "sharp")):
            s = self.split(d, "test")
            idx = np.linspace(0, len(s) - 1, min(len(s), 32)).astype(int)
            maps = input_saliency(self.model(tag), s.images[idx])
            pick = np.linspace(0, len(idx) - 1, self.s.saliency_images).astype(int)
            show = idx[pick]
            sal[tag] = {"periphery_fraction_mean": float(periphery_fraction(maps).mean()),
                        "periphery_area_fraction": 1 - 0.25, "n": int(len(idx)),
                        "images": [s.labels.image[i] for i in show], "domain": d,
                        "maps": maps[pick].round(6).tolist()}
        return {"cross_domain": rows, "gradient_metric": grad, "saliency": sal}

    def exp5(self) -> dict:
        """Constrained context: one scene, speed varies; blurred model vs the sharp control."""
        rows = []
        for tag, d in (("velocity_constrained", "constrained"), ("velocity_constrained_sharp", "constrained_sharp")):
            s, pred = self.predict(tag, d)
            base = regression_metrics(s.targets.numpy(), np.full(len(s), float(self.split(d, "train").targets.mean())))
            rows.append({"model": tag, "train_domain": d, "test_domain": d,
                         **regression_metrics(s.targets.numpy(), pred), "baseline_mae_mps": base["mae_mps"]})
        return {"constrained": rows}

    # ------------------------------------------------------------ the run
    def run(self) -> dict:
        """Run every listed experiment whose results are missing, then write the reports."""
        from .report import write_reports

        results_dir = self.root / "results"
        for exp in self.s.experiments:
            path = results_dir / f"{exp}.json"
            if path.is_file() and json.loads(path.read_text()).get("meta", {}).get("config") == to_dict(self.cfg):
                continue  # done with this very config
            if self.progress:
                print(f"[{self.s.name}] {exp}", flush=True)
            result = getattr(self, exp)()
            result["meta"] = {"experiment": exp, "study": to_dict(self.s), "config": to_dict(self.cfg),
                              "git_revision": git_revision(),
                              "datasets": {d: str(self.dataset(d)) for d in self._used_domains()}}
            atomic_write_json(path, result)
        atomic_write_json(self.root / "config.json", to_dict(self.cfg))
        write_reports(self.root, Path(self.s.reports_dir))
        return self.actions

    def _used_domains(self) -> list[str]:
        """Domains whose splits this process loaded."""
        return sorted({k[0] for k in self._splits})


def run_study(cfg: ExperimentConfig, progress: bool = True) -> dict:
    """Run a study config (the `velnet run` library function); returns what it had to build."""
    return Study(cfg, progress).run()
