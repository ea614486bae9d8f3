"""Experiment 6 (beyond the study): how much blur the network needs before it reads speed from it.

Models are trained on `blurred_c0` (speed drawn from the global range in every scene class, so
context carries nothing) at exposures from zero (the `sharp_c0` control) up to the study's
`blurred` exposure (36 ms at exposure_scale 3: rungs at 0, 1.5, 3, 4.5, 6, 9, 18 and 36 ms); the
curve is test MAE over the mean baseline against exposure and against the median of `blur_px_max`,
with 95 % intervals over test sequences and training seeds (study.ladder_seeds). The law: the error
per speed bin at each rung, and the relative error |pred - v| / v of every frame against the blur
the nearest ground actually has in that frame (`blur_px_max`), pooled over rungs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from data_tools.presets import preset_config

from ..scoring import score
from ..stats import sequence_bootstrap
from ..tables import md_table, pyplot, savefig, write_csv
from . import kept
from .context import StudyContext

NAME = "exp6"
TITLE = "Experiment 6: blur strength"

# Fractions of the `blurred` exposure between the sharp control (0) and blurred_c0 (1): 1.5, 3, 4.5, 6, 9
# and 18 ms of 36.
FRACTIONS = (1 / 24, 1 / 12, 1 / 8, 1 / 6, 1 / 4, 1 / 2)
BLURRED_EXPOSURE_S = preset_config("blurred").exposure_s


def rung_domain(f: float) -> str:
    """Domain name of a rung: per mille of the blurred exposure."""
    return f"blurred_c0_x{round(f * 1000):03d}"


DOMAINS = {rung_domain(f): ("blurred", {"context_coupling": 0.0, "exposure_s": BLURRED_EXPOSURE_S * f}) for f in FRACTIONS}
MODELS = {f"velocity_{d}": (d, "speed_mps") for d in DOMAINS}
# (fraction of the blurred exposure, domain, model tag), the ends shared with exp4.
LADDER = ((0.0, "sharp_c0", "velocity_sharp_c0"),
          *((f, rung_domain(f), f"velocity_{rung_domain(f)}") for f in FRACTIONS),
          (1.0, "blurred_c0", "velocity_blurred_c0"))
USES_MODELS = ()
# Every rung with study.ladder_seeds seeds (the ends get the controls' study.seeds where those are more).
SEEDED_MODELS = tuple(tag for _, _, tag in LADDER)
SEEDS_KEY = "ladder_seeds"
SKIPPABLE = tuple(DOMAINS)  # the inner rungs a study may leave out (study.skip_domains); the ends stay
HALF_WIDTH_TARGET = 0.08  # what a rung's ratio interval must reach to tell rungs 0.1 apart
SPEED_BINS_MPS = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0)
BLUR_BINS_PX = (0.0, 0.5, 1.0, 2.0, 3.0, 4.5, 6.0, 9.0, 13.0, 20.0, 1e9)


def run(study: StudyContext) -> dict:
    """MAE / mean baseline of each exposure's model on its own test split, with blur statistics."""
    rows, bins, frames = [], [], []
    inner = kept(SKIPPABLE, study.skip_domains, NAME)
    for frac, domain, tag in (r for r in LADDER if r[1] in inner or r[1] not in SKIPPABLE):
        s, preds = study.predict_seeds(tag, domain)
        y, seqs = s.targets.numpy(), s.labels.sequence.to_numpy()
        m = score(y, preds, study.train_mean(domain), seqs, seed=study.seed)
        blur = s.labels.blur_px_max.to_numpy(float)
        exposure_ms = 1000.0 * study.exposure_s(domain)
        rows.append({"domain": domain, "model": tag, "exposure_fraction": frac, "exposure_ms": exposure_ms,
                     "median_blur_px_max": float(np.median(blur)),
                     **{k: m[k] for k in ("mae_mps", "baseline_mae_mps", "mae_over_baseline", "ratio_lo", "ratio_hi",
                                          "n", "n_seeds")},
                     "ratio_seed_sd": m.get("ratio_seed_sd", float("nan")),
                     "n_sequences": int(len(np.unique(seqs)))})
        err = np.abs(preds - y[None]).mean(axis=0)  # per frame, averaged over seeds
        for lo, hi in zip(SPEED_BINS_MPS[:-1], SPEED_BINS_MPS[1:]):
            sel = (y >= lo) & (y < hi)
            bins.append({"exposure_ms": exposure_ms, "speed_lo_mps": lo, "speed_hi_mps": hi, "n": int(sel.sum()),
                         "mae_mps": float(err[sel].mean()) if sel.any() else float("nan"),
                         "median_blur_px_max": float(np.median(blur[sel])) if sel.any() else float("nan")})
        frames.append(pd.DataFrame({"exposure_ms": exposure_ms, "blur_px_max": blur, "speed_mps": y,
                                    "rel_err": err / np.maximum(y, 0.5), "sequence": seqs}))
    return {"ladder": rows, "speed_bins": bins, "law": readability_law(pd.concat(frames), study.seed)}


def readability_law(f: pd.DataFrame, seed: int) -> list[dict]:
    """Median relative error |pred - v| / max(v, 0.5 m/s) of frames binned by the blur their near ground has (px).

    Pooled over rungs: frames of the sharp rung sit in the first bin, slow frames of long exposures beside
    fast frames of short ones, so the curve is one of blur in pixels, not of exposure.
    """
    out = []
    for lo, hi in zip(BLUR_BINS_PX[:-1], BLUR_BINS_PX[1:]):
        sel = f[(f.blur_px_max >= lo) & (f.blur_px_max < hi)]
        if len(sel) == 0:
            continue
        rel, seqs = sel.rel_err.to_numpy(), (sel.exposure_ms.astype(str) + "/" + sel.sequence.astype(str)).to_numpy()
        est, ci_lo, ci_hi = sequence_bootstrap(lambda i, r=rel: float(np.median(r[i])), seqs, seed=seed)
        out.append({"blur_lo_px": lo, "blur_hi_px": hi if hi < 1e8 else float("inf"), "n": int(len(sel)),
                    "n_sequences": int(len(set(seqs))), "median_rel_err": est, "lo": ci_lo, "hi": ci_hi})
    return out


def report(res: dict, out: Path) -> list[str]:
    """Exp 6 table and the blur-strength curve."""
    plt = pyplot()
    df = pd.DataFrame(res["ladder"]).reindex(columns=["domain", "exposure_ms", "median_blur_px_max", "mae_mps",
                                                      "baseline_mae_mps", "mae_over_baseline", "ratio_lo", "ratio_hi",
                                                      "ratio_seed_sd", "n_seeds", "n", "n_sequences"])
    write_csv(out / "blur_strength.csv", df)
    df = df.assign(half_width=(df.ratio_hi - df.ratio_lo) / 2)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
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
    law = pd.DataFrame(res.get("law", []))
    if len(law):
        law = law[["blur_lo_px", "blur_hi_px", "n", "n_sequences", "median_rel_err", "lo", "hi"]].astype(
            {"n": int, "n_sequences": int})
    if len(law):
        mid = [(lo + min(hi, 2 * max(lo, 1.0))) / 2 for lo, hi in zip(law.blur_lo_px, law.blur_hi_px)]
        axes[2].errorbar(mid, law.median_rel_err, yerr=[law.median_rel_err - law.lo, law.hi - law.median_rel_err],
                         fmt="o-", capsize=3)
        axes[2].set_xscale("symlog", linthresh=1.0)
        axes[2].set_xlabel("blur of the nearest ground, blur_px_max [px] (bin centres)")
        axes[2].set_ylabel("median |pred - v| / v (95 % CI)")
        axes[2].set_title("readability law, all rungs pooled")
        write_csv(out / "readability_law.csv", law)
    bins = pd.DataFrame(res.get("speed_bins", []))
    if len(bins):
        bins = bins[["exposure_ms", "speed_lo_mps", "speed_hi_mps", "n", "mae_mps", "median_blur_px_max"]]
    if len(bins):
        write_csv(out / "speed_bins.csv", bins)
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
             f"(CI {ctrl.ratio_lo:.2f}-{ctrl.ratio_hi:.2f}).", f"- {verdict}",
             f"- Interval half-widths of MAE / mean baseline: {df.half_width.min():.3f}-{df.half_width.max():.3f} "
             f"({int((df.half_width <= HALF_WIDTH_TARGET).sum())} of {len(df)} rungs within "
             f"{HALF_WIDTH_TARGET}); seeds per rung: {', '.join(str(int(n)) for n in df.n_seeds)}.", "",
             "![blur strength](blur_strength.png)"]
    if len(law):
        lines += ["", "## Readability law: relative error against the blur the near ground has", "",
                  "Every test frame of every rung, binned by `blur_px_max` (the longest blur streak in the frame, "
                  "at the nearest ground); 95 % intervals resample (rung, sequence) units.", "", md_table(law)]
    if len(bins):
        piv = bins.pivot(index="exposure_ms", columns="speed_lo_mps", values="mae_mps")
        piv.columns = [f"MAE {c:g}-{c + 5:g} m/s" for c in piv.columns]
        lines += ["", "## Error per speed bin at each rung (seed-mean MAE, m/s)", "",
                  md_table(piv.reset_index())]
    return lines


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md."""
    return [{"experiment": "[exp6](exp6/README.md)",
             "result": f"blur alone at {r['exposure_ms']:.0f} ms (median {r['median_blur_px_max']:.1f} px), "
                       "MAE / mean baseline", "velnet": r["mae_over_baseline"], "study": None} for r in res["ladder"]]
