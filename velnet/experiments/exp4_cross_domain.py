"""Experiment 4: the cross-domain grid (the study's Table 2), validity controls, the gradient blur metric, saliency."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from data_tools.metrics import gradient_blur_metric

from ..controls import NO_SKILL_RATIO, ratio_control
from ..features import input_saliency, periphery_fraction
from ..scoring import score
from ..stats import mae_difference_ci
from ..tables import md_table, pyplot, savefig, write_csv
from .context import StudyContext

NAME = "exp4"
TITLE = "Experiment 4: cross-domain"
# The trained models it reads: `velnet run` trains them first (side by side with study.train_jobs).
USES_MODELS = ("velocity_blurred", "velocity_sharp", "velocity_frame_avg", "velocity_dusk", "velocity_drone")
# The controls' models: trained with study.seeds seeds, read with every seed.
SEEDED_MODELS = ("velocity_blurred_c0", "velocity_sharp_c0", "velocity_drone_c0")
# (domain, control, target op, target): blur alone must beat the mean, the drone without its attitude cue
# too, and sharp_c0 (no blur, no context) must not (velnet.controls: judged on the whole interval).
CONTROLS = (("blurred_c0", "positive: blur alone (blurred_c0)", "<=", 0.5),
            ("drone_c0", "positive: blur alone, indoor drone whose tilt carries no speed (drone_c0)", "<=", 0.7),
            ("sharp_c0", "negative: no blur, no context (sharp_c0)", ">=", NO_SKILL_RATIO))
# The study's numbers (seed 001): MAE in m/s.
STUDY_MAE = {("blurred", "blurred"): 3.15, ("sharp", "sharp"): 4.83, ("blurred", "sharp"): 6.70,
             ("sharp", "blurred"): 6.81, ("dusk", "dusk"): 4.06, ("drone", "drone"): 0.51,
             ("frame_avg", "frame_avg"): 5.3}


def run(study: StudyContext) -> dict:
    """Cross-domain grid, validity controls, the gradient blur metric, and saliency."""
    pairs = [("blurred", "blurred"), ("blurred", "sharp"), ("sharp", "sharp"), ("sharp", "blurred"),
             ("frame_avg", "frame_avg"), ("blurred", "dusk"), ("dusk", "dusk"), ("drone", "drone"),
             ("blurred_c0", "blurred_c0"), ("sharp_c0", "sharp_c0"), ("drone_c0", "drone_c0")]
    rows, frames = [], {}
    for train_d, test_d in pairs:
        tag = f"velocity_{train_d}"
        s, pred = study.predict_seeds(tag, test_d) if tag in SEEDED_MODELS else study.predict(tag, test_d)
        y, seqs = s.targets.numpy(), s.labels.sequence.to_numpy()
        rng = float(y.max() - y.min()) if len(y) else float("nan")
        m = score(y, pred, study.train_mean(test_d), seqs, seed=study.seed)
        frames[(train_d, test_d)] = (s.labels.image.tolist(), y, pred, seqs)
        rows.append({"train_domain": train_d, "test_domain": test_d, "mae_mps": m["mae_mps"], "corr": m["corr"],
                     "pred_std_mps": float(np.mean(np.std(np.atleast_2d(pred), axis=1))),
                     "true_std_mps": float(np.std(y)), "n_seeds": m["n_seeds"],
                     "ratio_seed_sd": m.get("ratio_seed_sd", float("nan")),
                     "n_sequences": int(s.labels.sequence.nunique()),
                     "mae_frac_range": m["mae_mps"] / rng if rng > 0 else float("nan"),
                     "study_mae_mps": STUDY_MAE.get((train_d, test_d)), "rmse_mps": m["rmse_mps"], "r2": m["r2"],
                     "baseline_mae_mps": m["baseline_mae_mps"], "n": m["n"], "mae_lo": m["mae_lo"],
                     "mae_hi": m["mae_hi"], "mae_over_baseline": m["mae_over_baseline"], "ratio_lo": m["ratio_lo"],
                     "ratio_hi": m["ratio_hi"]})
    # Paired comparisons on the same test frames (blurred and sharp share scenes, poses and splits).
    comparisons = []
    for a, b in ((("blurred", "blurred"), ("sharp", "sharp")), (("blurred_c0", "blurred_c0"), ("sharp_c0", "sharp_c0"))):
        if a in frames and b in frames and frames[a][0] == frames[b][0]:
            _, y, pa, seqs = frames[a]
            d, lo, hi = mae_difference_ci(y, pa, frames[b][2], seqs, seed=study.seed)
            comparisons.append({"a": f"{a[0]}→{a[1]}", "b": f"{b[0]}→{b[1]}", "mae_difference": d, "lo": lo, "hi": hi})
    controls = []
    for d, name, op, target in CONTROLS:
        r = next(r for r in rows if r["train_domain"] == r["test_domain"] == d)
        controls.append(ratio_control(name, r, op, target, r["n_sequences"]))
    for d in ("blurred", "sharp", "dusk", "blurred_c0"):
        y = study.split(d, "test").targets.numpy()
        rng = float(y.max() - y.min())
        # Scored against the mean on the frames each method measured (it says which it could not).
        for name, m in study.baselines(d):
            rows.append({"train_domain": name, "test_domain": d, **m,
                         "mae_frac_range": m["mae_mps"] / rng if rng > 0 else float("nan"), "study_mae_mps": None})
    grad = []
    for d in ("blurred", "sharp", "frame_avg", "dusk", "drone"):
        s = study.split(d, "test")
        vals = [gradient_blur_metric(s.images[i].permute(1, 2, 0).numpy()) for i in range(len(s))]
        grad.append({"domain": d, "gradient_metric": float(np.median(vals)), "n": len(vals)})
    sal = {}
    for tag, d in (("velocity_blurred", "blurred"), ("velocity_sharp", "sharp")):
        s = study.split(d, "test")
        idx = np.linspace(0, len(s) - 1, min(len(s), 32)).astype(int)
        maps = input_saliency(study.model(tag), s.images[idx])
        pick = np.linspace(0, len(idx) - 1, study.saliency_images).astype(int)
        show = idx[pick]
        sal[tag] = {"periphery_fraction_mean": float(periphery_fraction(maps).mean()),
                    "periphery_area_fraction": 1 - 0.25, "n": int(len(idx)),
                    "images": [s.labels.image[i] for i in show], "domain": d,
                    "maps": maps[pick].round(6).tolist()}
    return {"cross_domain": rows, "comparisons": comparisons, "controls": controls, "gradient_metric": grad,
            "saliency": sal}



def report(res: dict, out: Path) -> list[str]:
    """Exp 4 tables, the gradient metric and saliency figure."""
    plt = pyplot()
    # A non-CNN method that measured no test frame has no metrics; the text says so instead of a row of NaN.
    empty = [r for r in res["cross_domain"] if r["n"] == 0]
    df = pd.DataFrame([r for r in res["cross_domain"] if r["n"] > 0])
    write_csv(out / "cross_domain.csv", df[["train_domain", "test_domain", "mae_mps", "mae_frac_range", "study_mae_mps"]])
    write_csv(out / "cross_domain_full.csv", df)
    gm = pd.DataFrame(res["gradient_metric"])
    write_csv(out / "gradient_metric.csv", gm[["domain", "gradient_metric"]])
    sal = res["saliency"]
    tags = list(sal)
    k = len(sal[tags[0]]["images"])
    fig, axes = plt.subplots(len(tags), k, figsize=(2.6 * k, 2.6 * len(tags)), squeeze=False)
    for r, tag in enumerate(tags):
        for c in range(k):
            ax = axes[r][c]
            ax.imshow(np.asarray(sal[tag]["maps"][c]), cmap="inferno")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{tag}\n{Path(sal[tag]['images'][c]).name}", fontsize=7)
    savefig(fig, out / "saliency.png")
    g = df.set_index(["train_domain", "test_domain"])

    def cell(a, b, key):
        return g.loc[(a, b)][key] if (a, b) in g.index and key in g.columns else float("nan")

    def mae(a, b):
        return (f"{cell(a, b, 'mae_mps'):.2f} m/s (95 % CI {cell(a, b, 'mae_lo'):.2f}-{cell(a, b, 'mae_hi'):.2f}; "
                f"{cell(a, b, 'mae_over_baseline'):.2f}x the mean baseline, CI {cell(a, b, 'ratio_lo'):.2f}-"
                f"{cell(a, b, 'ratio_hi'):.2f})")

    r_crit = chance_correlation(g)
    comp = [f"{c['a']} minus {c['b']}: {c['mae_difference']:+.2f} m/s (95 % CI {c['lo']:+.2f} to {c['hi']:+.2f})"
            for c in res.get("comparisons", [])]
    sharp_c0 = cell("sharp_c0", "sharp_c0", "corr")
    text = [
        f"- Blur plus context (blurred, coupling 1): {mae('blurred', 'blurred')}; context alone (sharp, coupling 1): "
        f"{mae('sharp', 'sharp')}; cross: blurred→sharp {cell('blurred', 'sharp', 'mae_mps'):.2f}, "
        f"sharp→blurred {cell('sharp', 'blurred', 'mae_mps'):.2f} m/s.",
        f"- Blur alone (blurred, coupling 0): {mae('blurred_c0', 'blurred_c0')}.",
        f"- Indoor drone: tilt following its acceleration (drone) {mae('drone', 'drone')}; tilt drawn apart from speed "
        f"(drone_c0, blur the only cue) {mae('drone_c0', 'drone_c0')}.",
        f"- Validity control (sharp, coupling 0, no cue to speed): {mae('sharp_c0', 'sharp_c0')}, correlation of "
        f"prediction with truth {sharp_c0:.2f} (blur alone: {cell('blurred_c0', 'blurred_c0', 'corr'):.2f}; with "
        f"{int(cell('sharp_c0', 'sharp_c0', 'n_sequences') or 0)} test sequences a correlation under {r_crit:.2f} is "
        "within chance)"
        + (": no significant cue reaches the sharp model, as it must be." if within_chance(sharp_c0, r_crit)
           else ": the sharp model tracks speed beyond chance, so something carries speed into sharp frames; "
                "investigate."),
        *(["- Paired on the same test frames (sequences resampled): " + "; ".join(comp) + "."] if comp else []),
        *[f"- {r['train_domain']} measured none of the {r['test_domain']} test frames (it reported every one as "
          "unmeasurable)." for r in empty],
        "- Input-gradient saliency, share in the outer quarter ring of the image (which covers 75 % of its area): "
        + ", ".join(f"{t} {sal[t]['periphery_fraction_mean']:.2f}" for t in tags) + ".",
    ]
    cols = ["train_domain", "test_domain", "mae_mps", "mae_lo", "mae_hi", "study_mae_mps", "baseline_mae_mps",
            "mae_over_baseline", "ratio_lo", "ratio_hi", "ratio_seed_sd", "n_seeds", "r2", "corr", "n", "n_sequences",
            "unmeasured_frac"]
    df = df.reindex(columns=list(dict.fromkeys(cols + list(df.columns))))
    return ["## Train × test domains (test splits)", "", "mae_lo/mae_hi and ratio_lo/ratio_hi: 95 % intervals from "
            "resampling test sequences and, for models trained with several seeds (n_seeds), the seeds too; their "
            "MAEs are seed means and ratio_seed_sd the spread over seeds. Rows without training are scored on the "
            "frames they measured, "
            "against the mean on those same frames; unmeasured_frac is the share they reported as unmeasurable.", "",
            md_table(df[cols]), "", "## Gradient blur metric (Table 1)", "",
            md_table(gm), "", *text, "", "![saliency](saliency.png)"]


def chance_correlation(g: pd.DataFrame) -> float:
    """Largest |correlation| that chance gives with the sharp_c0 test sequence count (frames are not independent)."""
    n_seq = int(g.loc[("sharp_c0", "sharp_c0")].get("n_sequences", 0) or 0) if ("sharp_c0", "sharp_c0") in g.index else 0
    return 2 / np.sqrt(n_seq) if n_seq else float("nan")


def within_chance(corr: float, r_crit: float) -> bool:
    """Whether a correlation is within chance; an undefined one (constant predictions) carries no cue."""
    return bool(np.isnan(corr) or abs(corr) < r_crit)


TRAINED = ("blurred", "sharp", "frame_avg", "dusk", "drone", "blurred_c0", "sharp_c0", "drone_c0")


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md."""
    rows = []
    for r in (r for r in res["cross_domain"] if r["n"] > 0):
        what = (f"train {r['train_domain']} → test {r['test_domain']}" if r["train_domain"] in TRAINED
                else f"{r['train_domain']} (no training) on {r['test_domain']}")
        rows.append({"experiment": "[exp4](exp4/README.md)", "result": f"{what}, MAE m/s", "velnet": r["mae_mps"],
                     "study": r["study_mae_mps"]})
    return rows


def controls(res: dict) -> list[dict]:
    """Rows of the controls table (computed in `run`, judged on their intervals by velnet.controls)."""
    return res.get("controls", [])
