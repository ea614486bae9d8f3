"""Experiment 9, exposure input (beyond the study): under auto exposure, does knowing the exposure help?

Blur length is speed x exposure x f / Z. A camera's auto exposure picks the exposure from the light,
so one blur length stands for a fast camera at a short exposure or a slow one at a long exposure, and
an image alone cannot say which (auto exposure also holds the image's mean level, so brightness does
not tell either). Renders: the KITTI-like camera, speed drawn apart from the scene (coupling 0), the
light of each sequence drawn over a 3x range (`light_spread`), auto exposure choosing 12-36 ms at the
study's exposure_scale 3 (the blurred_c0 ladder's readable rungs). Two models on the same frames, one
given each frame's `exposure_s` as a second input (`model.exposure_input`), one not.

- the effect: MAE with the exposure minus MAE without it, seed k against seed k on the same test
  frames (must be below 0 on its whole interval);
- the mechanism: the signed error of each model by exposure tercile (without the exposure, a model
  that reads blur as a middle exposure's speed reads too fast at long exposures and too slow at short
  ones; with it, no tercile should lean);
- the negative control: the exposure model on the still-exposure twin (the same light, exposures and
  noise, no motion during the exposure): the exposure alone carries no speed, so it stays at the mean.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..controls import NO_SKILL_RATIO, control_row, ratio_control
from ..scoring import score
from ..stats import hierarchical_bootstrap, mae_difference_ci
from ..tables import md_table, pyplot, savefig, write_csv
from .context import StudyContext

NAME = "exp9_exposure"
TITLE = "Experiment 9, exposure input: blur under auto exposure, with and without the exposure time"

# kitti_camera with auto exposure over 4-12 ms (x exposure_scale): light_per_s 18.6 meters the median
# day scene at about 7 ms (kitti_camera's 400 meters it at about 1 ms), and a spread of sqrt(3) each way
# moves it over the whole range; the exposure is drawn apart from the speed (its own light stream).
AE = {"context_coupling": 0.0, "exposure_s": 0.012, "exposure_min_s": 0.004, "exposure_max_s": 0.012,
      "light_per_s": 18.6, "light_spread": 3 ** 0.5}
DOMAINS = {"camera_ae_c0": ("kitti_camera", dict(AE)),
           "camera_ae_c0_still": ("kitti_camera", {**AE, "blur_speed_scale": 0.0})}
WITH, WITHOUT, STILL = ("velocity_camera_ae_c0_exposure", "velocity_camera_ae_c0", "velocity_camera_ae_c0_still_exposure")
MODELS = {WITHOUT: ("camera_ae_c0", "speed_mps"),
          WITH: ("camera_ae_c0", "speed_mps", {"exposure_input": True}),
          STILL: ("camera_ae_c0_still", "speed_mps", {"exposure_input": True})}
USES_MODELS = ()
SEEDED_MODELS = (WITHOUT, WITH, STILL)
SCORE_KEYS = ("mae_mps", "baseline_mae_mps", "mae_over_baseline", "ratio_lo", "ratio_hi", "ratio_seed_sd", "r2", "n_seeds",
              "n")
TERCILES = ("short", "middle", "long")


def _signed_by_exposure(y: np.ndarray, preds: np.ndarray, exposure_s: np.ndarray, seqs: np.ndarray,
                        seed: int) -> list[dict]:
    """Seed-mean signed error (m/s) per exposure tercile of the test frames, intervals over sequences and seeds."""
    err = np.atleast_2d(preds) - y[None]
    edges = np.quantile(exposure_s, [1 / 3, 2 / 3])
    bins = np.digitize(exposure_s, edges)
    rows = []
    for b, name in enumerate(TERCILES):
        mask = bins == b
        e, s = err[:, mask], seqs[mask]
        est, lo, hi = hierarchical_bootstrap(lambda k, i, e=e: float(e[np.ix_(k, i)].mean()), len(e), s, seed=seed)
        rows.append({"tercile": name, "exposure_ms_lo": 1000 * float(exposure_s[mask].min()),
                     "exposure_ms_hi": 1000 * float(exposure_s[mask].max()), "signed_error_mps": est,
                     "lo": lo, "hi": hi, "n": int(mask.sum()), "n_sequences": int(len(np.unique(s)))})
    return rows


def run(study: StudyContext) -> dict:
    """Both models on camera_ae_c0's test split, their paired difference, signed error by exposure, the still control."""
    s, with_e = study.predict_seeds(WITH, "camera_ae_c0")
    _, without_e = study.predict_seeds(WITHOUT, "camera_ae_c0")
    y, seqs = s.targets.numpy(), s.labels.sequence.to_numpy()
    exposure = s.labels.exposure_s.to_numpy(float)
    mean = study.train_mean("camera_ae_c0")
    rows, signed = [], []
    for tag, preds, given in ((WITHOUT, without_e, False), (WITH, with_e, True)):
        m = score(y, preds, mean, seqs, seed=study.seed)
        rows.append({"model": tag, "exposure_input": given, "test_set": "camera_ae_c0",
                     **{k: m.get(k, float("nan")) for k in SCORE_KEYS}, "n_test_sequences": int(len(np.unique(seqs)))})
        signed += [{"model": tag, "exposure_input": given, **r}
                   for r in _signed_by_exposure(y, preds, exposure, seqs, study.seed)]
    diff = mae_difference_ci(y, with_e, without_e, seqs, seed=study.seed)
    st, st_preds = study.predict_seeds(STILL, "camera_ae_c0_still")
    st_seqs = st.labels.sequence.to_numpy()
    m = score(st.targets.numpy(), st_preds, study.train_mean("camera_ae_c0_still"), st_seqs, seed=study.seed)
    rows.append({"model": STILL, "exposure_input": True, "test_set": "camera_ae_c0_still",
                 **{k: m.get(k, float("nan")) for k in SCORE_KEYS}, "n_test_sequences": int(len(np.unique(st_seqs)))})
    n_seq, n_seeds = int(len(np.unique(seqs))), int(with_e.shape[0])
    controls = [
        control_row("positive: the exposure input under auto exposure (camera_ae_c0)",
                    "MAE with exposure - without (m/s)", *diff, "<=", 0.0, n_seq, n_seeds),
        ratio_control("negative: exposure input, still exposure (camera_ae_c0_still)", m, ">=", NO_SKILL_RATIO,
                      int(len(np.unique(st_seqs)))),
    ]
    return {"models": rows, "difference": {"mae_with_minus_without_mps": diff[0], "lo": diff[1], "hi": diff[2],
                                           "n_seeds": n_seeds, "n_test_sequences": n_seq},
            "signed_by_exposure": signed, "controls": controls,
            "exposure_ms": {"min": 1000 * float(exposure.min()), "median": 1000 * float(np.median(exposure)),
                            "max": 1000 * float(exposure.max())},
            "speed_exposure_correlation": float(np.corrcoef(y, exposure)[0, 1]),
            "median_blur_px_max": float(s.labels.blur_px_max.median())}


def controls(res: dict) -> list[dict]:
    """Rows of the controls table (computed in `run`, judged on their intervals by velnet.controls)."""
    return res.get("controls", [])


def report(res: dict, out: Path) -> list[str]:
    """Table of both models and the still control, the signed error by exposure, and its figure."""
    df = pd.DataFrame(res["models"]).reindex(columns=["model", "exposure_input", "test_set", *SCORE_KEYS,
                                                      "n_test_sequences"])
    sg = pd.DataFrame(res["signed_by_exposure"]).reindex(columns=[
        "model", "exposure_input", "tercile", "exposure_ms_lo", "exposure_ms_hi", "signed_error_mps", "lo", "hi", "n",
        "n_sequences"])
    write_csv(out / "exposure_input.csv", df)
    write_csv(out / "signed_error_by_exposure.csv", sg)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 4))
    for k, (_, g) in enumerate(sg.groupby("model", sort=False)):
        x = np.arange(len(g)) + (k - 0.5) * 0.15
        ax.errorbar(x, g.signed_error_mps, yerr=[g.signed_error_mps - g.lo, g.hi - g.signed_error_mps], fmt="o-",
                    capsize=3, label=f"{'with' if g.exposure_input.iloc[0] else 'without'} exposure input")
    ax.axhline(0.0, color="k", lw=1)
    ax.set_xticks(range(len(TERCILES)), [f"{t}\n{r.exposure_ms_lo:.0f}-{r.exposure_ms_hi:.0f} ms"
                                         for t, r in zip(TERCILES, sg.head(len(TERCILES)).itertuples())])
    ax.set_ylabel("mean signed error, m/s (95 % CI)")
    ax.set_title("camera_ae_c0: error by the exposure auto exposure chose")
    ax.legend(fontsize=8)
    savefig(fig, out / "signed_error_by_exposure.png")
    d, e = res["difference"], res["exposure_ms"]
    side = ("lower" if d["hi"] < 0 else "higher" if d["lo"] > 0 else "not distinguishable")
    return ["## Blur under auto exposure, with and without the exposure time", "",
            f"Test frames: exposure {e['min']:.1f}-{e['max']:.1f} ms (median {e['median']:.1f}), correlation of "
            f"speed with exposure {res['speed_exposure_correlation']:+.2f}, median blur_px_max "
            f"{res['median_blur_px_max']:.1f} px. Seed-mean MAE with 95 % intervals over test sequences and seeds.",
            "", md_table(df), "",
            f"- With the exposure as an input the MAE is {d['mae_with_minus_without_mps']:+.2f} m/s (CI {d['lo']:+.2f} "
            f"to {d['hi']:+.2f}; seed k against seed k, {d['n_seeds']} seeds, {d['n_test_sequences']} test sequences) "
            f"against the model without it: {side}.", "",
            "## Signed error by exposure tercile", "",
            "Without the exposure, one blur length must stand for every exposure; a model that reads blur as a "
            "fixed exposure's speed errs with the sign of the exposure's departure from the middle.", "",
            md_table(sg), "", "![signed error by exposure](signed_error_by_exposure.png)"]


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md."""
    return [{"experiment": "[exp9_exposure](exp9_exposure/README.md)",
             "result": f"{r['model']} on {r['test_set']}, MAE / mean baseline", "velnet": r["mae_over_baseline"],
             "study": None} for r in res["models"]]
