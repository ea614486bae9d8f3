"""Experiment 7 (beyond the study): blur or context, by intervention.

Test sets are rendered where the speed that moved the camera during the exposure (`blur_speed_mps`,
drawn per frame from the global range) is independent of the speed that placed the camera and chose
the scene (`speed_mps`, which at context coupling c is tied to the scene class). Models trained on
ordinary frames at coupling 0, 0.5 and 1 predict them, and their predictions are regressed on both
speeds: the blur slope says how much of the answer follows the blur, the scene slope how much follows
what the scene and pose say. Slopes of the seed-mean prediction, with 95 % intervals over test
sequences and training seeds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..stats import hierarchical_bootstrap
from ..tables import md_table, pyplot, savefig, write_csv
from .context import StudyContext

NAME = "exp7"
TITLE = "Experiment 7: blur swap"

# The swap test sets come from exp7's own world seed (every sequence a test sequence), so no scene or
# trajectory of any training split reappears in them whatever the study's seed and test seed.
SWAP_SEED = 2 ** 31 + 7
# (context coupling, training domain, model tag, swap test domain)
MODELS_AT = ((0.0, "blurred_c0", "velocity_blurred_c0", "swap_c0"),
             (0.5, "blurred_c05", "velocity_blurred_c05", "swap_c05"),
             (1.0, "blurred", "velocity_blurred", "swap_c1"))
DOMAINS = {"blurred_c05": ("blurred", {"context_coupling": 0.5}),
           **{test: ("blurred", {"context_coupling": c, "blur_speed_swap": True, "test_only": True, "seed": SWAP_SEED,
                                 "test_seed": SWAP_SEED}) for c, _, _, test in MODELS_AT}}
MODELS = {"velocity_blurred_c05": ("blurred_c05", "speed_mps")}
USES_MODELS = ()
SEEDED_MODELS = tuple(tag for _, _, tag, _ in MODELS_AT)
CSV_COLUMNS = ("model", "context_coupling", "blur_slope", "blur_lo", "blur_hi", "scene_slope", "scene_lo", "scene_hi",
               "n_test_sequences", "n_seeds")


def slopes(pred: np.ndarray, blur_speed: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """(blur slope, scene slope): least-squares coefficients of pred (N,) on blur_speed_mps and speed_mps (N,)."""
    X = np.column_stack([np.ones_like(blur_speed), blur_speed, speed])
    coef, *_ = np.linalg.lstsq(X, pred, rcond=None)
    return coef[1:]


def run(study: StudyContext) -> dict:
    """Regress each coupling's predictions on the swap test set on blur speed and scene speed."""
    rows, points = [], {}
    for c, _train_domain, tag, test in MODELS_AT:
        s, preds = study.predict_seeds(tag, test)
        blur = s.labels.blur_speed_mps.to_numpy(float)
        speed = s.labels.speed_mps.to_numpy(float)
        seqs = s.labels.sequence.to_numpy()
        out = {"model": tag, "context_coupling": c, "test_domain": test, "n_test_sequences": int(len(np.unique(seqs))),
               "n_seeds": int(len(preds)), "n": int(len(blur)),
               "corr_blur_scene": float(np.corrcoef(blur, speed)[0, 1])}
        for k, name in enumerate(("blur", "scene")):
            est, lo, hi = hierarchical_bootstrap(
                lambda si, i, k=k, p=preds, b=blur, v=speed: slopes(p[si][:, i].mean(axis=0), b[i], v[i])[k], len(preds),
                seqs,
                seed=study.seed)
            per_seed = [slopes(p, blur, speed)[k] for p in preds]
            out.update({f"{name}_slope": est, f"{name}_lo": lo, f"{name}_hi": hi,
                        f"{name}_seed_sd": float(np.std(per_seed, ddof=1)) if len(preds) > 1 else float("nan")})
        rows.append(out)
        points[tag] = {"blur_speed_mps": blur.round(3).tolist(), "speed_mps": speed.round(3).tolist(),
                       "pred_mps": preds.mean(axis=0).round(3).tolist()}
    return {"blur_swap": rows, "points": points}


def report(res: dict, out: Path) -> list[str]:
    """Exp 7 table (blur_swap.csv), the slopes figure and the scatter of predictions against both speeds."""
    plt = pyplot()
    df = pd.DataFrame(res["blur_swap"])
    write_csv(out / "blur_swap.csv", df[list(CSV_COLUMNS)])
    fig, axes = plt.subplots(1, 1 + len(df), figsize=(4.2 * (1 + len(df)), 3.8))
    x = np.arange(len(df))
    for off, name, colour in ((-0.15, "blur", "tab:blue"), (0.15, "scene", "tab:orange")):
        v = df[f"{name}_slope"]
        axes[0].errorbar(x + off, v, yerr=[v - df[f"{name}_lo"], df[f"{name}_hi"] - v], fmt="o", capsize=4,
                         color=colour, label=f"{name} slope (95 % CI)")
    axes[0].axhline(0, color="k", lw=0.8)
    axes[0].axhline(1, color="k", ls="--", lw=0.8)
    axes[0].set_xticks(x, [f"coupling {c:g}" for c in df.context_coupling])
    axes[0].set_ylabel("slope of prediction [m/s per m/s]")
    axes[0].legend(fontsize=8)
    axes[0].set_title("what the prediction follows")
    for ax, (_, r) in zip(axes[1:], df.iterrows()):
        p = res["points"][r.model]
        ax.scatter(p["blur_speed_mps"], p["pred_mps"], s=5, alpha=0.5, label="vs blur speed")
        ax.scatter(p["speed_mps"], p["pred_mps"], s=5, alpha=0.5, label="vs scene speed")
        lim = max(max(p["blur_speed_mps"]), max(p["speed_mps"]), 1.0)
        ax.plot([0, lim], [0, lim], "k--", lw=0.8)
        ax.set_xlabel("speed [m/s]")
        ax.set_ylabel("seed-mean prediction [m/s]")
        ax.set_title(f"{r.model} (coupling {r.context_coupling:g})", fontsize=9)
        ax.legend(fontsize=7)
    savefig(fig, out / "blur_swap.png")
    text = []
    for _, r in df.iterrows():
        text.append(f"- Coupling {r.context_coupling:g} ({r.model}, {r.n_seeds} seeds, {r.n_test_sequences} test "
                    f"sequences): blur slope {r.blur_slope:.2f} ({r.blur_lo:.2f}-{r.blur_hi:.2f}), scene slope "
                    f"{r.scene_slope:.2f} ({r.scene_lo:.2f}-{r.scene_hi:.2f}); blur and scene speed correlate "
                    f"{r.corr_blur_scene:+.2f} in its test set.")
    cols = ["model", "context_coupling", "blur_slope", "blur_lo", "blur_hi", "blur_seed_sd", "scene_slope", "scene_lo",
            "scene_hi", "scene_seed_sd", "n_test_sequences", "n_seeds", "n"]
    return ["## Blur speed and scene speed drawn apart", "",
            "Each test frame's exposure moves the camera at `blur_speed_mps` (drawn per frame from the global range, "
            "in the direction of travel) while its pose, scene class and trajectory follow `speed_mps`. A network "
            "that reads blur has blur slope 1 and scene slope 0; one that reads the scene, the reverse.", "",
            md_table(df.reindex(columns=cols)), "", *text, "", "![blur swap](blur_swap.png)"]


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md."""
    rows = []
    for r in res["blur_swap"]:
        for name in ("blur", "scene"):
            rows.append({"experiment": "[exp7](exp7/README.md)",
                         "result": f"{name} slope at coupling {r['context_coupling']:g} ({r[f'{name}_lo']:.2f}-"
                                   f"{r[f'{name}_hi']:.2f})", "velnet": r[f"{name}_slope"], "study": None})
    return rows
