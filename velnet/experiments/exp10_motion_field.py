"""Experiment 10 (beyond the study): full ego-motion from one frame through its motion field.

exp8's six-output network reads nothing of rotation, and a signed velocity through a global shutter collapses to
zero. Here the motions blur by rotation (`handheld`: a walking hand-held camera, 1 rad/s RMS shake an axis;
`car_turning`; `drone_agile`), and a network predicts the blur's motion field and depth, then solves the
motion-field equations for (vx, vy, vz, wx, wy, wz) by least squares (velnet.motion_field). Rows, per axis as
RMSE / zero-velocity RMSE with intervals over test sequences and seeds: the direct regression (exp8's head,
trained with the same sign-invariant loss through a global shutter, so it is not exp8's collapse), the
motion-field network, the oracle (the true field and depth through the same solve: the approach's ceiling), and
two-frame ground-plane VO; and the `bound` row, what the frame itself holds: the RMS of the per-axis Cramér–Rao
bounds (velnet bound --ego: the scene known, the frame's own noise) on the middle frames of
study.ego_bound_sequences test sequences a set, over the zero-velocity RMSE of the same frames. Through a global
shutter every method is scored up to one global sign of the six-vector; a rolling shutter is trained and scored
signed. The rotation's sign, which no local bound sees, has its own rows: each model's own, the oracle's (through a
global shutter, the true line field and depth with the forward travel the prior's way: what the field holds), and
the bound's, the ideal two-point test against the nearest render with the rotation reversed (velnet bound --sign).
The still twin (the camera not moving during the exposure) is the negative control, the oracle the positive one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ..bound import EGO_COLUMNS, SIGN_COLUMNS, bound_table
from ..config import EGO_TARGETS
from ..controls import NO_SKILL_RATIO, control_row
from ..data import dataset_render_config, load_motion_labels
from ..ego_solve import OBSERVABLE_SHRINK, ROW_TIME_DEGREE, align_sign, doubled, ego_from_dense
from ..motion_field import dense_targets
from ..stats import hierarchical_bootstrap, sequence_bootstrap
from ..tables import interval_cell, md_table, pyplot, savefig, write_csv
from . import kept
from .common import middle_frames, scatter_figure
from .context import StudyContext
from .exp8_ego_motion import READOUT_S, axis_rows
from .exp10_posterior import COVERAGE, coverage_lines, coverage_rows, posterior_fit_lines, posterior_fit_rows

NAME = "exp10"
TITLE = "Experiment 10: ego-motion from the motion field"

EGO = EGO_TARGETS
LABELS = {"motion_labels": True}
# domain -> (kind, shutter, preset, overrides)
SETS = {"mf_handheld": ("handheld", "global", "handheld", dict(LABELS)),
        "mf_handheld_rs": ("handheld", "rolling", "handheld", {**LABELS, "readout_s": READOUT_S}),
        "mf_car_turning": ("car_turning", "global", "car_turning", dict(LABELS)),
        "mf_drone_agile": ("drone_agile", "global", "drone_agile", dict(LABELS)),
        # the still twin: the shutter open as long, the camera not moving during it (no blur, no field)
        "mf_handheld_still": ("handheld", "still", "handheld", {**LABELS, "blur_speed_scale": 0.0})}
DOMAINS = {d: (preset, dict(over)) for d, (_, _, preset, over) in SETS.items()}
DIRECT_SETS = ("mf_handheld", "mf_handheld_rs")  # the direct regression beside the network where the targets ask


def _signed(domain: str) -> bool:
    """Whether a set's frames carry the sign of their motion (a rolling shutter)."""
    return SETS[domain][1] == "rolling"


MODELS = {**{f"mfnet_{d[3:]}": (d, EGO, {"head": "motion_field", "sign_invariant": not _signed(d)}) for d in SETS},
          **{f"mfdirect_{d[3:]}": (d, EGO, {"sign_invariant": not _signed(d)}) for d in DIRECT_SETS}}
USES_MODELS = ()
SEEDED_MODELS = tuple(MODELS)
SKIPPABLE = tuple(SETS)  # a study may leave out any but one (study.skip_domains)
RENDERED_DOMAINS = tuple(SETS)  # the bound row re-renders their test frames: never an imported dataset
SIGN_BLUR_PX = 3.0
TARGETS = {"rotation": 0.25, "translation": 0.5, "vs_direct": 0.7, "sign": 0.9, "oracle": 0.1,
           "coverage": (0.85, 0.95), "never_worse": 1.05}
LEARNED = ("motion_field", "direct")  # the methods that must never be worse than answering zero velocity
COLUMNS = ("method", "domain", "shutter", "target", "rmse", "zero_velocity_rmse", "mean_rmse", "lo", "hi",
           "over_zero_velocity", "ratio_lo", "ratio_hi", "over_prior", "prior_lo", "prior_hi", "mae", "n_seeds", "n",
           "n_test_sequences", "test_set", "size_px")
WORSE = 1.05  # a row whose whole interval lies above this many times zero velocity's RMSE is worse than no answer


def _aligned(preds: np.ndarray, y: np.ndarray, signed: bool, scale: np.ndarray) -> np.ndarray:
    """preds (n_seeds, N, 6), each frame's six-vector or its negative, whichever is nearer y (N, 6) in units of
    scale (6,) (the training labels' spread per axis), unless signed."""
    if signed:
        return preds
    yt, st = torch.from_numpy(y), torch.from_numpy(np.asarray(scale, np.float64))
    return np.stack([align_sign(torch.from_numpy(p), yt, st).numpy() for p in preds])


def _oracle(study: StudyContext, domain: str, s) -> np.ndarray:
    """(N, 6) exp10's oracle on a set's test split s (oracle_ego)."""
    return oracle_ego(study.dataset(domain), s.labels, lifted=not _signed(domain))


def oracle_ego(root, labels: pd.DataFrame, lifted: bool) -> np.ndarray:
    """(N, 6) the true field and depth of a rendered dataset's frames `labels` through the network's solve (m/s,
    deg/s): with `lifted` (a global shutter) the field's doubled-angle form, its lines, through the lifted solve,
    else the signed field."""
    from data_tools.camera import Camera

    rc = dataset_render_config(root)
    cam = Camera.from_render_config(rc)
    dense = dense_targets(load_motion_labels(root, labels), (cam.height_px, cam.width_px))
    e = torch.tensor(labels.exposure_s.to_numpy(np.float32))
    field = doubled(dense[:, :2]) if lifted else dense[:, :2]
    with torch.no_grad():
        return ego_from_dense(field, dense[:, 2:3], e, cam.focal_px, cam.width_px, cam.height_px, None, rc.readout_s,
                              lifted).double().numpy()


def _sign_row(method: str, domain: str, y: np.ndarray, preds: np.ndarray, blur: np.ndarray, seqs: np.ndarray,
              seed: int) -> dict:
    """Share of frames blurred by >= SIGN_BLUR_PX whose predicted rotation points the true one's way (w' . w > 0,
    one unit on every axis): the translation's sign is the prior's (a walker, a car and a drone move forwards), so
    a six-vector's sign in the labels' units would read about right whatever the frame shows, and in raw units
    it mixed m/s with deg/s."""
    right = ((preds[..., 3:] * y[None, :, 3:]).sum(axis=2) > 0).astype(float)
    return sign_share(method, domain, right, blur, seqs, seed, len(right))


def forward_travel(pred: np.ndarray) -> np.ndarray:
    """pred (N, 6) with each frame's six-vector turned to travel forwards (vz >= 0): the prior's sign of a global
    shutter's twin pair, so the rotation keeps the sign the frame gives it relative to the forward travel."""
    return np.where(pred[:, 2:3] < 0, -pred, pred)


def sign_share(method: str, domain: str, right: np.ndarray, blur: np.ndarray, seqs: np.ndarray, seed: int,
                n_seeds: int) -> dict:
    """A sign table row: the mean of right (rows, N) (a seed's 0/1 a frame, or the bound's ideal accuracy: velnet
    bound's sign_ideal, above which no one-frame reader's sign can be) over the frames blurred by >= SIGN_BLUR_PX
    where it is finite, its interval over rows and test sequences."""
    keep = (blur >= SIGN_BLUR_PX) & np.isfinite(right).all(axis=0)
    est, lo, hi = (hierarchical_bootstrap(lambda si, i: float(right[:, keep][np.ix_(si, i)].mean()), len(right),
                                          seqs[keep], seed=seed) if keep.any() else (float("nan"),) * 3)
    return {"method": method, "domain": SETS[domain][0], "shutter": SETS[domain][1], "sign_accuracy": est, "lo": lo,
            "hi": hi, "n": int(keep.sum()), "min_blur_px": SIGN_BLUR_PX,
            "n_test_sequences": int(len(np.unique(seqs[keep]))), "n_seeds": n_seeds, "test_set": domain}


def _over_prior(y: np.ndarray, preds: np.ndarray, mean: np.ndarray, seqs: np.ndarray, seed: int) -> list[dict]:
    """Per axis of y (N, D), the RMSE of preds (n_seeds, N, D) over that of answering the training labels' mean
    (D,) (the prior's answer: what a frame that holds nothing should say), with its interval over test sequences
    and seeds; an axis the test frames do not spread about that mean has none."""
    out = []
    for k in range(y.shape[1]):
        def stat(si, i, e=preds[:, :, k] - y[None, :, k], k=k):
            prior = np.sqrt(((y[i, k] - mean[k]) ** 2).mean())
            return float(np.sqrt((e[np.ix_(si, i)] ** 2).mean(axis=1)).mean() / prior) if prior > 1e-12 \
                else float("nan")

        est, lo, hi = hierarchical_bootstrap(stat, len(preds), seqs, seed=seed)
        out.append({"over_prior": est, "prior_lo": lo, "prior_hi": hi})
    return out


def _vs_direct(domain: str, y: np.ndarray, mf: np.ndarray, direct: np.ndarray, seqs: np.ndarray, seed: int) -> list:
    """Per axis: the motion-field network's RMSE over the direct regression's, on the same frames and seeds."""
    rows = []
    for k, t in enumerate(EGO):
        def stat(si, i, k=k):
            a = np.sqrt(((mf[np.ix_(si, i)][..., k] - y[i, k]) ** 2).mean())
            return float(a / max(np.sqrt(((direct[np.ix_(si, i)][..., k] - y[i, k]) ** 2).mean()), 1e-12))

        est, lo, hi = hierarchical_bootstrap(stat, min(len(mf), len(direct)), seqs, seed=seed)
        rows.append({"test_set": domain, "target": t, "ratio": est, "lo": lo, "hi": hi, "n_seeds": min(len(mf),
                     len(direct)), "n_test_sequences": int(len(np.unique(seqs)))})
    return rows


def planned_work(s, test_sequences) -> dict[str, int]:
    """The bound work `run` does at StudyConfig s, in velnet.study.plan's units: frames given the six-axis bound (the
    middle frames of study.ego_bound_sequences test sequences a moving set); test_sequences(domain) -> sequences."""
    per_set = {d: min(s.ego_bound_sequences, test_sequences(d)) for d in kept(SKIPPABLE, s.skip_domains, NAME)}
    n = sum(k for d, k in per_set.items() if SETS[d][1] != "still")
    sign = sum(k for d, k in per_set.items() if SETS[d][1] == "global")
    return {"bound_frames": n, "ego_bound_frames": n, "sign_bound_frames": sign}


def run(study: StudyContext) -> dict:
    """Every method on every set's test split: per-axis rows, the sign, the motion-field net against the direct one."""
    axes, signs, vs, scatter, field_frames, covered, fits = [], [], [], {}, {}, [], []
    for domain in kept(SKIPPABLE, study.skip_domains, NAME):
        kind, shutter = SETS[domain][:2]
        signed = _signed(domain)
        s, mf = study.predict_seeds(f"mfnet_{domain[3:]}", domain)
        y = s.labels[list(EGO)].to_numpy(np.float64)
        seqs, blur = s.labels.sequence.to_numpy(), s.labels.blur_px_max.to_numpy(float)
        train_y = study.split(domain, "train", EGO).targets.numpy().astype(np.float64)
        mean, spread = train_y.mean(axis=0), np.maximum(train_y.std(axis=0), 1e-3)
        size = study.camera(domain).width_px
        # The sign rows read each model's own sign (through a global shutter: chance, what the frame can tell);
        # the axis rows score up to it.
        raw = {"motion_field": mf}
        if domain in DIRECT_SETS:
            raw["direct"] = study.predict_seeds(f"mfdirect_{domain[3:]}", domain)[1]
        oracle = _oracle(study, domain, s)
        methods = {"oracle": _aligned(oracle[None], y, signed, spread),
                   **{m: _aligned(p, y, signed, spread) for m, p in raw.items()}}
        mf = methods["motion_field"]
        if "direct" in methods:
            vs += _vs_direct(domain, y, mf, methods["direct"], seqs, study.seed)
        first = np.flatnonzero(s.labels.frame.to_numpy() == s.labels.groupby("sequence").frame.transform("min"))
        for method, pred in study.ego_baselines(domain, first).items():
            if method == "two_frame_ground_plane_vo":
                ok = np.zeros(len(y), bool)
                ok[first] = np.isfinite(pred[first]).all(axis=1)
                if ok.any():
                    axes += [{**r, "method": "two_frame_vo", "size_px": size}
                             for r in axis_rows(kind, shutter, domain, y[ok], pred[None, ok], mean, seqs[ok],
                                                study.seed)]
        for method, pred in methods.items():
            axes += [{**r, **p, "method": method, "size_px": size}
                     for r, p in zip(axis_rows(kind, shutter, domain, y, pred, mean, seqs, study.seed),
                                     _over_prior(y, pred, mean, seqs, study.seed))]
            if method in raw:
                signs.append(_sign_row(method, domain, y, raw[method], blur, seqs, study.seed))
        if not signed:  # through a rolling shutter the oracle's signed field is the truth's sign itself
            signs.append(_sign_row("oracle", domain, y, forward_travel(oracle)[None], blur, seqs, study.seed))
        if study.ego_bound_sequences and shutter != "still":  # the still twin holds no blur: its bound is infinite
            rows = middle_frames(s, study.ego_bound_sequences)
            study.step(f"{domain}: the six-axis bound and the sign of {len(rows)} frames")
            b = bound_table(study.dataset(domain), "test", progress=False, images=list(s.labels.image.iloc[rows]),
                            ego=True, workers=study.workers, sign=shutter == "global")
            axes += [{**r, "size_px": size} for r in bound_rows(kind, shutter, domain, y[rows],
                                                                  b[list(EGO_COLUMNS)].to_numpy(float), mean,
                                                                  seqs[rows], study.seed)]
            if shutter == "global":  # a rolling shutter's frame: over 30 CPU-min for its sign at 64 px
                signs.append(sign_share("bound", domain, b[SIGN_COLUMNS[1]].to_numpy(float)[None], blur[rows],
                                        seqs[rows], study.seed, 0))
        covered += coverage_rows(study, domain, kind, shutter, s, y, seqs)
        fits += posterior_fit_rows(study, domain)
        scatter[domain] = {"true": y.tolist(), "pred": mf.mean(axis=0).tolist()}
        if domain == "mf_handheld":
            field_frames = _field_example(study, domain, s, blur)
    return {"axes": axes, "sign": signs, "vs_direct": vs, "scatter": scatter, "field": field_frames,
            "coverage": covered, "posterior_fit": fits,
            "notes": ["A frame holds the mean motion over its exposure, the targets are the motion at the frame time: "
                      "the oracle's ceiling is that difference (hand-held shake of 0.5-4 Hz averaged over 35-90 ms).",
                      f"Through a rolling shutter each row shows the motion of its own time: the solve takes (v, w) "
                      f"as a polynomial of degree {ROW_TIME_DEGREE} in the row time and each row's point where it "
                      "was then (velnet.motion_field.solve_ego_motion).",
                      f"Intervals: split-conformal on the validation split per axis, scaled by each frame's "
                      f"posterior standard deviation (velnet predict --interval posterior, at {COVERAGE:.0%}); an "
                      "axis is observable where the frame narrows the training prior below "
                      f"{OBSERVABLE_SHRINK:g} of its width, else it answers the prior's mean and width.",
                      f"The bound row: the RMS of the per-axis Cramér–Rao bounds of the middle frames of at most "
                      f"{study.ego_bound_sequences} test sequences a moving set (the scene known, the frame's own "
                      "noise; velnet bound --ego) over the zero-velocity RMSE of those frames: what no unbiased "
                      "reader of one frame can beat (its mae: a Gaussian reader's at the bound).",
                      "The sign's bound row: on the same frames, the mean over frames of Phi(d / 2), d the distance in "
                      "the frame's noise from its render to the nearest render with the rotation reversed and the "
                      "forward speed held (velnet bound --ego --sign; the scene known): the ideal two-point test's "
                      "accuracy, above which no one-frame reader's sign can be; global shutters only (a rolling "
                      "shutter's frame took over 30 CPU-min). The oracle's sign row (global shutter) "
                      "turns its solve's six-vector to travel forwards, as the prior does."]}


def bound_rows(kind: str, shutter: str, domain: str, y: np.ndarray, crb: np.ndarray, mean: np.ndarray,
               seqs: np.ndarray, seed: int) -> list[dict]:
    """The `bound` row per axis: RMS of the frames' Cramér–Rao bounds crb (N, 6) (the targets' units; NaN or inf
    where a frame holds none) over the zero-velocity RMSE of the same frames y (N, 6), with its interval over test
    sequences (frames whose bound on the axis is infinite left out of that axis); its mae is an unbiased Gaussian
    reader's at the bound (sqrt(2 / pi) crb), its mean_rmse the training mean's (N, 6) on those frames."""
    out = []
    for k, t in enumerate(EGO):
        ok = np.isfinite(crb[:, k])
        c2, y2, sq = crb[ok, k] ** 2, y[ok, k] ** 2, seqs[ok]
        zero = float(np.sqrt(y2.mean())) if ok.any() else float("nan")
        def ratio(i, c2=c2, y2=y2):
            return float(np.sqrt(c2[i].mean() / y2[i].mean())) if y2[i].mean() > 1e-12 else float("nan")

        est, lo, hi = sequence_bootstrap(ratio, sq, seed=seed) if ok.any() else (float("nan"),) * 3
        rmse = float(np.sqrt(c2.mean())) if ok.any() else float("nan")
        mean_rmse = float(np.sqrt(((y[ok, k] - mean[k]) ** 2).mean())) if ok.any() else float("nan")
        mae = float(np.sqrt(2 / np.pi) * crb[ok, k].mean()) if ok.any() else float("nan")
        out.append({"method": "bound", "domain": kind, "shutter": shutter, "target": t, "rmse": rmse,
                    "zero_velocity_rmse": zero, "mean_rmse": mean_rmse, "lo": lo * zero, "hi": hi * zero,
                    "over_zero_velocity": est, "ratio_lo": lo, "ratio_hi": hi, "mae": mae, "n_seeds": 0,
                    "n": int(ok.sum()), "n_test_sequences": int(len(np.unique(sq))), "test_set": domain})
    return out


def _field_example(study: StudyContext, domain: str, s, blur: np.ndarray) -> dict:
    """The most blurred test frame of a set: its image, its true field and the first seed's predicted field (px)."""
    i = int(np.argmax(blur))
    model = study.model(f"mfnet_{domain[3:]}")
    cam = study.camera(domain)
    with torch.no_grad():
        pred = model.field_px(model.trunk(s.images[i:i + 1].float() / 255.0))[0].numpy()
    true = dense_targets(load_motion_labels(study.dataset(domain), s.labels.iloc[i:i + 1]),
                         (cam.height_px, cam.width_px), model.cfg.dense_stride)[0, :2].numpy()
    return {"image": s.images[i].permute(1, 2, 0).numpy().tolist(), "true": true.tolist(), "pred": pred.tolist(),
            "blur_px_max": float(blur[i])}


def _controls(res: dict) -> list[dict]:
    """The targets and controls on whole intervals (velnet.controls judges them at the powered scale). An axis that
    does not move has no ratio and no row; one test sequence gives a ratio without an interval: listed, never met."""
    out = []
    res = {k: [_nan_for_none(r) for r in res.get(k, [])] for k in ("axes", "vs_direct", "sign", "coverage")}
    for r in res["axes"]:
        if not np.isfinite(r["over_zero_velocity"]):
            continue  # an axis the set does not move has no ratio to judge (exp8's rule)
        where = f"{r['test_set']}, {r['target']}"
        if r["method"] == "motion_field" and r["test_set"] == "mf_handheld":
            kind = "rotation" if r["target"].startswith("w") else "translation"
            out.append(control_row(f"target: motion field, {where} <= {TARGETS[kind]} x zero velocity",
                                   "RMSE / zero-velocity RMSE", r["over_zero_velocity"], r["ratio_lo"],
                                   r["ratio_hi"], "<=", TARGETS[kind], r["n_test_sequences"], r["n_seeds"]))
        if r["method"] in LEARNED and r["shutter"] != "still":
            out.append(control_row(f"target: {r['method']} never worse than zero velocity ({where})",
                                   "RMSE / zero-velocity RMSE", r["over_zero_velocity"], r["ratio_lo"],
                                   r["ratio_hi"], "<=", TARGETS["never_worse"], r["n_test_sequences"],
                                   r["n_seeds"]))
        if r["method"] == "motion_field" and r["shutter"] == "still":
            # Against the prior's answer, not zero velocity: a frame with no blur holds nothing, so the right answer
            # is the training mean, which on forward travel (a walker's 1.3 m/s) is far better than zero.
            out.append(control_row(f"negative: the still twin no better than the prior ({where})",
                                   "RMSE / prior-mean RMSE", r["over_prior"], r["prior_lo"], r["prior_hi"], ">=",
                                   NO_SKILL_RATIO, r["n_test_sequences"], r["n_seeds"]))
        if r["method"] == "oracle" and r["shutter"] != "still":
            out.append(control_row(f"positive: the oracle's true field and depth ({where})",
                                   "RMSE / zero-velocity RMSE", r["over_zero_velocity"], r["ratio_lo"], r["ratio_hi"],
                                   "<=", TARGETS["oracle"], r["n_test_sequences"], 0))
    for r in res["vs_direct"]:
        if not np.isfinite(r["ratio"]):
            continue
        out.append(control_row(f"target: motion field over direct regression ({r['test_set']}, {r['target']})",
                               "RMSE ratio", r["ratio"], r["lo"], r["hi"], "<=", TARGETS["vs_direct"],
                               r["n_test_sequences"], r["n_seeds"]))
    for r in res["coverage"]:
        for op, target in zip((">=", "<="), TARGETS["coverage"]):
            out.append(control_row(f"target: {COVERAGE:.0%} intervals cover {op} {target:g} ({r['test_set']}, "
                                   f"{r['target']})", "share of test frames", r["coverage"], r["coverage_lo"],
                                   r["coverage_hi"], op, target, r["n_test_sequences"], r["n_seeds"]))
    for r in res["sign"]:
        if r["shutter"] == "rolling" and r["method"] == "motion_field" and r["n"]:
            out.append(control_row(f"target: sign through a rolling shutter, blur >= {SIGN_BLUR_PX:g} px "
                                   f"({r['test_set']})", "share of frames", r["sign_accuracy"], r["lo"], r["hi"],
                                   ">=", TARGETS["sign"], r["n_test_sequences"], r["n_seeds"]))
    return out


def _nan_for_none(row: dict) -> dict:
    """A results row with JSON's nulls (no interval) back to NaN."""
    return {k: float("nan") if v is None else v for k, v in row.items()}


def controls(res: dict) -> list[dict]:
    """Rows of the controls table."""
    return _controls(res)


def _field_figure(res: dict, out: Path) -> bool:
    """A frame, its true field and the predicted one (magnitude, px over the exposure, at the model's dense stride)."""
    f = res.get("field") or {}
    if not f:
        return False
    plt = pyplot()
    true, pred = np.asarray(f["true"]), np.asarray(f["pred"])
    vmax = float(max(np.hypot(*true).max(), 1e-6))
    fig, axs = plt.subplots(1, 3, figsize=(10, 3.4))
    axs[0].imshow(np.asarray(f["image"], dtype=np.uint8))
    axs[0].set_title(f"frame (blur_px_max {f['blur_px_max']:.1f} px)", fontsize=8)
    for ax, fld, name in ((axs[1], true, "true field |f| (px)"), (axs[2], pred, "predicted field |f| (px)")):
        im = ax.imshow(np.hypot(*fld), vmin=0, vmax=vmax, cmap="magma")
        ax.set_title(name, fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.046)
    for ax in axs:
        ax.axis("off")
    savefig(fig, out / "field.png")
    return True


def report(res: dict, out: Path) -> list[str]:
    """The per-axis table (exp8's columns with method and size_px), the sign, against the direct regression."""
    axes = pd.DataFrame(res["axes"]).reindex(columns=list(COLUMNS))
    write_csv(out / "ego_motion.csv", axes)
    sign = pd.DataFrame(res["sign"])
    write_csv(out / "sign.csv", sign)
    vs = pd.DataFrame(res["vs_direct"]).reindex(columns=["test_set", "target", "ratio", "lo", "hi", "n_seeds",
                                                          "n_test_sequences"])
    write_csv(out / "vs_direct.csv", vs)
    scatter_figure(res, out, "motion_field_scatter.png", EGO)
    piv = axes.assign(cell=list(map(interval_cell, axes.over_zero_velocity, axes.ratio_lo, axes.ratio_hi)))
    piv = piv.pivot_table(index=["test_set", "method"], columns="target", values="cell", aggfunc="first")
    lines = ["## RMSE / zero-velocity RMSE per axis (95 % intervals; every column in ego_motion.csv)", "",
             "Global shutter: every method scored up to one global sign of the six-vector (each frame's sign the one "
             "nearer the truth in units of the training labels' spread per axis); rolling shutter signed.",
             "", md_table(piv.reindex(columns=list(EGO)).reset_index()), "", *_worse_than_no_answer(axes),
             "## The motion-field network over the direct regression (RMSE ratio, same frames and seeds)", "",
             md_table(vs) if len(vs) else "(no set with both models)", "",
             f"## Sign of the rotation (w' . w > 0), frames blurred by >= {SIGN_BLUR_PX:g} px", "",
             md_table(sign[["method", "test_set", "shutter", "sign_accuracy", "lo", "hi", "n", "n_seeds"]])
             if len(sign) else "", "", "![predicted against true](motion_field_scatter.png)"]
    lines += coverage_lines(res, out) + posterior_fit_lines(res, out)
    if _field_figure(res, out):
        lines += ["", "![a frame, its true field and the predicted one](field.png)"]
    return lines + [""] + [f"- {n}" for n in res.get("notes", [])]


def _worse_than_no_answer(axes: pd.DataFrame) -> list[str]:
    """Report lines naming each method and set whose RMSE on an axis is, over its whole interval, above WORSE times
    zero velocity's: an answer the user would do better to ignore (empty where there is none)."""
    bad = axes[(axes.method != "bound") & (axes.ratio_lo > WORSE)]
    out = []
    for (method, test_set), g in bad.groupby(["method", "test_set"], sort=False):
        cells = ", ".join(f"{t} {interval_cell(r, lo, hi)}" for t, r, lo, hi in
                          zip(g.target, g.over_zero_velocity, g.ratio_lo, g.ratio_hi))
        out.append(f"- **Worse than no answer:** {method} on {test_set}: {cells} times zero velocity's RMSE. "
                   "Answering \"not moving\" is nearer the truth on these axes.")
    return out + [""] if out else []


def headline(res: dict) -> list[dict]:
    """Headline rows: the motion-field network's rotation and translation on handheld, over zero velocity."""
    rows = [r for r in res["axes"] if r["method"] == "motion_field" and r["test_set"] == "mf_handheld"]
    return [{"experiment": "[exp10](exp10/README.md)", "result": f"motion-field network, handheld, {r['target']} "
             "RMSE / zero velocity", "velnet": r["over_zero_velocity"], "study": None} for r in rows]
