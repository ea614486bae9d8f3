"""Experiment 2: the motion-blur probe: PSF length, angle and Gaussian sigma regressed from frozen fc7 features."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..probes import REGRESSORS, angle_error_deg, angle_to_target, fit_predict, target_to_angle
from ..scoring import r2
from ..stats import sequence_bootstrap
from ..tables import md_table, pyplot, savefig, write_csv
from .context import StudyContext

NAME = "exp2"
TITLE = "Experiment 2: motion-blur probe"
# The trained models it reads: `velnet run` trains them first (side by side with study.train_jobs).
USES_MODELS = ("velocity_blurred", "othertask_depth")


def run(study: StudyContext) -> dict:
    """Blur probe: PSF length, angle and Gaussian sigma regressed from frozen fc7 features."""
    tr, te = study.split("blur_probe", "train"), study.split("blur_probe", "test")
    rows, per_kernel, errors = [], [], {}
    for feats in ("velocity_blurred", "untrained", "othertask_depth"):
        Xtr, Xte = study.fc7(feats, "blur_probe", "train"), study.fc7(feats, "blur_probe", "test")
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
                                                       seed=study.seed))
                    err = angle_error_deg(pred, yte)
                    r2_value = r2(angle_to_target(yte).ravel(), angle_to_target(pred).ravel())
                else:
                    pred = fit_predict(reg, Xtr[mtr], ytr, Xte[mte], seed=study.seed)
                    err = np.abs(pred - yte)
                    r2_value = r2(yte, pred)
                seqs = te.labels.sequence.to_numpy()[mte]
                _, lo, hi = sequence_bootstrap(lambda i, e=err: e[i].mean(), seqs, seed=study.seed)
                rows.append({"features": feats, "target": target, "regressor": reg, "mae": float(err.mean()),
                             "mae_lo": lo, "mae_hi": hi, "r2": r2_value, "n": int(mte.sum()),
                             "n_sequences": int(len(np.unique(seqs)))})
                errors[(feats, target, reg)] = (err, seqs)
                for k in np.unique(yte):
                    p = pred[yte == k]
                    per_kernel.append({"features": feats, "target": target, "regressor": reg,
                                       "true": float(k), "mean_pred": float(p.mean()),
                                       "std_pred": float(p.std()), "n": int(len(p))})
    # The comparisons the text draws conclusions from: velocity fc7 against untrained and other-task fc7,
    # the same test frames, the interval from resampled test sequences.
    comparisons = []
    for (feats, target, reg), (err, seqs) in errors.items():
        if feats != "velocity_blurred":
            continue
        for other in ("untrained", "othertask_depth"):
            if (other, target, reg) not in errors:
                continue
            e2 = errors[(other, target, reg)][0]
            d, lo, hi = sequence_bootstrap(lambda i, a=err, b=e2: a[i].mean() - b[i].mean(), seqs, seed=study.seed)
            comparisons.append({"target": target, "regressor": reg, "features": feats, "versus": other,
                                "mae_difference": d, "lo": lo, "hi": hi})
    return {"metrics": rows, "per_kernel": per_kernel, "comparisons": comparisons}


def report(res: dict, out: Path) -> list[str]:
    """Exp 2 tables and the per-kernel figure."""
    plt = pyplot()
    df = pd.DataFrame(res["metrics"])[["features", "target", "regressor", "mae", "mae_lo", "mae_hi", "r2", "n"]]
    write_csv(out / "blur_probe.csv", df)
    pk = pd.DataFrame(res["per_kernel"])
    write_csv(out / "per_kernel.csv", pk)
    targets = [t for t in ("psf_length_px", "psf_angle_deg", "gauss_sigma_px") if t in set(pk.target)]
    fig, axes = plt.subplots(1, len(targets), figsize=(4.5 * len(targets), 4), squeeze=False)
    for ax, t in zip(axes[0], targets):
        for i, feats in enumerate(("velocity_blurred", "untrained", "othertask_depth")):
            g = pk[(pk.target == t) & (pk.features == feats) & (pk.regressor == "ridge")].sort_values("true")
            ax.errorbar(g.true + (i - 1) * 0.3, g.mean_pred, yerr=g.std_pred, fmt="o-", ms=3, capsize=2,
                        label=f"{feats} fc7")
        g = pk[pk.target == t]
        lim = [float(g.true.min()), float(g.true.max())]
        ax.plot(lim, lim, "k--", lw=1, label="ground truth")
        unit = "deg" if "angle" in t else "px"
        ax.set_xlabel(f"true {t} [{unit}]")
        ax.set_ylabel(f"predicted [{unit}] (mean ± std per kernel)")
        ax.set_title(t)
        ax.legend(fontsize=7)
    savefig(fig, out / "per_kernel.png")
    ridge = df[df.regressor == "ridge"].pivot(index="target", columns="features", values="mae")
    comp = {(c["target"], c["regressor"], c["versus"]): c for c in res.get("comparisons", [])}
    text = []
    for t in ridge.index:
        r = ridge.loc[t]
        line = (f"- {t}: ridge MAE {r.get('velocity_blurred', float('nan')):.2f} from the velocity network's fc7, "
                f"{r.get('untrained', float('nan')):.2f} from an untrained network, "
                f"{r.get('othertask_depth', float('nan')):.2f} from the other-task network.")
        for other in ("untrained", "othertask_depth"):
            c = comp.get((t, "ridge", other))
            if c:
                verdict = ("better" if c["hi"] < 0 else "worse" if c["lo"] > 0
                           else "not distinguishable at this size")
                line += (f" Velocity minus {other}: {c['mae_difference']:+.2f} (95 % CI {c['lo']:+.2f} to "
                         f"{c['hi']:+.2f}, test sequences resampled): {verdict}.")
        text.append(line)
    n_motion = int(df[(df.target == "psf_length_px")].n.max()) if (df.target == "psf_length_px").any() else 0
    return ["## Probe results (test split)", "", f"{n_motion} test frames carry a motion PSF; mae_lo/mae_hi "
            "are 95 % intervals from resampling test sequences.", "", md_table(df), "", *text, "",
            "![per kernel](per_kernel.png)"]


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md."""
    return [{"experiment": "[exp2](exp2/README.md)", "result": f"{r['target']} MAE (velocity fc7, ridge)",
             "velnet": r["mae"], "study": None}
            for r in res["metrics"] if r["regressor"] == "ridge" and r["features"] == "velocity_blurred"]
