"""Experiment 6 (beyond the study): how much blur the network needs before it reads speed from it.

Models are trained on `blurred_c0` (speed drawn from the global range in every scene class, so
context carries nothing) at exposures from zero (the `sharp_c0` control) up to the quickstart's
`blurred` exposure; the curve is test MAE over the mean baseline against exposure and against
the median of `blur_px_max`, with 95 % intervals from resampled test sequences.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from data_tools.presets import preset_config

from ..scoring import score
from ..tables import md_table, pyplot, savefig, write_csv
from .context import StudyContext

NAME = "exp6"
TITLE = "Experiment 6: blur strength"

# Fractions of the `blurred` exposure between the sharp control (0) and blurred_c0 (1).
FRACTIONS = (0.25, 0.5, 0.75)
BLURRED_EXPOSURE_S = preset_config("blurred").exposure_s
DOMAINS = {f"blurred_c0_x{int(f * 100)}": ("blurred", {"context_coupling": 0.0, "exposure_s": BLURRED_EXPOSURE_S * f})
           for f in FRACTIONS}
MODELS = {f"velocity_{d}": (d, "speed_mps") for d in DOMAINS}
# (fraction of the blurred exposure, domain, model tag), the ends shared with exp4.
LADDER = ((0.0, "sharp_c0", "velocity_sharp_c0"),
          *((f, f"blurred_c0_x{int(f * 100)}", f"velocity_blurred_c0_x{int(f * 100)}") for f in FRACTIONS),
          (1.0, "blurred_c0", "velocity_blurred_c0"))
# The trained models it reads: `velnet run` trains them first (side by side with study.train_jobs).
USES_MODELS = tuple(tag for _, _, tag in LADDER)


def run(study: StudyContext) -> dict:
    """MAE / mean baseline of each exposure's model on its own test split, with blur statistics."""
    rows = []
    for frac, domain, tag in LADDER:
        s, pred = study.predict(tag, domain)
        y, seqs = s.targets.numpy(), s.labels.sequence.to_numpy()
        m = score(y, pred, study.train_mean(domain), seqs, seed=study.seed)
        blur = s.labels.blur_px_max.to_numpy(float)
        rows.append({"domain": domain, "model": tag, "exposure_fraction": frac,
                     "exposure_ms": 1000.0 * study.exposure_s(domain), "median_blur_px_max": float(np.median(blur)),
                     **{k: m[k] for k in ("mae_mps", "baseline_mae_mps", "mae_over_baseline", "ratio_lo", "ratio_hi",
                                          "n")},
                     "n_sequences": int(len(np.unique(seqs)))})
    return {"ladder": rows}


def report(res: dict, out: Path) -> list[str]:
    """Exp 6 table and the blur-strength curve."""
    plt = pyplot()
    df = pd.DataFrame(res["ladder"])[["domain", "exposure_ms", "median_blur_px_max", "mae_mps", "baseline_mae_mps",
                                      "mae_over_baseline", "ratio_lo", "ratio_hi", "n", "n_sequences"]]
    write_csv(out / "blur_strength.csv", df)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    err = [df.mae_over_baseline - df.ratio_lo, df.ratio_hi - df.mae_over_baseline]
    for ax, x, label in ((axes[0], df.exposure_ms, "exposure [ms]"),
                         (axes[1], df.median_blur_px_max, "median blur_px_max of the test frames [px]")):
        ax.errorbar(x, df.mae_over_baseline, yerr=err, fmt="o-", capsize=3, label="blurred_c0 models (95 % CI)")
        ax.axhline(1.0, color="k", ls="--", lw=1, label="mean baseline")
        ax.set_xlabel(label)
        ax.set_ylabel("test MAE / mean-baseline MAE")
        ax.set_ylim(0, max(1.3, float(df.ratio_hi.max()) + 0.1))
        ax.legend(fontsize=8)
    axes[0].set_title("speed from blur alone (coupling 0)")
    savefig(fig, out / "blur_strength.png")
    below = df[(df.ratio_hi < 1.0) & (df.exposure_ms > 0)]
    if len(below):
        first = below.iloc[0]
        verdict = (f"The first exposure whose whole interval lies below the mean baseline is {first.exposure_ms:.0f} ms "
                   f"(median blur_px_max {first.median_blur_px_max:.1f} px): MAE {first.mae_over_baseline:.2f}x the "
                   "baseline.")
    else:
        verdict = "No exposure of this ladder beats the mean baseline with its whole interval."
    ctrl = df.iloc[0]
    lines = ["## Speed from blur alone against blur strength", "", md_table(df), "",
             f"- Control at zero exposure (sharp_c0): {ctrl.mae_over_baseline:.2f}x the baseline "
             f"(CI {ctrl.ratio_lo:.2f}-{ctrl.ratio_hi:.2f}).", f"- {verdict}", "",
             "![blur strength](blur_strength.png)"]
    return lines


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md."""
    return [{"experiment": "[exp6](exp6/README.md)",
             "result": f"blur alone at {r['exposure_ms']:.0f} ms (median {r['median_blur_px_max']:.1f} px), "
                       "MAE / mean baseline", "velnet": r["mae_over_baseline"], "study": None} for r in res["ladder"]]
