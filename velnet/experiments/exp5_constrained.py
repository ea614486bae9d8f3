"""Experiment 5: constrained context: one scene, only speed varies; the blurred model against its sharp control."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..controls import NO_SKILL_RATIO, r2_control, ratio_control
from ..scoring import score
from ..tables import md_table, write_csv
from .context import StudyContext

NAME = "exp5"
TITLE = "Experiment 5: constrained context"
# The trained models it reads: `velnet run` trains them first (side by side with study.train_jobs).
USES_MODELS = ()
# Both are controls: trained with study.seeds seeds, read with every seed.
SEEDED_MODELS = ("velocity_constrained", "velocity_constrained_sharp")


def run(study: StudyContext) -> dict:
    """Constrained context: one scene, speed varies; blurred model vs the sharp control."""
    rows = []
    for tag, d in (("velocity_constrained", "constrained"), ("velocity_constrained_sharp", "constrained_sharp")):
        s, preds = study.predict_seeds(tag, d)
        y, seqs = s.targets.numpy(), s.labels.sequence.to_numpy()
        m = score(y, preds, study.train_mean(d), seqs, seed=study.seed)
        rows.append({"model": tag, "train_domain": d, "test_domain": d,
                     **{k: m[k] for k in ("mae_mps", "rmse_mps", "r2", "n", "baseline_mae_mps", "r2_lo", "r2_hi",
                                          "mae_over_baseline", "ratio_lo", "ratio_hi", "n_seeds")},
                     "r2_seed_sd": m.get("r2_seed_sd", float("nan")),
                     "ratio_seed_sd": m.get("ratio_seed_sd", float("nan")),
                     "n_sequences": int(len(np.unique(seqs)))})
    by = {r["train_domain"]: r for r in rows}
    controls = [r2_control("positive: constrained (one scene, only speed varies, blur on)", by["constrained"], ">=",
                           0.9, by["constrained"]["n_sequences"]),
                ratio_control("negative: constrained_sharp (same, no blur)", by["constrained_sharp"], ">=",
                              NO_SKILL_RATIO, by["constrained_sharp"]["n_sequences"])]
    return {"constrained": rows, "controls": controls}


def report(res: dict, out: Path) -> list[str]:
    """Exp 5 table."""
    df = pd.DataFrame(res["constrained"]).reindex(columns=["model", "train_domain", "test_domain", "mae_mps", "rmse_mps",
                                                           "r2", "r2_lo", "r2_hi", "r2_seed_sd", "baseline_mae_mps",
                                                           "mae_over_baseline", "ratio_lo", "ratio_hi", "n_seeds", "n"])
    write_csv(out / "constrained.csv", df)
    g = df.set_index("model")
    full = pd.DataFrame(res["constrained"]).set_index("model")
    text = [f"- {m}: {r.mae_mps:.2f} m/s test MAE vs {r.baseline_mae_mps:.2f} m/s for the training mean (R² {r.r2:.2f}"
            + (f", 95 % CI {full.loc[m, 'r2_lo']:.2f}-{full.loc[m, 'r2_hi']:.2f} over resampled test sequences and "
               f"{int(full.loc[m, 'n_seeds'])} training seeds" if "r2_lo" in full.columns else "") + ")."
            for m, r in g.iterrows()]
    return ["## One scene, only speed varies", "", md_table(df), "", *text]


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md."""
    return [{"experiment": "[exp5](exp5/README.md)", "result": f"{r['model']}, MAE m/s (baseline "
             f"{r['baseline_mae_mps']:.2f})", "velnet": r["mae_mps"], "study": None} for r in res["constrained"]]


def controls(res: dict) -> list[dict]:
    """Rows of the controls table (computed in `run`, judged on their intervals by velnet.controls)."""
    return res.get("controls", [])
