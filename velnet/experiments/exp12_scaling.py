"""Experiment 12 (beyond the study): how close more data brings the learned reader to the frame's Cramér–Rao bound.

At exp6's middle rung (blurred_c0 at half the blurred exposure: 18 ms at exposure_scale 3, coupling 0, so context
carries nothing) the plain VGG16 is trained on 0.5x to 8x the study's training sequences and every model is scored
on the rung's own test split, against the bound of the same frames (velnet.bound, as exp11): RMSE / RMS(CRB), with
95 % intervals over test sequences and training seeds. A model's epochs scale as (size)^-1/2, so its optimizer
steps grow as the square root of its training set (train.epochs_scale): every point gets more steps than a smaller
one, and none sees its data fewer than a few times. The law RMSE / CRB = c + a N^-alpha is fitted to the plain
points (c the floor), with intervals from the same bootstrap. Interventions beside the plain model at the largest
size: the early blocks dilated (a long streak seen whole before it is pooled away: model.dilation), and a depth
oracle at 1x and the largest size (the frame's true depth map as a fourth input, model.depth_input: where it
falls toward 1 the floor is not knowing the geometry; where not, it is reading the blur itself). Controls: the
oracle ML reaching the bound (positive) and the sharp twin (coupling 0, no blur) trained on the largest set staying
at the mean (negative).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from ..bound import bound_table
from ..controls import NO_SKILL_RATIO, control_row, ratio_control
from ..errors import VelnetError
from ..scoring import score
from ..stats import hierarchical_bootstrap
from ..tables import interval_cell, md_table, pyplot, savefig, write_csv
from .common import BLUR_BINS_PX, blur_bin_label, middle_frames, oracle_picks, rmse_over_crb, subset
from .context import StudyContext
from .exp6_blur_strength import DOMAINS as LADDER_DOMAINS
from .exp6_blur_strength import rung_domain

NAME = "exp12"
TITLE = "Experiment 12: the learned reader against the bound, as training data grows"

RUNG = rung_domain(1 / 2)  # 18 ms: the middle rung, where the bound is well resolved
SHARP = "sharp_c0"  # its no-blur twin (the same scenes and poses, exposure 0)
SCALES = (0.5, 1.0, 2.0, 4.0, 8.0)  # training sequences as multiples of the study's
LARGEST = SCALES[-1]
CLAIM_SCALES = (1.0, LARGEST)  # the points a claim rests on: study.seeds seeds; the others study.ladder_seeds
DILATION = 4
TARGETS = ((5.0, 3.0), (20.0, 5.0))  # (blur_px_max at least, RMSE / CRB at most) of the plain model at LARGEST


def _domain(base: str, scale: float) -> str:
    """Training domain of a size: the base's own at 1x, else one rendered at `scale` x its training sequences."""
    return base if scale == 1.0 else f"{base}_n{round(scale * 100):03d}"


def _tag(variant: str, scale: float, base: str = RUNG) -> str:
    """Model tag of a variant at a size."""
    suffix = "" if variant == "plain" else f"_{variant}"
    return f"velocity_{_domain(base, scale)}{suffix}"


def _over(scale: float, **model) -> dict:
    """A model's overrides: its epochs scaled as scale^-1/2 (none at 1x, so the 1x model is exp6's), model keys."""
    return {**({} if scale == 1.0 else {"train.epochs_scale": scale ** -0.5}), **model}


# The depth oracle's sets: the rung rendered with its motion labels (the frames the same, their true depth beside).
RUNG_ML = f"{RUNG}_ml"
DEPTH_SCALES = (1.0, LARGEST)
# (variant, scale, tag, the model's training domain, its test domain): every test domain holds RUNG's test frames.
POINTS = (*(("plain", f, _tag("plain", f), _domain(RUNG, f), RUNG) for f in SCALES),
          ("dilated", LARGEST, _tag("dilated", LARGEST), _domain(RUNG, LARGEST), RUNG),
          *(("depth_oracle", f, _tag("depth_oracle", f), _domain(RUNG_ML, f), RUNG_ML) for f in DEPTH_SCALES))
SHARP_TAG = _tag("plain", LARGEST, SHARP)

DOMAINS = {RUNG: LADDER_DOMAINS[RUNG], SHARP: ("sharp", {"context_coupling": 0.0}),
           **{_domain(RUNG, f): ("blurred", {"context_coupling": 0.0, "exposure_s": LADDER_DOMAINS[RUNG][1]["exposure_s"],
                                             "train_scale": f}) for f in SCALES if f != 1.0},
           **{_domain(RUNG_ML, f): ("blurred", {"context_coupling": 0.0, "motion_labels": True,
                                                "exposure_s": LADDER_DOMAINS[RUNG][1]["exposure_s"],
                                                **({} if f == 1.0 else {"train_scale": f})}) for f in DEPTH_SCALES},
           _domain(SHARP, LARGEST): ("sharp", {"context_coupling": 0.0, "train_scale": LARGEST})}
MODELS = {**{_tag("plain", f): (_domain(RUNG, f), "speed_mps", _over(f)) for f in SCALES},
          _tag("dilated", LARGEST): (_domain(RUNG, LARGEST), "speed_mps", _over(LARGEST, dilation=DILATION)),
          **{_tag("depth_oracle", f): (_domain(RUNG_ML, f), "speed_mps", _over(f, depth_input=True))
             for f in DEPTH_SCALES},
          SHARP_TAG: (_domain(SHARP, LARGEST), "speed_mps", _over(LARGEST))}
USES_MODELS = ()
SEEDED_MODELS = (*(p[2] for p in POINTS), SHARP_TAG)
# study.seeds where a claim rests (the plain model at 1x and the largest size, the depth oracle at 1x, the sharp
# twin); study.ladder_seeds where a point shapes a curve or an intervention is a first look.
SEEDS_KEYS = {**{t: ("seeds" if f in CLAIM_SCALES else "ladder_seeds") for v, f, t, *_ in POINTS if v == "plain"},
              _tag("dilated", LARGEST): "ladder_seeds", _tag("depth_oracle", 1.0): "seeds",
              _tag("depth_oracle", LARGEST): "ladder_seeds", SHARP_TAG: "seeds"}
N_BOOT_FIT = 200
RENDERED_DOMAINS = (RUNG,)  # the bound re-renders its test frames: never an imported dataset


def planned_work(s, test_sequences) -> dict[str, int]:
    """The bound work `run` does at StudyConfig s, in velnet.study.plan's units: the rung's bounded frames and the
    oracle's noise draws; test_sequences(domain) -> sequences in its test split."""
    bounded = min(s.bound_sequences, test_sequences(RUNG))
    return {"bound_frames": bounded, "oracle_draws": len(oracle_picks(bounded, s.bound_oracle_frames)) * s.bound_draws}


def run(study: StudyContext) -> dict:
    """Per bounded test frame of the rung: its bound and the oracle; per point: every seed's predictions, its cost."""
    n_seq, n_oracle, draws = study.bound_scale
    s = study.split(RUNG, "test")
    rows = middle_frames(s, n_seq)
    sub = subset(s, rows)
    images = list(sub.labels.image)
    picks = oracle_picks(len(images), n_oracle)
    study.step(f"{RUNG}: the bound of {len(images)} frames, the oracle on {len(picks)}")
    b = bound_table(study.dataset(RUNG), "test", draws=draws, progress=False, images=images,
                    oracle_images={images[i] for i in picks}, workers=study.workers)
    frames = [{"image": images[k], "sequence": int(sub.labels.sequence[k]), "speed_mps": float(sub.targets[k]),
               "blur_px_max": float(b.blur_px_max[k]), "crb_mps": float(b.crb_mps[k]),
               "ml_rmse_mps": float(b.ml_rmse_mps[k]), "efficiency": float(b.efficiency[k])} for k in range(len(rows))]
    points = []
    for variant, scale, tag, domain, test_domain in POINTS:
        ts, preds = study.predict_seeds(tag, test_domain)
        if test_domain != RUNG:  # the same frames (checked), found by their image names
            at = {name: k for k, name in enumerate(ts.labels.image)}
            if any(i not in at for i in images):
                raise VelnetError(f"exp12: {test_domain}'s test split lacks frames of {RUNG}'s")
            same = bool(torch.equal(ts.images[[at[i] for i in images], :3], sub.images))
            if not same:
                raise VelnetError(f"exp12: {test_domain}'s test frames differ from {RUNG}'s: not the same frames")
            preds = preds[:, [at[i] for i in images]]
            pick = slice(None)
        else:
            pick = rows
        hist = [study.run_history(tag, k) for k in range(preds.shape[0])]
        model = study.model(tag)
        points.append({"variant": variant, "scale": scale, "tag": tag,
                       "n_train_sequences": int(study.split(domain, "train").labels.sequence.nunique()),
                       "n_params": int(sum(p.numel() for p in model.parameters())), "width": float(model.cfg.width),
                       "epochs": int(len(hist[0])),
                       "best_epoch_is_last": float(np.mean([h.val_mae_mps.idxmin() == len(h) - 1 for h in hist])),
                       "train_cpu_s": float(np.mean([h.epoch_cpu_s.sum() if "epoch_cpu_s" in h else math.nan
                                                     for h in hist])),
                       "cnn_mps": [[float(v) for v in p[pick]] for p in preds]})
    st, sharp_preds = study.predict_seeds(SHARP_TAG, SHARP)
    m = score(st.targets.numpy(), sharp_preds, study.train_mean(SHARP), st.labels.sequence.to_numpy(), seed=study.seed)
    sharp = {**{k: m[k] for k in ("mae_over_baseline", "ratio_lo", "ratio_hi", "n_seeds")},
             "ratio_seed_sd": m.get("ratio_seed_sd", math.nan),
             "n_test_sequences": int(st.labels.sequence.nunique())}
    return {"frames": frames, "points": points, "sharp": sharp, "train_mean_mps": study.train_mean(RUNG),
            "size_px": int(s.images.shape[-1]), "n_test_sequences": int(sub.labels.sequence.nunique())}


def _frames(res: dict, point: dict) -> pd.DataFrame:
    """The bounded frames with one point's seed predictions (exp11's columns, so its ratio applies)."""
    f = pd.DataFrame(res["frames"])
    for c in ("crb_mps", "ml_rmse_mps", "efficiency"):
        f[c] = pd.to_numeric(f[c], errors="coerce")
    f["domain"] = RUNG
    f["cnn_mps"] = [list(v) for v in np.asarray(point["cnn_mps"], float).T]
    return f


def _ratio_row(f: pd.DataFrame, point: dict, seed: int, train_mean: float) -> dict:
    """RMSE / CRB with its interval, and MAE / mean baseline, of a point on frames f."""
    est, lo, hi, n = rmse_over_crb(f, "cnn_mps", seed)
    preds = np.stack([np.asarray(p, float) for p in f.cnn_mps], axis=1)
    y = f.speed_mps.to_numpy()
    m = score(y, preds, train_mean, f.sequence.to_numpy(), seed=seed) if len(f) > 1 else {"mae_over_baseline": math.nan}
    return {"rmse_mps": float(np.sqrt(np.mean((preds - y[None]) ** 2))), "rmse_over_crb": est, "lo": lo, "hi": hi,
            "mae_over_baseline": m["mae_over_baseline"], "n_seeds": int(preds.shape[0]),
            "n_test_sequences": int(f.sequence.nunique()), "n_frames": n}


def _tables(res: dict, seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(scaling, scaling per blur bin): one row a point (and bin), every ratio against the same frames' bound."""
    rows, bins = [], []
    for p in res["points"]:
        f = _frames(res, p)
        head = {"variant": p["variant"], "size_px": res["size_px"], "width": p["width"],
                "n_train_sequences": p["n_train_sequences"], "n_params": p["n_params"], "train_cpu_s": p["train_cpu_s"]}
        rows.append({**head, **_ratio_row(f, p, seed, res["train_mean_mps"]), "epochs": p["epochs"],
                     "best_epoch_is_last": p["best_epoch_is_last"]})
        for lo, hi in zip(BLUR_BINS_PX[:-1], BLUR_BINS_PX[1:]):
            g = f[(f.blur_px_max >= lo) & (f.blur_px_max < hi)]
            if len(g):
                bins.append({**head, "blur_bin": blur_bin_label(lo, hi),
                             **_ratio_row(g.reset_index(drop=True), p, seed, res["train_mean_mps"])})
        for lo, _ in TARGETS:  # the targets' own frame sets: every frame of at least lo px
            g = f[f.blur_px_max >= lo]
            if len(g):
                bins.append({**head, "blur_bin": f"all >= {lo:g} px",
                             **_ratio_row(g.reset_index(drop=True), p, seed, res["train_mean_mps"])})
    return pd.DataFrame(rows), pd.DataFrame(bins)


def _fit_law(n: np.ndarray, r: np.ndarray) -> tuple[float, float, float]:
    """(c, a, alpha) of r = c + a n^-alpha, least squares on r with c, a >= 0 (alpha on a grid, c and a exact)."""
    best = (math.inf, math.nan, math.nan, math.nan)
    for alpha in np.linspace(0.02, 3.0, 150):
        x = n ** -alpha
        A = np.stack([np.ones_like(x), x], axis=1)
        coef = np.linalg.lstsq(A, r, rcond=None)[0]
        if coef[0] < 0:  # the floor at 0: fit a alone
            coef = np.array([0.0, max(0.0, float(x @ r / (x @ x)))])
        elif coef[1] < 0:  # no fall with data: a flat line
            coef = np.array([float(r.mean()), 0.0])
        sse = float(((A @ coef - r) ** 2).sum())
        if sse < best[0]:
            best = (sse, float(coef[0]), float(coef[1]), float(alpha))
    return best[1:]


def fit_law(res: dict, seed: int = 0, n_boot: int = N_BOOT_FIT) -> dict:
    """The law fitted to the plain points, with percentile intervals on c and alpha over resampled test sequences and
    seeds (each replicate draws the sequences once for every point: they share the test frames), and the training
    sequences at which the fit reaches 2x the bound (inf where the floor c is at 2 or above)."""
    plain = sorted((p for p in res["points"] if p["variant"] == "plain"), key=lambda p: p["n_train_sequences"])
    if len(plain) < 3:
        return {}
    f = pd.DataFrame(res["frames"])
    crb2 = pd.to_numeric(f.crb_mps, errors="coerce").to_numpy() ** 2
    ok = np.isfinite(crb2)
    y = f.speed_mps.to_numpy()[ok]
    err2 = [(np.asarray(p["cnn_mps"], float)[:, ok] - y[None]) ** 2 for p in plain]  # (seeds, N) a point
    crb2, seqs = crb2[ok], f.sequence.to_numpy()[ok]
    n = np.array([p["n_train_sequences"] for p in plain], float)

    def ratios(frames: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        out = []
        for e in err2:
            s = np.arange(len(e)) if rng is None else rng.integers(0, len(e), len(e))
            out.append(math.sqrt(e[np.ix_(s, frames)].mean() / crb2[frames].mean()))
        return np.array(out)

    c, a, alpha = _fit_law(n, ratios(np.arange(len(y)), None))
    ids, inv = np.unique(seqs, return_inverse=True)
    members = [np.nonzero(inv == k)[0] for k in range(len(ids))]
    rng = np.random.default_rng(seed)
    boots = []
    for _ in range(n_boot):
        frames = np.concatenate([members[k] for k in rng.integers(0, len(ids), len(ids))])
        boots.append(_fit_law(n, ratios(frames, rng)))
    boots = np.array(boots)

    def reach(c_, a_, al_):
        return (a_ / (2.0 - c_)) ** (1.0 / al_) if c_ < 2.0 and a_ > 0 else math.inf

    q = lambda v: (float(np.percentile(v, 2.5)), float(np.percentile(v, 97.5)))  # noqa: E731
    reaches = np.sort([reach(*b) for b in boots])  # inf where a replicate's floor is at 2 or above
    r_lo, r_hi = reaches[int(0.025 * (len(reaches) - 1))], reaches[int(np.ceil(0.975 * (len(reaches) - 1)))]
    return {"c": c, "c_lo": q(boots[:, 0])[0], "c_hi": q(boots[:, 0])[1], "a": a, "alpha": alpha,
            "alpha_lo": q(boots[:, 2])[0], "alpha_hi": q(boots[:, 2])[1], "n_at_2x": reach(c, a, alpha),
            "n_at_2x_lo": float(r_lo), "n_at_2x_hi": float(r_hi), "n_points": len(plain),
            "n_boot": n_boot, "size_px": res["size_px"], "width": plain[0]["width"]}


def _oracle(res: dict, seed: int) -> tuple[float, float, float, int]:
    """(median oracle efficiency, lo, hi, sequences) on frames of >= 2 px blur (the bound computed right, reachable)."""
    f = pd.DataFrame(res["frames"])
    f["efficiency"] = pd.to_numeric(f.efficiency, errors="coerce")
    g = f[f.efficiency.notna() & (f.blur_px_max >= 2.0)]
    if g.empty:
        return math.nan, math.nan, math.nan, 0
    e, seqs = g.efficiency.to_numpy(), g.sequence.to_numpy()
    est, lo, hi = hierarchical_bootstrap(lambda _s, i: float(np.median(e[i])), 1, seqs, seed=seed)
    return est, lo, hi, int(len(set(seqs)))


def controls(res: dict) -> list[dict]:
    """The sharp twin at the largest size stays at the mean (negative); the oracle reaches the bound (positive)."""
    sh = res["sharp"]
    out = [ratio_control(f"sharp twin ({SHARP}) at {LARGEST:g}x training sequences stays at the mean",
                         {"mae_over_baseline": sh["mae_over_baseline"], "ratio_lo": sh["ratio_lo"],
                          "ratio_hi": sh["ratio_hi"], "n_seeds": sh["n_seeds"], "ratio_seed_sd": sh["ratio_seed_sd"]},
                         ">=", NO_SKILL_RATIO, sh["n_test_sequences"])]
    est, lo, hi, n_seq = _oracle(res, 0)
    if math.isfinite(est):
        out.append(control_row("oracle ML reaches the bound (>= 2 px blur)", "median ML RMSE / CRB", est, lo, hi,
                               "<=", 1.3, n_seq, 0))
    return out


def report(res: dict, out: Path) -> list[str]:
    """scaling.csv, scaling_per_bin.csv, law.csv and the figure; the targets met or missed, in generated lines."""
    table, per_bin = _tables(res)
    law = fit_law(res)
    write_csv(out / "scaling.csv", table.reindex(columns=[
        "variant", "size_px", "width", "n_train_sequences", "n_params", "train_cpu_s", "rmse_mps", "rmse_over_crb",
        "lo", "hi", "mae_over_baseline", "n_seeds", "n_test_sequences", "epochs", "best_epoch_is_last"]))
    write_csv(out / "scaling_per_bin.csv", per_bin.reindex(columns=[
        "variant", "size_px", "width", "n_train_sequences", "blur_bin", "rmse_over_crb", "lo", "hi",
        "mae_over_baseline", "n_seeds", "n_test_sequences", "n_frames"]))
    write_csv(out / "law.csv", pd.DataFrame([law]))
    oracle, o_lo, o_hi, o_n = _oracle(res, 0)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    plain = table[table.variant == "plain"].sort_values("n_train_sequences")
    ax.errorbar(plain.n_train_sequences, plain.rmse_over_crb, capsize=3, fmt="o", label="VGG16 (plain)",
                yerr=[plain.rmse_over_crb - plain.lo, plain.hi - plain.rmse_over_crb])
    for v, mk in (("dilated", "s"), ("depth_oracle", "D")):
        t = table[table.variant == v]
        if len(t):
            ax.errorbar(t.n_train_sequences * 1.05, t.rmse_over_crb, yerr=[t.rmse_over_crb - t.lo, t.hi - t.rmse_over_crb],
                        fmt=mk, capsize=3, label=v)
    if law:
        n = np.geomspace(plain.n_train_sequences.min() / 2, plain.n_train_sequences.max() * 8, 100)
        ax.plot(n, law["c"] + law["a"] * n ** -law["alpha"], "C0--",
                label=f"fit c + a N^-α: c {law['c']:.1f}, α {law['alpha']:.2f}")
    ax.axhline(1.0, color="k", lw=1.5, label="Cramér–Rao bound")
    if math.isfinite(oracle):
        ax.axhline(oracle, color="C2", ls=":", label=f"oracle ML (scene known): {oracle:.2f}")
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel("training sequences N")
    ax.set_ylabel("test RMSE / RMS(CRB), same frames (95 % CI)")
    ax.set_title(f"{RUNG} at {res['size_px']} px: the learned reader against the bound")
    ax.legend(fontsize=7)
    savefig(fig, out / "scaling.png")
    show = table.copy()
    show["RMSE / CRB"] = list(map(interval_cell, table.rmse_over_crb, table.lo, table.hi))
    lines = ["## RMSE over the Cramér–Rao bound against training data", "",
             f"Every model is scored on the middle frame of {res['n_test_sequences']} test sequences of {RUNG} "
             f"({res['size_px']} px), against the bound of those frames (95 % intervals over test sequences and "
             "training seeds; epochs scale as N^-1/2 of the 1x size's, so steps grow as sqrt(N); "
             "`best_epoch_is_last` is the share of seeds whose best validation epoch was the last: near 1, more "
             "steps might still help). Machine-readable: [scaling.csv](scaling.csv), "
             "[scaling_per_bin.csv](scaling_per_bin.csv), [law.csv](law.csv).", "",
             md_table(show[["variant", "width", "n_train_sequences", "n_params", "train_cpu_s", "RMSE / CRB",
                            "mae_over_baseline", "n_seeds", "n_test_sequences", "epochs", "best_epoch_is_last"]]), "",
             "![scaling](scaling.png)", ""]
    if law:
        hi = law["n_at_2x_hi"]
        hi = f"{hi:.3g}" if math.isfinite(hi) else "never: the floor's interval reaches 2"
        reach = ("the floor c lies at or above 2 (no data scale reaches 2x)" if not math.isfinite(law["n_at_2x"])
                 else f"2x the bound at N = {law['n_at_2x']:.3g} training sequences (CI {law['n_at_2x_lo']:.3g} to "
                      f"{hi})")
        lines.append(f"- The law on the {law['n_points']} plain points: RMSE / CRB = {law['c']:.2f} "
                     f"(CI {law['c_lo']:.2f}-{law['c_hi']:.2f}) + {law['a']:.3g} N^-{law['alpha']:.2f} "
                     f"(α CI {law['alpha_lo']:.2f}-{law['alpha_hi']:.2f}; {law['n_boot']} bootstrap fits); {reach}.")
    big = per_bin[(per_bin.variant == "plain") & (per_bin.n_train_sequences == plain.n_train_sequences.max())]
    for lo_px, target in TARGETS:
        r = big[big.blur_bin == f"all >= {lo_px:g} px"]
        if r.empty:
            lines.append(f"- Target RMSE / CRB <= {target:g} over frames of >= {lo_px:g} px: no such frame.")
            continue
        r = r.iloc[0]
        verdict = "met" if r.hi <= target else "missed" if r.lo > target else "not established (interval straddles it)"
        lines.append(f"- Target: the plain VGG16 at N = {r.n_train_sequences} at most {target:g}x the bound over "
                     f"frames of >= {lo_px:g} px: {interval_cell(r.rmse_over_crb, r.lo, r.hi)} on {r.n_frames} frames, "
                     f"{r.n_seeds} seeds: **{verdict}**.")
    for v in ("dilated", "depth_oracle"):  # each intervention against the plain model at the same N
        for lo_px, _ in TARGETS:
            a = per_bin[(per_bin.variant == v) & (per_bin.blur_bin == f"all >= {lo_px:g} px")]
            for r in a.itertuples():
                b = per_bin[(per_bin.variant == "plain") & (per_bin.n_train_sequences == r.n_train_sequences)
                            & (per_bin.blur_bin == r.blur_bin)]
                if len(b):
                    b = b.iloc[0]
                    lines.append(f"- {v} against plain at N = {r.n_train_sequences}, frames of >= {lo_px:g} px: "
                                 f"{interval_cell(r.rmse_over_crb, r.lo, r.hi)} against "
                                 f"{interval_cell(b.rmse_over_crb, b.lo, b.hi)}.")
    if math.isfinite(oracle):
        lines.append(f"- Oracle ML (scene known) over the bound, frames of >= 2 px: median {oracle:.2f} "
                     f"(CI {o_lo:.2f}-{o_hi:.2f}, {o_n} sequences).")
    return lines


def headline(res: dict) -> list[dict]:
    """Headline rows: the plain model's RMSE / CRB at each size, and the fitted floor."""
    table, _ = _tables(res)
    rows = [{"experiment": "[exp12](exp12/README.md)",
             "result": f"{r.variant} VGG16, {r.n_train_sequences} training sequences, RMSE / Cramér–Rao bound",
             "velnet": r.rmse_over_crb, "study": None} for r in table.itertuples()]
    law = fit_law(res, n_boot=20)
    if law:
        rows.append({"experiment": "[exp12](exp12/README.md)", "result": "fitted floor c of RMSE / bound",
                     "velnet": law["c"], "study": None})
    return rows
