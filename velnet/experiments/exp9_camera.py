"""Experiment 9 (beyond the study): Table 1 and Table 2 through a camera: blur, optics, noise or processing?

The study compared a real camera (KITTI) with a renderer (virtual KITTI). velnet renders both: a
KITTI-like camera (`kitti_camera`: auto exposure up to 2 ms, lens, Bayer filter, photon noise, sRGB)
and a clean vKITTI-like render of the same scenes (`vkitti_like`). Test sets hold the scenes and poses
fixed (one world seed of exp9's own) and take one part of the camera away at a time, so each factor is
an intervention, not a correlation:

- Table 1 decomposed: the study's gradient metric in a 2 x 2 of motion blur (off/on) x camera (off/on),
  as the ratio clean-sharp / cell beside the study's vKITTI / KITTI 1.127;
- Table 2 decomposed: a model trained on each domain tested in domain, across, and on every
  one-factor-removed test set; the MAE change says which factor the model's error follows;
- the study's controls through the camera: blur alone (coupling 0) and the one-scene positive control,
  each against its still-exposure twin.
Intervals resample test sequences (paired: the same scenes in every test set) and training seeds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from data_tools.metrics import gradient_blur_metric
from data_tools.presets import PRESETS

from ..controls import NO_SKILL_RATIO, r2_control, ratio_control
from ..scoring import score
from ..stats import hierarchical_bootstrap, mae_ci, sequence_bootstrap
from ..tables import md_table, write_csv
from .context import StudyContext

NAME = "exp9"
TITLE = "Experiment 9: a camera, not a renderer"

CAMERA_SEED = 2 ** 31 + 9  # the test sets' own world: no training scene reappears in them
CLEAN = {"lens_sigma_px": 0.0, "cfa": "none", "sensor": "simple", "tone": "gamma"}
# test set -> (what it is, kitti_camera overrides), or the vKITTI-like render for "vkitti".
VARIANTS = {
    "kitti": ("KITTI-like camera, blur on", {}),
    "kitti_still": ("camera on, no motion during the exposure", {"blur_speed_scale": 0.0}),
    "kitti_no_lens": ("camera without its lens blur", {"lens_sigma_px": 0.0}),
    "kitti_no_cfa": ("camera without the Bayer filter", {"cfa": "none"}),
    "kitti_no_noise": ("camera without sensor noise", {"full_well_e": 1e7, "read_noise_e": 0.0}),
    "kitti_gamma": ("camera with the clean render's tone curve", {"tone": "gamma"}),
    # The clean render's mean linear level is about 0.46 (its metering at light_per_s 1000: 0.31-0.57 ms for 0.18).
    "kitti_bright": ("camera metering to the clean render's mean level", {"ae_target": 0.46}),
    "kitti_clean": ("camera off, blur on (auto exposure kept)", CLEAN),
    "vkitti": ("vKITTI-like: camera off, blur off", None),
}
TEST_ONLY = {"test_only": True, "seed": CAMERA_SEED, "test_seed": CAMERA_SEED}
DOMAINS = {
    "kitti_camera": ("kitti_camera", {}),
    "vkitti_like": ("vkitti_like", {}),
    **{f"cam9_{v}": ("vkitti_like", dict(TEST_ONLY)) if over is None else ("kitti_camera", {**over, **TEST_ONLY})
       for v, (_, over) in VARIANTS.items()},
}
# The study's controls again through the KITTI-like camera: blur alone (coupling 0) and the one-scene positive
# control, each beside its still-exposure twin (same light and noise, no motion during the exposure).
CAMERA_KEYS = {k: v for k, v in PRESETS["kitti_camera"].items() if k not in ("fov_deg", "exposure_s")}
CONTROL_DOMAINS = {
    "kitti_camera_c0": ("kitti_camera", {"context_coupling": 0.0}),
    "kitti_camera_c0_still": ("kitti_camera", {"context_coupling": 0.0, "blur_speed_scale": 0.0}),
    "constrained_camera": ("constrained", dict(CAMERA_KEYS)),
    "constrained_camera_still": ("constrained", {**CAMERA_KEYS, "blur_speed_scale": 0.0}),
}
DOMAINS.update(CONTROL_DOMAINS)
MODELS = {"velocity_kitti_camera": ("kitti_camera", "speed_mps"), "velocity_vkitti_like": ("vkitti_like", "speed_mps"),
          **{f"velocity_{d}": (d, "speed_mps") for d in CONTROL_DOMAINS}}
TRAINED = (("kitti_camera", "velocity_kitti_camera", "kitti"), ("vkitti_like", "velocity_vkitti_like", "vkitti"))
# (domain, control, measure, target op, target)
CONTROLS = (("kitti_camera_c0", "positive: blur alone through the KITTI-like camera (kitti_camera_c0)", "ratio", "<=",
             0.5),
            ("kitti_camera_c0_still", "negative: the same, still exposure (kitti_camera_c0_still)", "ratio", ">=",
             NO_SKILL_RATIO),
            ("constrained_camera", "positive: constrained through the KITTI-like camera (constrained_camera)", "r2",
             ">=", 0.9),
            ("constrained_camera_still", "negative: the same, still exposure (constrained_camera_still)", "ratio",
             ">=", NO_SKILL_RATIO))
USES_MODELS = ()
SEEDED_MODELS = (*(tag for _, tag, _ in TRAINED), *(f"velocity_{d}" for d in CONTROL_DOMAINS))
# 2 x 2 of Table 1: (blur, camera) -> test set
CELLS = {("off", "off"): "vkitti", ("on", "off"): "kitti_clean", ("off", "on"): "kitti_still", ("on", "on"): "kitti"}
TABLE1_COLUMNS = ("motion_blur", "camera", "test_set", "what", "gradient_metric", "clean_over_cell", "lo", "hi",
                  "study_vkitti_over_kitti", "n", "n_sequences")
TABLE2_COLUMNS = ("model", "home", "test_set", "what", "mae_mps", "mae_lo", "mae_hi", "over_in_domain", "lo", "hi",
                  "study_mae_mps", "mean_exposure_ms", "median_blur_px_max", "n_seeds", "n", "n_test_sequences")
CONTROL_SCORE_KEYS = ("mae_mps", "baseline_mae_mps", "mae_over_baseline", "ratio_lo", "ratio_hi", "ratio_seed_sd", "r2",
                      "r2_lo", "r2_hi", "r2_seed_sd", "n_seeds", "n")
STUDY_GRADIENT_RATIO = 892.0 / 791.6  # vKITTI / KITTI, the study's Table 1
STUDY_MAE = {("kitti", "kitti"): 3.15, ("vkitti", "vkitti"): 4.83, ("kitti", "vkitti"): 6.70,
             ("vkitti", "kitti"): 6.81}


def _gradient_metrics(study: StudyContext, variant: str) -> tuple[np.ndarray, np.ndarray]:
    """(gradient metric per test frame, sequence ids) of a test set."""
    s = study.split(f"cam9_{variant}", "test")
    vals = np.array([gradient_blur_metric(s.images[i].permute(1, 2, 0).numpy()) for i in range(len(s))])
    return vals, s.labels.sequence.to_numpy()


def table1(study: StudyContext) -> list[dict]:
    """Gradient metric (median over frames) and clean-sharp / it, paired by sequence: the 2 x 2, then every test set.

    Rows past the 2 x 2 are the camera with one part removed: how much of the camera's cell each part makes.
    """
    ref, seqs = _gradient_metrics(study, CELLS[("off", "off")])
    rows = []
    others = [("on", "on (less one part)", v) for v in VARIANTS if v not in CELLS.values()]
    for blur, camera, v in [(b, c, v) for (b, c), v in CELLS.items()] + others:
        g, seqs_v = _gradient_metrics(study, v)
        if not np.array_equal(seqs, seqs_v):
            raise RuntimeError(f"exp9: cam9_{v} does not hold the sequences of cam9_vkitti")
        est, lo, hi = sequence_bootstrap(lambda i, g=g: float(np.median(ref[i]) / np.median(g[i])), seqs,
                                         seed=study.seed)
        rows.append({"motion_blur": blur, "camera": camera, "test_set": v, "what": VARIANTS[v][0],
                     "gradient_metric": float(np.median(g)),
                     "clean_over_cell": est, "lo": lo, "hi": hi, "study_vkitti_over_kitti": STUDY_GRADIENT_RATIO,
                     "n": int(len(g)), "n_sequences": int(len(np.unique(seqs)))})
    return rows


def table2(study: StudyContext) -> list[dict]:
    """MAE of each trained model on every test set, and its ratio to the model's in-domain MAE (paired)."""
    rows = []
    for _train_domain, tag, home in TRAINED:
        s_home, p_home = study.predict_seeds(tag, f"cam9_{home}")
        y_home = s_home.targets.numpy()
        e_home = np.abs(p_home - y_home[None])
        seqs = s_home.labels.sequence.to_numpy()
        for v, (what, _) in VARIANTS.items():
            s, p = study.predict_seeds(tag, f"cam9_{v}")
            y = s.targets.numpy()
            if not (np.array_equal(s.labels.sequence.to_numpy(), seqs) and np.allclose(y, y_home)):
                raise RuntimeError(f"exp9: cam9_{v} does not hold the scenes and speeds of cam9_{home}")
            e = np.abs(p - y[None])
            mae, mae_lo, mae_hi = mae_ci(y, p, seqs, seed=study.seed)
            ratio, lo, hi = hierarchical_bootstrap(
                lambda k, i, e=e, h=e_home: e[np.ix_(k, i)].mean() / max(h[np.ix_(k, i)].mean(), 1e-12), len(e), seqs,
                seed=study.seed)
            rows.append({"model": tag, "home": home, "test_set": v, "what": what, "mae_mps": mae, "mae_lo": mae_lo,
                         "mae_hi": mae_hi, "over_in_domain": ratio, "lo": lo, "hi": hi,
                         "study_mae_mps": STUDY_MAE.get((home, v), float("nan")),
                         "mean_exposure_ms": 1000.0 * float(s.labels.exposure_s.mean()),
                         "median_blur_px_max": float(s.labels.blur_px_max.median()),
                         "n_seeds": int(len(p)), "n": int(len(y)), "n_test_sequences": int(len(np.unique(seqs)))})
    return rows


def camera_controls(study: StudyContext) -> tuple[list[dict], list[dict]]:
    """(score rows, control rows) of the controls through the camera, each on its own domain's test split."""
    rows, controls = [], []
    for d, name, measure, op, target in CONTROLS:
        s, preds = study.predict_seeds(f"velocity_{d}", d)
        y, seqs = s.targets.numpy(), s.labels.sequence.to_numpy()
        m = score(y, preds, study.train_mean(d), seqs, seed=study.seed)
        n_seq = int(len(np.unique(seqs)))
        rows.append({"domain": d, **{k: m.get(k, float("nan")) for k in CONTROL_SCORE_KEYS}, "n_test_sequences": n_seq,
                     "mean_exposure_ms": 1000.0 * float(s.labels.exposure_s.mean()),
                     "median_blur_px_max": float(s.labels.blur_px_max.median())})
        judge = r2_control if measure == "r2" else ratio_control
        controls.append(judge(name, m, op, target, n_seq))
    return rows, controls


def run(study: StudyContext) -> dict:
    """Table 1's 2 x 2, Table 2's grid with the one-factor-removed test sets, the controls through the camera."""
    rows, controls = camera_controls(study)
    return {"table1": table1(study), "table2": table2(study), "camera_controls": rows, "controls": controls}


def controls(res: dict) -> list[dict]:
    """Rows of the controls table (computed in `run`, judged on their intervals by velnet.controls)."""
    return res.get("controls", [])


def _factor_lines(t2: pd.DataFrame) -> list[str]:
    """One line per factor: how removing it from the camera moves each model's MAE (intervals decide)."""
    lines = []
    for tag, g in t2.groupby("model", sort=False):
        base = g.set_index("test_set")
        for v in ("kitti_still", "kitti_no_lens", "kitti_no_cfa", "kitti_no_noise", "kitti_gamma", "kitti_bright",
                  "kitti_clean"):
            r, k = base.loc[v], base.loc["kitti"]
            side = ("lower" if r.hi < k.lo else "higher" if r.lo > k.hi else "not distinguishable")
            lines.append(f"- {tag} on {v} ({r.what}): MAE {r.mae_mps:.2f} m/s (CI {r.mae_lo:.2f}-{r.mae_hi:.2f}) "
                         f"against {k.mae_mps:.2f} (CI {k.mae_lo:.2f}-{k.mae_hi:.2f}) on the full camera: {side}.")
    return lines


def report(res: dict, out: Path) -> list[str]:
    """Exp 9 tables."""
    t1 = pd.DataFrame(res["table1"]).reindex(columns=list(TABLE1_COLUMNS))
    t2 = pd.DataFrame(res["table2"]).reindex(columns=list(TABLE2_COLUMNS))
    write_csv(out / "table1_gradient.csv", t1)
    write_csv(out / "table2_camera.csv", t2)
    cell = t1.head(len(CELLS)).set_index(["motion_blur", "camera"])
    # The 2 x 2 alone, machine-readable, with booleans for its two factors.
    c22 = t1.head(len(CELLS)).assign(motion_blur=t1.motion_blur.head(len(CELLS)) == "on",
                                     camera=t1.camera.head(len(CELLS)) == "on")
    write_csv(out / "camera_2x2.csv", c22[["motion_blur", "camera", "gradient_metric", "clean_over_cell", "lo", "hi",
                                          "test_set", "n", "n_sequences"]])
    lines = ["## Table 1 through a camera: the gradient metric in a 2 x 2", "",
             "Median of the top 0.1 % Sobel magnitudes per frame (the study's metric), on the same scenes and poses "
             "in every cell; `clean_over_cell` is the clean sharp render's over the cell's (the study's "
             f"vKITTI / KITTI is {STUDY_GRADIENT_RATIO:.3f}), 95 % intervals over test sequences. The first four rows "
             "are the 2 x 2 (alone in [camera_2x2.csv](camera_2x2.csv)); the rest are the full camera with one part "
             "removed.", "", md_table(t1), ""]
    for key, what in ((("on", "off"), "motion blur alone"), (("off", "on"), "the camera alone"),
                      (("on", "on"), "camera and blur")):
        r = cell.loc[key]
        lines.append(f"- {what}: {r.clean_over_cell:.3f} (CI {r.lo:.3f}-{r.hi:.3f}).")
    lines += ["", "## Table 2 through a camera: in domain, across, and with one part of the camera removed", "",
              "Seed-mean MAE with 95 % intervals over test sequences and training seeds; `over_in_domain` is the "
              "MAE over the model's own test set's on the same scenes.", "",
              md_table(t2.drop(columns=["what"])), "", *_factor_lines(t2)]
    if res.get("camera_controls"):
        cc = pd.DataFrame(res["camera_controls"]).reindex(columns=["domain", *CONTROL_SCORE_KEYS, "n_test_sequences",
                                                                   "mean_exposure_ms", "median_blur_px_max"])
        write_csv(out / "camera_controls.csv", cc)
        lines += ["", "## The controls through the KITTI-like camera", "",
                  "Each model on its own domain's test split (seed means, 95 % intervals over test sequences and "
                  "seeds); the verdicts are in the controls table of this study's README.", "", md_table(cc)]
    return lines


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md."""
    rows = [{"experiment": "[exp9](exp9/README.md)", "result": f"gradient metric clean / (blur {r['motion_blur']}, "
             f"camera {r['camera']})", "velnet": r["clean_over_cell"], "study": r["study_vkitti_over_kitti"]}
            for r in res["table1"][:len(CELLS)] if r["test_set"] != "vkitti"]
    rows += [{"experiment": "[exp9](exp9/README.md)", "result": f"{r['model']} on {r['test_set']}, MAE m/s",
              "velnet": r["mae_mps"], "study": r["study_mae_mps"] if np.isfinite(r["study_mae_mps"]) else None}
             for r in res["table2"] if r["test_set"] in ("kitti", "vkitti")]
    return rows
