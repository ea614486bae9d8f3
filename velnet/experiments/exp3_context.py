"""Experiment 3: the scene-context probe: predicted speed per scene class on `places`, and a linear class probe."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from data_tools.scene import INDOOR_CLASSES

from ..probes import linear_class_probe
from ..scoring import correlation
from ..tables import md_table, pyplot, savefig, write_csv
from .context import StudyContext

NAME = "exp3"
TITLE = "Experiment 3: scene-context probe"
# The trained models it reads: `velnet run` trains them first (side by side with study.train_jobs).
USES_MODELS = ("velocity_blurred", "velocity_blurred_c0")


def run(study: StudyContext) -> dict:
    """Context probe: velocity networks on places; per-class predicted speed; linear class probe."""
    rows, probes = [], []
    for tag in ("velocity_blurred", "velocity_blurred_c0"):
        s, pred = study.predict(tag, "places", None)
        for cls, g in s.labels.assign(pred=pred).groupby("scene_class"):
            rows.append({"model": tag, "scene_class": cls, "indoor": bool(cls in INDOOR_CLASSES),
                         "mean_pred_mps": float(g.pred.mean()), "std_pred_mps": float(g.pred.std(ddof=0)),
                         "true_mean_mps": float(g.speed_mps.mean()), "true_min_mps": float(g.speed_mps.min()),
                         "true_max_mps": float(g.speed_mps.max()), "n": int(len(g))})
        tr, te = study.split("places", "train"), study.split("places", "test")
        probe = linear_class_probe(study.fc7(tag, "places", "train"), tr.labels.scene_class.to_numpy(),
                                   study.fc7(tag, "places", "test"), te.labels.scene_class.to_numpy(),
                                   seed=study.seed)
        probes.append({"model": tag, **probe})
    return {"context": rows, "class_probe": probes}


def report(res: dict, out: Path) -> list[str]:
    """Exp 3 tables and the per-class figure."""
    plt = pyplot()
    df = pd.DataFrame(res["context"])[["model", "scene_class", "indoor", "mean_pred_mps", "std_pred_mps",
                                       "true_mean_mps", "true_min_mps", "true_max_mps", "n"]]
    write_csv(out / "context.csv", df[["model", "scene_class", "mean_pred_mps", "std_pred_mps", "true_mean_mps", "n"]])
    probe = pd.DataFrame(res["class_probe"])[["model", "accuracy", "chance", "n_classes", "n"]]
    write_csv(out / "class_probe.csv", probe)
    models = list(dict.fromkeys(df.model))
    fig, axes = plt.subplots(1, len(models), figsize=(5.5 * len(models), 4), squeeze=False)
    for ax, m in zip(axes[0], models):
        g = df[df.model == m].reset_index(drop=True)
        x = np.arange(len(g))
        colors = ["m" if ind else "k" for ind in g.indoor]
        ax.bar(x, g.mean_pred_mps, yerr=g.std_pred_mps, color=colors, alpha=0.6, capsize=3,
               label="predicted (mean ± std); magenta = indoor")
        ax.errorbar(x + 0.25, g.true_mean_mps, yerr=[g.true_mean_mps - g.true_min_mps, g.true_max_mps - g.true_mean_mps],
                    fmt="s", color="C1", capsize=3, label="true speed (mean, range)")
        ax.set_xticks(x, g.scene_class, rotation=30)
        ax.set_ylabel("speed [m/s]")
        ax.set_title(m)
        ax.legend(fontsize=7)
    savefig(fig, out / "context.png")
    text = []
    for m in models:
        g = df[df.model == m]
        corr = correlation(g.true_mean_mps, g.mean_pred_mps)
        p = probe[probe.model == m].iloc[0]
        text.append(f"- {m}: per-class mean prediction vs the class's true mean speed, correlation {corr:.2f}; "
                    f"linear probe of scene class from fc7: accuracy {p.accuracy:.2f} (majority-class rate {p.chance:.2f}, "
                    f"uniform chance {1 / p.n_classes:.2f} over {p.n_classes} classes).")
    return ["## Predicted speed per scene class on `places`", "", md_table(df.drop(columns=["true_min_mps", "true_max_mps"])),
            "", "## Linear probe of scene class", "", md_table(probe), "", *text, "", "![context](context.png)"]


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md."""
    return [{"experiment": "[exp3](exp3/README.md)", "result": f"scene-class probe accuracy ({r['model']})",
             "velnet": r["accuracy"], "study": None} for r in res["class_probe"]]
