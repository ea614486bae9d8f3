"""Experiment 6, training-size rung: does exp6's plateau move with the amount of training data?

At one rung of exp6's ladder (blurred_c0: the full 36 ms exposure at exposure_scale 3, speed drawn from
the global range, so context carries nothing) models are trained on 0.5x, 1x and 2x the study's training
sequences (the validation split as large as the study's) and all are tested on blurred_c0's own test
split. If the error falls with data the plateau is a data limit; if it stays, the limit is the blur the
frames carry (see exp6 at 128 px) or the network.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..scoring import score
from ..stats import mae_difference_ci
from ..tables import md_table, pyplot, savefig, write_csv
from .context import StudyContext

NAME = "exp6_size"
TITLE = "Experiment 6, training-size rung: blur alone against the amount of training data"

RUNG_DOMAIN = "blurred_c0"  # the test split every size is scored on
SCALES = (0.5, 1.0, 2.0)


def _domain(scale: float) -> str:
    """Training domain of a size: the rung's own at 1x, else one rendered at `scale` x its training sequences."""
    return RUNG_DOMAIN if scale == 1.0 else f"{RUNG_DOMAIN}_n{round(scale * 100):03d}"


def _tag(scale: float) -> str:
    """Model tag of a size."""
    return f"velocity_{_domain(scale)}"


# train_scale: a training set at that multiple of the study's, see velnet.study.registry.render_config.
DOMAINS = {_domain(f): ("blurred", {"context_coupling": 0.0, "train_scale": f}) for f in SCALES if f != 1.0}
MODELS = {_tag(f): (_domain(f), "speed_mps") for f in SCALES if f != 1.0}
USES_MODELS = ()
# Every size with study.ladder_seeds seeds (1x is a control and gets study.seeds where those are more).
SEEDED_MODELS = tuple(_tag(f) for f in SCALES)
SEEDS_KEY = "ladder_seeds"


def run(study: StudyContext) -> dict:
    """MAE / mean baseline of each training size's model on the rung's test split, and each size against 1x."""
    rows, preds_of = [], {}
    for scale in SCALES:
        tag = _tag(scale)
        s, preds = study.predict_seeds(tag, RUNG_DOMAIN)
        y, seqs = s.targets.numpy(), s.labels.sequence.to_numpy()
        preds_of[scale] = preds
        # The baseline is the 1x training mean for every size: one yardstick, so ratios compare.
        m = score(y, preds, study.train_mean(RUNG_DOMAIN), seqs, seed=study.seed)
        n_train = int(len(np.unique(study.split(_domain(scale), "train").labels.sequence)))
        rows.append({"model": tag, "train_domain": _domain(scale), "train_scale": scale,
                     "n_train_sequences": n_train,
                     **{k: m[k] for k in ("mae_mps", "baseline_mae_mps", "mae_over_baseline", "ratio_lo", "ratio_hi",
                                          "n", "n_seeds")},
                     "ratio_seed_sd": m.get("ratio_seed_sd", float("nan")),
                     "n_test_sequences": int(len(np.unique(seqs)))})
    for r in rows:
        est, lo, hi = mae_difference_ci(y, preds_of[r["train_scale"]], preds_of[1.0], seqs, seed=study.seed)
        r.update(mae_minus_1x_mps=est, diff_lo=lo, diff_hi=hi)
    return {"sizes": rows}


def report(res: dict, out: Path) -> list[str]:
    """Table and figure of error against training size."""
    df = pd.DataFrame(res["sizes"]).reindex(columns=[
        "train_scale", "n_train_sequences", "model", "mae_mps", "baseline_mae_mps", "mae_over_baseline", "ratio_lo",
        "ratio_hi", "ratio_seed_sd", "mae_minus_1x_mps", "diff_lo", "diff_hi", "n_seeds", "n", "n_test_sequences"])
    write_csv(out / "training_size.csv", df)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.errorbar(df.n_train_sequences, df.mae_over_baseline,
                yerr=[df.mae_over_baseline - df.ratio_lo, df.ratio_hi - df.mae_over_baseline], fmt="o-", capsize=3)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="mean baseline")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("training sequences")
    ax.set_ylabel("test MAE / mean-baseline MAE (95 % CI)")
    ax.set_ylim(0, max(1.1, float(df.ratio_hi.max()) + 0.1))
    ax.set_title(f"{RUNG_DOMAIN}: blur alone against training size")
    ax.legend(fontsize=8)
    savefig(fig, out / "training_size.png")
    lines = ["## Blur alone against the amount of training data", "",
             f"Every model is scored on {RUNG_DOMAIN}'s test split against the 1x training mean; `mae_minus_1x_mps` "
             "pairs seed k of a size with seed k of 1x on the same test frames (95 % intervals over test "
             "sequences and seeds).", "", md_table(df), ""]
    for r in df.itertuples():
        if r.train_scale == 1.0:
            continue
        side = ("lower than" if r.diff_hi < 0 else "higher than" if r.diff_lo > 0
                else "not distinguishable from")
        lines.append(f"- {r.train_scale:g}x ({r.n_train_sequences} training sequences): MAE {r.mae_mps:.2f} m/s, "
                     f"{r.mae_minus_1x_mps:+.2f} m/s (CI {r.diff_lo:+.2f} to {r.diff_hi:+.2f}) against 1x: {side} 1x.")
    return [*lines, "", "![training size](training_size.png)"]


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md."""
    return [{"experiment": "[exp6_size](exp6_size/README.md)",
             "result": f"blur alone, {r['train_scale']:g}x training sequences ({r['n_train_sequences']}), "
                       "MAE / mean baseline", "velnet": r["mae_over_baseline"], "study": None} for r in res["sizes"]]
