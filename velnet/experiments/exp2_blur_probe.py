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
# The networks probed: the context-driven model, the two that read blur (coupling 0; one scene), and the
# controls (untrained weights; the same VGG trained on median depth).
PROBED = ("velocity_blurred", "velocity_blurred_c0", "velocity_constrained", "untrained", "othertask_depth")
TRAINED_PROBED = ("velocity_blurred", "velocity_blurred_c0", "velocity_constrained")
CONTROLS = ("untrained", "othertask_depth")
# fc7 (a 2x2 map at 64 px before the classifier) and a conv block averaged over space (velnet.inference.layer_fn).
LAYERS = ("fc7", "conv4")
USES_MODELS = ("velocity_blurred", "othertask_depth", "velocity_blurred_c0", "velocity_constrained")
# (domain, target, frames it is defined on): uniform PSFs of the blur probe, and the renderer's own radial,
# depth-dependent blur (the longest streak of the near ground, blur_px_max) on blurred_c0 frames.
TARGETS = (("blur_probe", "psf_length_px", "motion"), ("blur_probe", "psf_angle_deg", "motion"),
           ("blur_probe", "gauss_sigma_px", "gaussian"), ("blurred_c0", "blur_px_max", None))


def _probe(reg, Xtr, ytr, Xte, yte, target, seed):
    """(predictions, per-frame error, R²) of one regressor fitted on train features (angles as sin/cos of 2θ)."""
    if target == "psf_angle_deg":
        pred = target_to_angle(fit_predict(reg, Xtr, angle_to_target(ytr), Xte, seed=seed))
        return pred, angle_error_deg(pred, yte), r2(angle_to_target(yte).ravel(), angle_to_target(pred).ravel())
    pred = fit_predict(reg, Xtr, ytr, Xte, seed=seed)
    return pred, np.abs(pred - yte), r2(yte, pred)


def run(study: StudyContext) -> dict:
    """Blur probes: PSF length, angle, Gaussian sigma and the renderer's blur regressed from frozen features."""
    rows, per_kernel, errors = [], [], {}
    for domain, target, kind in TARGETS:
        tr, te = study.split(domain, "train"), study.split(domain, "test")
        mtr = (tr.labels.blur_kind == kind).to_numpy() if kind else np.ones(len(tr), bool)
        mte = (te.labels.blur_kind == kind).to_numpy() if kind else np.ones(len(te), bool)
        if mtr.sum() < 4 or mte.sum() < 2:
            continue
        ytr = tr.labels[target].to_numpy(float)[mtr]
        yte = te.labels[target].to_numpy(float)[mte]
        seqs = te.labels.sequence.to_numpy()[mte]
        for feats in PROBED:
            for layer in LAYERS:
                Xtr = study.fc7(feats, domain, "train", layer)[mtr]
                Xte = study.fc7(feats, domain, "test", layer)[mte]
                for reg in REGRESSORS:
                    pred, err, r2_value = _probe(reg, Xtr, ytr, Xte, yte, target, study.seed)
                    _, lo, hi = sequence_bootstrap(lambda i, e=err: e[i].mean(), seqs, seed=study.seed)
                    rows.append({"features": feats, "layer": layer, "domain": domain, "target": target,
                                 "regressor": reg, "mae": float(err.mean()), "mae_lo": lo, "mae_hi": hi, "r2": r2_value,
                                 "n": int(mte.sum()), "n_sequences": int(len(np.unique(seqs)))})
                    errors[(feats, layer, target, reg)] = (err, seqs)
                    if layer != "fc7" or domain != "blur_probe":
                        continue
                    for k in np.unique(yte):
                        p = pred[yte == k]
                        per_kernel.append({"features": feats, "target": target, "regressor": reg,
                                           "true": float(k), "mean_pred": float(p.mean()),
                                           "std_pred": float(p.std()), "n": int(len(p))})
    # The comparisons the text draws conclusions from: each trained network against untrained and other-task
    # features of the same layer, the same test frames, the interval from resampled test sequences.
    comparisons = []
    for (feats, layer, target, reg), (err, seqs) in errors.items():
        if feats not in TRAINED_PROBED:
            continue
        for other in CONTROLS:
            if (other, layer, target, reg) not in errors:
                continue
            e2 = errors[(other, layer, target, reg)][0]
            d, lo, hi = sequence_bootstrap(lambda i, a=err, b=e2: a[i].mean() - b[i].mean(), seqs, seed=study.seed)
            comparisons.append({"target": target, "layer": layer, "regressor": reg, "features": feats,
                                "versus": other, "mae_difference": d, "lo": lo, "hi": hi})
    return {"metrics": rows, "per_kernel": per_kernel, "comparisons": comparisons}


def report(res: dict, out: Path) -> list[str]:
    """Exp 2 tables and the per-kernel figure."""
    plt = pyplot()
    full = pd.DataFrame(res["metrics"])
    if "layer" not in full.columns:  # results of a study run before layers existed: fc7 only
        full = full.assign(layer="fc7", domain="blur_probe")
    df = full[full.layer == "fc7"][["features", "target", "regressor", "mae", "mae_lo", "mae_hi", "r2", "n"]]
    write_csv(out / "blur_probe.csv", df)
    write_csv(out / "blur_probe_layers.csv", full)
    pk = pd.DataFrame(res["per_kernel"])
    write_csv(out / "per_kernel.csv", pk)
    targets = [t for t in ("psf_length_px", "psf_angle_deg", "gauss_sigma_px") if t in set(pk.target)]
    fig, axes = plt.subplots(1, len(targets), figsize=(4.5 * len(targets), 4), squeeze=False)
    for ax, t in zip(axes[0], targets):
        shown = [f for f in PROBED if f in set(pk.features)]
        for i, feats in enumerate(shown):
            g = pk[(pk.target == t) & (pk.features == feats) & (pk.regressor == "ridge")].sort_values("true")
            ax.errorbar(g.true + (i - (len(shown) - 1) / 2) * 0.3, g.mean_pred, yerr=g.std_pred, fmt="o-", ms=3, capsize=2,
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
    comp = {(c["target"], c.get("layer", "fc7"), c["features"], c["versus"]): c
            for c in res.get("comparisons", []) if c["regressor"] == "ridge"}
    ridge = full[full.regressor == "ridge"]
    text = []
    for (target, layer), g in ridge.groupby(["target", "layer"], sort=False):
        mae = dict(zip(g.features, g.mae))
        line = f"- {target}, {layer}, ridge MAE: " + ", ".join(f"{f} {mae[f]:.2f}" for f in PROBED if f in mae) + "."
        for feats in TRAINED_PROBED:
            verdicts = []
            for other in CONTROLS:
                c = comp.get((target, layer, feats, other))
                if c:
                    verdict = ("better than" if c["hi"] < 0 else "worse than" if c["lo"] > 0
                               else "not distinguishable from")
                    verdicts.append(f"{verdict} {other} ({c['mae_difference']:+.2f}, 95 % CI {c['lo']:+.2f} to "
                                    f"{c['hi']:+.2f})")
            if verdicts:
                line += f" {feats}: " + "; ".join(verdicts) + "."
        text.append(line)
    n_motion = int(df[(df.target == "psf_length_px")].n.max()) if (df.target == "psf_length_px").any() else 0
    cols = ["features", "layer", "domain", "target", "regressor", "mae", "mae_lo", "mae_hi", "r2", "n", "n_sequences"]
    return ["## Probe results (test split)", "", f"{n_motion} blur-probe test frames carry a motion PSF; `blur_px_max` "
            "is probed on blurred_c0 frames (the renderer's own radial, depth-dependent blur: the longest streak of "
            "the near ground). fc7 is post-ReLU; conv4 is block 4's output averaged over space. mae_lo/mae_hi are "
            "95 % intervals from resampling test sequences; the comparisons below pair the same test frames.", "",
            md_table(full.reindex(columns=cols)), "", *text, "", "![per kernel](per_kernel.png)"]


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md."""
    return [{"experiment": "[exp2](exp2/README.md)",
             "result": f"{r['target']} MAE ({r['features']} {r.get('layer', 'fc7')}, ridge)", "velnet": r["mae"],
             "study": None}
            for r in res["metrics"] if r["regressor"] == "ridge" and r["features"] in ("velocity_blurred",
                                                                                       "velocity_blurred_c0")]
