"""Experiment 1: velocity regression on `blurred` against the mean, other-task fc7 and non-CNN baselines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..probes import REGRESSORS, fit_predict
from ..scoring import mean_baseline, regression_metrics
from ..tables import md_table, pyplot, savefig, write_csv
from .context import StudyContext

NAME = "exp1"
TITLE = "Experiment 1: velocity regression"
# The trained models it reads: `velnet run` trains them first (side by side with study.train_jobs).
USES_MODELS = ("velocity_blurred", "velocity_blurred_c0", "othertask_depth")


def run(study: StudyContext) -> dict:
    """Velocity regression on blurred, against the mean and other-task fc7 baselines."""
    rows, seq = [], {}
    for tag in ("velocity_blurred", "velocity_blurred_c0"):
        domain = study.domain_of(tag)
        s, pred = study.predict(tag, domain)
        rows.append({"model": tag, "test_domain": domain, **regression_metrics(s.targets.numpy(), pred)})
        rows.append({"model": f"mean_baseline({domain})", "test_domain": domain,
                     **regression_metrics(s.targets.numpy(), mean_baseline(study.train_mean(domain), len(s)))})
        seq[tag] = {"sequence": s.labels.sequence.tolist(), "frame": s.labels.frame.tolist(),
                    "speed_mps": s.targets.tolist(), "pred_mps": pred.tolist()}
    tr, te = study.split("blurred", "train"), study.split("blurred", "test")
    Xtr, Xte = study.fc7("othertask_depth", "blurred", "train"), study.fc7("othertask_depth", "blurred", "test")
    for reg in REGRESSORS:
        pred = fit_predict(reg, Xtr, tr.targets.numpy(), Xte, seed=study.seed)
        rows.append({"model": f"othertask_depth_fc7+{reg}", "test_domain": "blurred",
                     **regression_metrics(te.targets.numpy(), pred)})
        if reg == "mlp":
            seq["othertask_depth_fc7+mlp"] = {"sequence": te.labels.sequence.tolist(),
                                              "frame": te.labels.frame.tolist(),
                                              "speed_mps": te.targets.tolist(), "pred_mps": pred.tolist()}
    rows += [{"model": name, "test_domain": "blurred", **m} for name, m in study.baselines("blurred")]
    intervals = [{"model": tag, **study.intervals(tag)} for tag in ("velocity_blurred", "velocity_blurred_c0")]
    return {"metrics": rows, "sequences": seq, "needles": _needles(study, "blurred"), "intervals": intervals}


def _needles(study: StudyContext, domain: str, step: int = 4) -> dict:
    """Flow between the first two test frames, and the flow left after removing the fitted ego-motion."""
    from ..baselines.flow import dense_flow, ego_flow, fit_ego_motion

    te = study.split(domain, "test")
    a = te.images[0].permute(1, 2, 0).numpy()
    b = te.images[1].permute(1, 2, 0).numpy()
    flow = dense_flow(a, b)
    em = fit_ego_motion(flow)
    resid = flow - ego_flow(em, flow.shape[:2])
    sl = (slice(step // 2, None, step), slice(step // 2, None, step))
    return {"image": te.labels.image[0], "frame_png": a.tolist(), "step": step,
            "flow": flow[sl].round(3).tolist(), "residual": resid[sl].round(3).tolist(),
            "ego": {"tx_px": em.tx, "ty_px": em.ty, "rotation_rad": em.rotation, "scale": em.scale},
            "speed_mps": float(te.targets[0])}


def _predictions_figure(seq: dict, path: Path) -> None:
    """Four blurred test sequences, truth against the CNN, and the test scatter of the CNN and the other-task MLP."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    v = pd.DataFrame(seq["velocity_blurred"])
    for i, (sid, g) in enumerate(v.groupby("sequence")):
        if i >= 4:
            break
        g = g.sort_values("frame")
        axes[0].plot(g.frame / 10.0, g.speed_mps, "-", color=f"C{i}", label=f"seq {sid} truth")
        axes[0].plot(g.frame / 10.0, g.pred_mps, "--", color=f"C{i}", label=f"seq {sid} predicted")
    axes[0].set_xlabel("time in sequence [s]")
    axes[0].set_ylabel("speed [m/s]")
    axes[0].set_title("blurred test sequences: truth (solid) vs VGG16 (dashed)")
    axes[0].legend(fontsize=7, ncol=2)
    for tag, mk in (("velocity_blurred", "o"), ("othertask_depth_fc7+mlp", "x")):
        d = pd.DataFrame(seq[tag])
        axes[1].scatter(d.speed_mps, d.pred_mps, s=10, marker=mk, alpha=0.6, label=tag)
    lim = [0, max(1.0, float(v.speed_mps.max()) * 1.1)]
    axes[1].plot(lim, lim, "k-", lw=1, label="identity")
    axes[1].set_xlabel("true speed [m/s]")
    axes[1].set_ylabel("predicted speed [m/s]")
    axes[1].set_title("test set scatter")
    axes[1].legend(fontsize=8)
    savefig(fig, path)


def _interval_lines(intervals: list[dict]) -> list[str]:
    """The prediction-interval table of the report (test coverage and width of each model's intervals)."""
    iv = pd.DataFrame([{"model": r["model"], "coverage_target": r["coverage_target"],
                        "coverage (absolute)": r["absolute"]["coverage"],
                        "mean width m/s (absolute)": r["absolute"]["mean_width_mps"],
                        "coverage (mc_dropout)": r["mc_dropout"]["coverage"],
                        "mean width m/s (mc_dropout)": r["mc_dropout"]["mean_width_mps"], "n": r["n"]}
                       for r in intervals])
    return ["", "## Prediction intervals", "", "Split-conformal intervals fitted on the validation split, "
            "measured on the test split: one half-width for every image (absolute), or scaled by the image's "
            "MC-dropout spread.", "", md_table(iv)]


def _needle_lines(res: dict, out: Path, cnn_mae_mps: float) -> list[str]:
    """The flow-needle figure of one test pair and the two physics baselines' sentences."""
    plt = pyplot()
    nd = res["needles"]
    img = np.asarray(nd["frame_png"], dtype=np.uint8)
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5))
    for ax, key, title in ((axes[0], "flow", "two-frame flow (DIS)"),
                           (axes[1], "residual", "flow minus fitted ego-motion")):
        f = np.asarray(nd[key])
        st = nd["step"]
        ys, xs = np.mgrid[st // 2: st // 2 + st * f.shape[0]: st, st // 2: st // 2 + st * f.shape[1]: st]
        ax.imshow(img)
        ax.quiver(xs, ys, f[..., 0], f[..., 1], color="yellow", angles="xy", scale_units="xy", scale=1, width=0.004)
        ax.set_title(f"{title} [px per frame]", fontsize=9)
        ax.set_xlabel("x [px]")
        ax.set_ylabel("y [px]")
    savefig(fig, out / "flow_needles.png")
    e = nd["ego"]
    lines = ["", f"Needle plot of `{nd['image']}` ({nd['speed_mps']:.1f} m/s): fitted ego-motion "
             f"tx {e['tx_px']:.2f} px, ty {e['ty_px']:.2f} px, rotation {e['rotation_rad']:.4f} rad, "
             f"scale {e['scale']:.4f} per frame.", "", "![flow needles](flow_needles.png)"]
    rows = {r["model"]: r for r in res["metrics"]}
    fl = rows.get("two_frame_ground_plane_vo")
    if fl:
        lines += ["", f"Two frames (direct ground-plane visual odometry, no learning): {fl['mae_mps']:.2f} m/s "
                  f"MAE on the {1 - fl.get('unmeasured_frac', 0):.0%} of consecutive test pairs it could measure "
                  f"(it says so for the rest), against {cnn_mae_mps:.2f} m/s from one image with the CNN."]
    gb = rows.get("single_image_ground_blur")
    if gb and gb.get("n"):
        lines += ["", f"One image, blur physics on the ground plane (no learning): {gb['mae_mps']:.2f} m/s MAE "
                  f"against {gb['baseline_mae_mps']:.2f} for the mean on the {1 - gb['unmeasured_frac']:.0%} of "
                  f"test frames it could measure (correlation with truth {gb['corr']:.2f}); it reports the rest "
                  "as unmeasurable."]
    return lines


def report(res: dict, out: Path) -> list[str]:
    """Exp 1 tables and figures; returns README lines."""
    # A non-CNN method that measured no test frame has no metrics; the text says so instead of a row of NaN.
    empty = [r for r in res["metrics"] if r["n"] == 0]
    df = pd.DataFrame([r for r in res["metrics"] if r["n"] > 0])[["model", "test_domain", "mae_mps", "rmse_mps",
                                                                  "r2", "n"]]
    write_csv(out / "metrics.csv", df)
    _predictions_figure(res["sequences"], out / "predictions.png")
    best = df.set_index("model")
    vel = best.loc["velocity_blurred"]
    base = best.loc["mean_baseline(blurred)"]
    other = best.loc["othertask_depth_fc7+mlp"]
    text = [f"The VGG16 trained on `blurred` reaches {vel.mae_mps:.2f} m/s test MAE (R² {vel.r2:.2f}) against "
            f"{base.mae_mps:.2f} m/s for predicting the training mean and {other.mae_mps:.2f} m/s for fc7 features "
            f"of a network trained on another task (median depth) fed to an MLP. The study reports 3.15 m/s on KITTI."]
    shown = df.assign(study_mae_mps=[3.15 if m == "velocity_blurred" else None for m in df.model])
    lines = ["## Test metrics", "", "The study's number (KITTI, seed 001) beside ours where one exists.", "",
             md_table(shown), "", *text, "", "![predictions](predictions.png)"]
    if res.get("intervals"):
        lines += _interval_lines(res["intervals"])
    if "needles" in res:
        lines += _needle_lines(res, out, vel.mae_mps)
    lines += [f"\n{r['model']} measured none of the {r['test_domain']} test frames (it reported every one as "
              "unmeasurable)." for r in empty]
    return lines


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md."""
    return [{"experiment": "[exp1](exp1/README.md)", "result": f"{r['model']} on blurred, MAE m/s",
             "velnet": r["mae_mps"], "study": 3.15 if r["model"] == "velocity_blurred" else None}
            for r in res["metrics"]
            if r["model"] in ("velocity_blurred", "mean_baseline(blurred)", "othertask_depth_fc7+mlp")]
