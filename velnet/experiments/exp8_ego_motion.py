"""Experiment 8 (beyond the study): the camera's full ego-motion from one frame, and the sign of it.

One network regresses the camera-frame velocity and rotation rates (vx, vy, vz in m/s; wx, wy, wz in
deg/s) from one frame, on driving renders (speed apart from the scene, coupling 0) and drone renders
(tilt apart from speed), each through a global and a rolling shutter (`readout_s`). Half the sequences
are travelled backwards (`reverse_fraction`: the same path and poses, time reversed), so the sign of
the motion is not given by the data: a global shutter's blur is the same forwards and backwards in
time, while a rolling shutter reads later rows from further along the path.

- per axis: RMSE against the zero-velocity and the training-mean baselines (Image-as-an-IMU's table
  form), the ratio to the zero-velocity RMSE with 95 % intervals over test sequences and seeds;
- heading: the angle between predicted and true translation; the sign: the share of frames whose
  predicted travel direction points the right way (dot product > 0), over all frames that move and
  over those whose blur is at least 3 px;
- the positive control: the same network on driving renders that all run forwards (the sign given by
  the data), where the blur alone gives the speed (blurred_c0's 0.33 x the mean): its vz must beat the
  training mean by half on the whole interval, or a failure elsewhere says nothing about the shutter;
- the sharp control (no exposure, global shutter): every axis at its baseline;
- the physics baselines on the same axes, on the driving sets (one frame a test sequence, the first, which
  has a successor): the single-image ground-plane blur model searching speed and turn together (its speed has
  no sign: forward assumed) and the two-frame ground-plane VO searched both ways (two frames carry the sign);
- a figure of the exposure path on the ground (the motion field of the true and of the predicted
  ego-motion over the frame's exposure) for the fastest test frames of the driving sets.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ..controls import NO_SKILL_RATIO, control_row
from ..stats import hierarchical_bootstrap
from ..tables import md_table, pyplot, savefig, write_csv
from . import kept
from .common import scatter_figure
from .context import StudyContext

NAME = "exp8"
TITLE = "Experiment 8: full ego-motion from one frame, global and rolling shutter"

EGO = ("vx_mps", "vy_mps", "vz_mps", "wx_dps", "wy_dps", "wz_dps")
TRANSLATION, ROTATION = EGO[:3], EGO[3:]
READOUT_S = 0.03  # x study.exposure_scale, as the exposure (velnet.study.registry.render_config)
CAR = {"context_coupling": 0.0, "reverse_fraction": 0.5}
DRONE = {"attitude_from_speed": False, "reverse_fraction": 0.5}
# domain -> (kind, shutter, preset, overrides)
SETS = {"ego_car": ("driving", "global", "blurred", CAR),
        "ego_car_rs": ("driving", "rolling", "blurred", {**CAR, "readout_s": READOUT_S}),
        "ego_drone": ("drone", "global", "drone", DRONE),
        "ego_drone_rs": ("drone", "rolling", "drone", {**DRONE, "readout_s": READOUT_S}),
        "ego_car_sharp": ("driving", "sharp", "sharp", CAR),
        "ego_car_fwd": ("driving forwards", "global", "blurred", {**CAR, "reverse_fraction": 0.0})}
DOMAINS = {d: (preset, dict(over)) for d, (_, _, preset, over) in SETS.items()}
# Where a frame does not show the sign, the vector model's Euclidean loss is least at 0 on every axis (half the
# sequences run each way), and the magnitude goes with the sign. A second network on each reversed driving set
# regresses the speed and the reversal flag apart: the magnitude is then read whatever the sign, and the sign is
# a head of its own (flag > 0.5: travelling backwards).
SIGN_HEAD = ("speed_mps", "reversed")
SIGN_MODELS = {"egomotion_car_sign": "ego_car", "egomotion_car_rs_sign": "ego_car_rs"}
MODELS = {**{f"egomotion_{d[4:]}": (d, EGO) for d in SETS}, **{t: (d, SIGN_HEAD) for t, d in SIGN_MODELS.items()}}
USES_MODELS = ()
SEEDED_MODELS = tuple(MODELS)
SKIPPABLE = tuple(SETS)  # a study may leave out any but one (study.skip_domains)


MOVING_MPS = 0.5  # a translation axis "moves" where its zero-velocity RMSE is at least this
MIN_SPEED_MPS = 1.0  # frames slower than this have no travel direction to get right
SIGN_BLUR_PX = 3.0
RATIO_TARGET, SIGN_TARGET, POSITIVE_TARGET = 0.3, 0.9, 0.5
SIGN_CHANCE_HI = 0.6  # a global shutter's sign head: its whole interval at or under this (chance is 0.5)
BLUR_BINS_PX = ((0.0, 1.0), (1.0, 3.0), (3.0, 9.0), (9.0, np.inf))
QUIVER_FRAMES = 3


EGO_COLUMNS = ("domain", "shutter", "target", "rmse", "zero_velocity_rmse", "mean_rmse", "lo", "hi",
               "over_zero_velocity", "ratio_lo", "ratio_hi", "mae", "n_seeds", "n", "n_test_sequences", "test_set")
SIGN_COLUMNS = ("domain", "shutter", "sign_accuracy", "lo", "hi", "n", "min_blur_px", "n_test_sequences", "n_seeds",
                "test_set", "method")
BASELINE_COLUMNS = ("method", *EGO_COLUMNS[:-1], "coverage", "test_set")
CNN, SIGN_METHOD = "velnet", "velnet_sign_head"
BLUR_COLUMNS = ("domain", "shutter", "blur_px_lo", "blur_px_hi", "n", "median_heading_error_deg", "yaw_rate_mae_dps",
                "mean_speed_mps")


def _tag(domain: str) -> str:
    """Model tag of an exp8 domain."""
    return f"egomotion_{domain[4:]}"


def _axis_rows(domain: str, y: np.ndarray, preds: np.ndarray, mean: np.ndarray, seqs: np.ndarray,
               seed: int, targets: tuple[str, ...] = EGO) -> list[dict]:
    """axis_rows of an exp8 set."""
    return axis_rows(*SETS[domain][:2], domain, y, preds, mean, seqs, seed, targets)


def axis_rows(kind: str, shutter: str, domain: str, y: np.ndarray, preds: np.ndarray, mean: np.ndarray,
              seqs: np.ndarray, seed: int, targets: tuple[str, ...] = EGO) -> list[dict]:
    """Per target: seed-mean RMSE and MAE, both baselines' RMSE, RMSE / zero-velocity RMSE with its interval.

    y (N, D) true, preds (n_seeds, N, D); kind and shutter name the set, domain is its test set.
    """
    rows = []
    for k, t in enumerate(targets):
        err = preds[:, :, k] - y[None, :, k]
        zero = float(np.sqrt((y[:, k] ** 2).mean()))
        # An axis that does not move (a car's pitch rate) has no ratio to give.
        ratio = hierarchical_bootstrap(
            lambda s, i, e=err, yk=y[:, k]: float(np.sqrt((e[np.ix_(s, i)] ** 2).mean(axis=1)).mean()
                                                  / np.sqrt((yk[i] ** 2).mean())) if (yk[i] ** 2).mean() > 1e-12
            else float("nan"), len(err), seqs, seed=seed)
        rmse = float(np.sqrt((err ** 2).mean(axis=1)).mean())
        rows.append({"domain": kind, "shutter": shutter, "target": t, "rmse": rmse,
                     "zero_velocity_rmse": zero, "mean_rmse": float(np.sqrt(((y[:, k] - mean[k]) ** 2).mean())),
                     "lo": ratio[1] * zero, "hi": ratio[2] * zero, "over_zero_velocity": ratio[0],
                     "ratio_lo": ratio[1], "ratio_hi": ratio[2], "mae": float(np.abs(err).mean()),
                     "n_seeds": int(len(err)), "n": int(len(y)), "n_test_sequences": int(len(np.unique(seqs))),
                     "test_set": domain})
    return rows


def _travel_right(y: np.ndarray, preds: np.ndarray) -> np.ndarray:
    """(n_seeds, N): whether each predicted translation points the true one's way (positive dot product)."""
    return (preds[:, :, :3] * y[None, :, :3]).sum(axis=2) > 0


def _sign_row(domain: str, right: np.ndarray, speed_mps: np.ndarray, blur_px: np.ndarray, seqs: np.ndarray, seed: int,
              min_blur_px: float = 0.0, method: str = CNN) -> dict:
    """Seed-mean share of moving frames (blur >= min_blur_px) whose sign of travel is right (right: (n_seeds, N))."""
    keep = (speed_mps >= MIN_SPEED_MPS) & (blur_px >= min_blur_px)
    right = right[:, keep]
    est, lo, hi = hierarchical_bootstrap(lambda s, i: float(right[np.ix_(s, i)].mean()), len(right), seqs[keep],
                                         seed=seed) if keep.any() else (float("nan"),) * 3
    kind, shutter = SETS[domain][:2]
    return {"domain": kind, "shutter": shutter, "sign_accuracy": est, "lo": lo, "hi": hi, "n": int(keep.sum()),
            "min_blur_px": min_blur_px, "n_test_sequences": int(len(np.unique(seqs[keep]))), "n_seeds": len(right),
            "test_set": domain, "method": method}


def _sign_rows(domain: str, right: np.ndarray, speed_mps: np.ndarray, blur_px: np.ndarray, seqs: np.ndarray,
               seed: int, method: str = CNN) -> list[dict]:
    """The sign's share over all moving frames and over those blurred by at least SIGN_BLUR_PX."""
    return [_sign_row(domain, right, speed_mps, blur_px, seqs, seed, b, method) for b in (0.0, SIGN_BLUR_PX)]


def _sign_head_rows(study: StudyContext, tag: str, domain: str) -> tuple[list[dict], list[dict]]:
    """The sign-head model on its set: its speed's row (ego_motion.csv) and the sign of its reversal flag."""
    s, preds = study.predict_seeds(tag, domain)  # (n_seeds, N, 2): speed m/s, reversal flag
    y = s.labels[list(SIGN_HEAD)].to_numpy(np.float64)
    seqs, blur = s.labels.sequence.to_numpy(), s.labels.blur_px_max.to_numpy(float)
    mean = study.split(domain, "train", SIGN_HEAD).targets.numpy().mean(axis=0)
    right = (preds[:, :, 1] > 0.5) == (y[None, :, 1] > 0.5)
    return (_axis_rows(domain, y[:, :1], preds[:, :, :1], mean[:1], seqs, study.seed, SIGN_HEAD[:1]),
            _sign_rows(domain, right, y[:, 0], blur, seqs, study.seed, SIGN_METHOD))


def _heading_and_yaw(domain: str, y: np.ndarray, preds: np.ndarray, blur_px: np.ndarray) -> list[dict]:
    """Median heading error (deg) of moving frames and yaw-rate MAE (deg/s) per blur bin, seed means."""
    v, pv = y[:, :3], preds[:, :, :3]
    cos = (pv * v[None]).sum(axis=2) / np.maximum(np.linalg.norm(pv, axis=2) * np.linalg.norm(v, axis=1)[None], 1e-9)
    heading = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    yaw_err = np.abs(preds[:, :, 4] - y[None, :, 4])
    moving = np.linalg.norm(v, axis=1) >= MIN_SPEED_MPS
    kind, shutter = SETS[domain][:2]
    rows = []
    for lo, hi in BLUR_BINS_PX:
        m = (blur_px >= lo) & (blur_px < hi)
        rows.append({"domain": kind, "shutter": shutter, "blur_px_lo": lo, "blur_px_hi": hi, "n": int(m.sum()),
                     "median_heading_error_deg": float(np.median(heading[:, m & moving], axis=1).mean())
                     if (m & moving).any() else float("nan"),
                     "yaw_rate_mae_dps": float(yaw_err[:, m].mean()) if m.any() else float("nan"),
                     "mean_speed_mps": float(np.linalg.norm(v[m], axis=1).mean()) if m.any() else float("nan")})
    return rows


def _baseline_rows(study: StudyContext, domain: str, y: np.ndarray, blur: np.ndarray, seqs: np.ndarray,
                   frames: np.ndarray, mean: np.ndarray) -> tuple[list[dict], list[dict]]:
    """Per-axis and sign rows of the physics baselines on the first frame of every test sequence of a driving set."""
    rows = np.flatnonzero(frames == pd.Series(frames).groupby(seqs).transform("min").to_numpy())
    axes, signs = [], []
    for method, pred in study.ego_baselines(domain, rows).items():
        m = np.zeros(len(y), bool)
        m[rows] = np.isfinite(pred[rows]).all(axis=1)
        if not m.any():
            continue
        extra = {"method": method, "coverage": float(m.sum() / len(rows))}
        axes += [{**r, **extra} for r in _axis_rows(domain, y[m], pred[None, m], mean, seqs[m], study.seed)]
        signs += _sign_rows(domain, _travel_right(y[m], pred[None, m]), np.linalg.norm(y[m, :3], axis=1), blur[m],
                            seqs[m], study.seed, method)
    return axes, signs


def run(study: StudyContext) -> dict:
    """Every exp8 model on its own domain's test split: per-axis errors, the sign, heading and yaw by blur; the
    physics baselines on the driving sets."""
    axes, signs, by_blur, scatter, quiver, base_axes = [], [], [], {}, {}, []
    sets = kept(SKIPPABLE, study.skip_domains, NAME)
    for domain in sets:
        s, preds = study.predict_seeds(_tag(domain), domain)  # (n_seeds, N, 6)
        y = s.labels[list(EGO)].to_numpy(np.float64)
        seqs, blur = s.labels.sequence.to_numpy(), s.labels.blur_px_max.to_numpy(float)
        mean = study.split(domain, "train", EGO).targets.numpy().mean(axis=0)
        axes += _axis_rows(domain, y, preds, mean, seqs, study.seed)
        signs += _sign_rows(domain, _travel_right(y, preds), np.linalg.norm(y[:, :3], axis=1), blur, seqs, study.seed)
        by_blur += _heading_and_yaw(domain, y, preds, blur)
        scatter[domain] = {"true": y.tolist(), "pred": preds.mean(axis=0).tolist()}
        if SETS[domain][0].startswith("driving"):
            b_axes, b_signs = _baseline_rows(study, domain, y, blur, seqs, s.labels.frame.to_numpy(), mean)
            base_axes += b_axes
            signs += b_signs
        if SETS[domain][0].startswith("driving") and SETS[domain][1] != "sharp":
            fastest = np.argsort(-np.linalg.norm(y[:, :3], axis=1))[:QUIVER_FRAMES]
            cam = study.camera(domain)
            quiver[domain] = {"camera": {"width_px": cam.width_px, "height_px": cam.height_px,
                                         "focal_px": cam.focal_px, "height_m": cam.height_m,
                                         "pitch_deg": cam.pitch_deg},
                              "frames": [{"true": y[i].tolist(), "pred": preds[:, i].mean(axis=0).tolist(),
                                          "exposure_s": float(s.labels.exposure_s.iloc[i]),
                                          "image": str(s.labels.image.iloc[i])} for i in fastest]}
    for tag, domain in ((t, d) for t, d in SIGN_MODELS.items() if d in sets):
        head_axes, head_signs = _sign_head_rows(study, tag, domain)
        axes += head_axes
        signs += head_signs
    return {"ego_motion": axes, "sign": signs, "by_blur": by_blur, "scatter": scatter, "quiver": quiver,
            "baselines": base_axes, "controls": _controls(axes, signs)}


def _controls(axes: list[dict], signs: list[dict]) -> list[dict]:
    """exp8's targets as controls on whole intervals: moving translation axes and yaw at <= 0.3 x zero velocity,
    the sign at >= 90 % with a rolling shutter at >= 3 px of blur (where such frames exist), the positive control
    (every sequence forwards), the sharp control at its baseline; the sign heads: the speed read whatever the sign,
    and a global shutter's sign at chance."""
    def over_mean(name: str, r: dict, op: str, target: float) -> dict:
        """A control on a set's RMSE over the training mean's (its RMSE interval divided by the same constant)."""
        m = max(r["mean_rmse"], 1e-12)
        return control_row(name, "RMSE / mean-baseline RMSE", r["rmse"] / m, r["lo"] / m, r["hi"] / m, op, target,
                           r["n_test_sequences"], r["n_seeds"])

    out = []
    for r in axes:
        if r["target"] == "speed_mps":  # a sign head's speed
            out.append(over_mean(f"positive: speed whatever the sign ({r['test_set']}, sign head), RMSE / "
                                 "training-mean RMSE", r, "<=", POSITIVE_TARGET))
            continue
        if r["test_set"] == "ego_car_fwd" and r["target"] == "vz_mps":
            out.append(over_mean("positive: every sequence forwards (ego_car_fwd), vz RMSE / training-mean RMSE", r,
                                 "<=", POSITIVE_TARGET))
            continue
        if r["shutter"] == "sharp" and r["target"] == "vz_mps":
            out.append(over_mean("negative: no exposure (ego_car_sharp), vz RMSE / training-mean RMSE", r, ">=",
                                 NO_SKILL_RATIO))
        # yaw is a target wherever the set turns at all; an axis that never moves has no ratio to judge
        moves = (r["target"] in TRANSLATION and r["zero_velocity_rmse"] >= MOVING_MPS
                 or r["target"] == "wy_dps" and r["zero_velocity_rmse"] > 0)
        if r["shutter"] != "sharp" and moves and r["test_set"] != "ego_car_fwd":
            out.append(control_row(f"target: {r['target']} RMSE / zero velocity ({r['domain']}, {r['shutter']} "
                                   "shutter)", "RMSE / zero-velocity RMSE", r["over_zero_velocity"], r["ratio_lo"],
                                   r["ratio_hi"], "<=", RATIO_TARGET, r["n_test_sequences"], r["n_seeds"]))
    for r in signs:
        if r["method"] not in (CNN, SIGN_METHOD) or r["n"] == 0:
            continue
        who = "" if r["method"] == CNN else ", sign head"
        if r["shutter"] == "rolling" and r["min_blur_px"] == SIGN_BLUR_PX:
            out.append(control_row(f"target: sign of travel, rolling shutter, blur >= {SIGN_BLUR_PX:g} px "
                                   f"({r['domain']}{who})", "share of frames", r["sign_accuracy"], r["lo"], r["hi"],
                                   ">=", SIGN_TARGET, r["n_test_sequences"], r["n_seeds"]))
        if r["method"] == SIGN_METHOD and r["shutter"] == "global" and r["min_blur_px"] == 0:
            out.append(control_row(f"negative: sign of travel, global shutter ({r['domain']}, sign head)",
                                   "share of frames", r["sign_accuracy"], r["lo"], r["hi"], "<=", SIGN_CHANCE_HI,
                                   r["n_test_sequences"], r["n_seeds"]))
    return out


def controls(res: dict) -> list[dict]:
    """Rows of the controls table (computed in `run`, judged on their intervals by velnet.controls)."""
    return res.get("controls", [])


def _quiver_figure(res: dict, out: Path) -> bool:
    """The exposure path (px) of ground points under the true (black) and predicted (red) ego-motion."""
    from data_tools.camera import Camera

    sets = [d for d in res.get("quiver", {}) if res["quiver"][d]["frames"]]
    if not sets:
        return False
    plt = pyplot()
    n = max(len(res["quiver"][d]["frames"]) for d in sets)
    fig, axs = plt.subplots(len(sets), n, figsize=(3.2 * n, 2.8 * len(sets)), squeeze=False)
    for i, d in enumerate(sets):
        cam = Camera(**res["quiver"][d]["camera"])
        u, v = np.meshgrid(np.linspace(4, cam.width_px - 4, 8), np.linspace(cam.height_px * 0.55, cam.height_px - 3, 5))
        z = cam.ground_depth_m(u, v)
        for j, fr in enumerate(res["quiver"][d]["frames"]):
            ax = axs[i, j]
            for key, colour in (("true", "k"), ("pred", "r")):
                e = np.asarray(fr[key])
                du, dv = cam.motion_field_px_per_s(u, v, z, e[:3], np.radians(e[3:]))
                ax.quiver(u, v, du * fr["exposure_s"], dv * fr["exposure_s"], color=colour, angles="xy",
                          scale_units="xy", scale=1, width=0.006, label=key)
            ax.set_xlim(0, cam.width_px)
            ax.set_ylim(cam.height_px, 0)
            t = np.asarray(fr["true"])
            ax.set_title(f"{d} {Path(fr['image']).stem}: vz {t[2]:+.1f} m/s", fontsize=7)
            ax.tick_params(labelsize=6)
    axs[0, 0].legend(fontsize=6, loc="upper left")
    fig.suptitle("exposure path of ground points (px): true (black), predicted (red)", fontsize=8)
    savefig(fig, out / "exposure_paths.png")
    return True


def report(res: dict, out: Path) -> list[str]:
    """Per-axis table, the sign table, heading and yaw by blur, the scatter figure."""
    ego = pd.DataFrame(res["ego_motion"]).reindex(columns=list(EGO_COLUMNS))
    sign = pd.DataFrame(res["sign"]).reindex(columns=list(SIGN_COLUMNS))
    by_blur = pd.DataFrame(res["by_blur"]).reindex(columns=list(BLUR_COLUMNS))
    write_csv(out / "ego_motion.csv", ego)
    write_csv(out / "sign.csv", sign)
    write_csv(out / "heading_yaw_by_blur.csv", by_blur)
    base = pd.DataFrame(res.get("baselines", [])).reindex(columns=list(BASELINE_COLUMNS))
    write_csv(out / "baselines.csv", base)
    scatter_figure(res, out, "ego_motion_scatter.png", EGO)
    lines = ["## Ego-motion per axis", "",
             "RMSE in each target's units (m/s, deg/s), seed means; `lo`-`hi` is the RMSE's 95 % interval over test "
             "sequences and seeds, `over_zero_velocity` the ratio to predicting no motion. Half the sequences run "
             "backwards, so the translation's zero-velocity RMSE is its spread. Rows with target `speed_mps` are the "
             "sign head's speed (speed and the reversal flag regressed apart), read whatever the sign.", "",
             md_table(ego.drop(columns=["test_set"])), "",
             "## The sign of the motion", "",
             f"Share of frames moving at least {MIN_SPEED_MPS:g} m/s whose predicted velocity points the right way "
             f"(positive dot product with the true one); all such frames, and those whose blur reaches {SIGN_BLUR_PX:g} "
             "px. Chance is 0.5. `velnet` is the six-output network, `velnet_sign_head` the sign head's reversal flag "
             "(> 0.5: backwards) on the reversed driving sets, the others the physics baselines on one frame a "
             "sequence.", "", md_table(sign.drop(columns=["test_set"])), ""]
    for r in sign.itertuples():
        if not r.n:
            continue
        side = ("above chance" if r.lo > 0.5 else "below chance" if r.hi < 0.5 else "not distinguishable from chance")
        lines.append(f"- {r.method}, {r.domain}, {r.shutter} shutter, blur >= {r.min_blur_px:g} px: "
                     f"{r.sign_accuracy:.3f} (CI {r.lo:.3f}-{r.hi:.3f}, {r.n} frames): {side}.")
    lines += ["", "## Physics baselines on the same axes", "",
              "On the driving sets, the first frame of every test sequence: `single_image_ground_blur` fits the "
              "ground plane's radial box blur with speed and turn together (one frame: its speed has no sign, "
              "forward is assumed; no exposure, no estimate), `two_frame_ground_plane_vo` aligns the ground of that "
              "frame and the next, searched forwards and backwards. Both assume a global shutter. The zero-velocity "
              "RMSE and the ratio's interval are over the frames a method measured (`coverage`: their share).", "",
              md_table(base.drop(columns=["test_set"])) if len(base) else "(no driving set measured)", "",
              "## Heading and yaw-rate error by blur", "", md_table(by_blur), "",
              "![predicted against true](ego_motion_scatter.png)"]
    if _quiver_figure(res, out):
        lines += ["", "The exposure path of flat-ground points over each frame's exposure (the motion field of the "
                  "labels' and of the predicted ego-motion, `data_tools.camera.Camera.motion_field_px_per_s`), for "
                  "the fastest test frames of the driving sets:", "", "![exposure paths](exposure_paths.png)"]
    return lines


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md: vz and yaw-rate ratios, and the sign at >= 3 px."""
    rows = [{"experiment": "[exp8](exp8/README.md)", "result": f"{r['target']} RMSE / zero velocity, {r['domain']}, "
             f"{r['shutter']} shutter", "velnet": r["over_zero_velocity"], "study": None}
            for r in res["ego_motion"] if r["target"] in ("vz_mps", "wy_dps")]
    rows += [{"experiment": "[exp8](exp8/README.md)", "result": f"sign of travel, {r['domain']}, {r['shutter']} "
              f"shutter, blur >= {r['min_blur_px']:g} px" + ("" if r.get("method", CNN) == CNN else f", {r['method']}"),
              "velnet": r["sign_accuracy"], "study": None}
             for r in res["sign"] if r["min_blur_px"] > 0 and r["n"] > 0]
    return rows
