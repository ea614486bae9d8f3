"""Experiment 11 (beyond the study): how far each speed-from-blur estimator is from what the frame holds.

For the blur-alone models of exp6 (coupling 0, exposures 9, 18 and 36 ms at exposure_scale 3) and exp9's camera
model (kitti_camera, coupling 0), the middle frame of each test sequence gets its Cramér–Rao bound on speed from
blur (data_tools.bound: the scene known, the frame's own noise, re-rendered without noise at neighbouring speeds).
Every estimator is scored as RMSE / RMS(CRB) on the same frames: the CNN (seed-pooled), the single-image
ground-blur physics baseline, the blind ML reader (velnet.baselines.ground_grid_blur, frames of 64 px or more), and
the oracle ML that knows the scene (which should sit at 1: the positive control that the bound is computed right and
can be reached). The blind reader also reads the middle frame of every test sequence, where it is judged as a study
baseline (READ_TARGETS: its measured share, relative error and MAE over the mean baseline's).
Intervals resample test sequences (and training seeds for the CNN). The CRB's share of an estimator's mean squared
error is what the frame itself imposes (noise, resolution); the rest comes from not knowing the scene and from the
estimator. The second yardstick is the blind bound (the geometry known, the texture not; data_tools.whittle): the
share of the CNN's excess over the known-scene bound that the blind bound accounts for is the price of not knowing
the texture, (B_blind^2 - B^2) / (MSE - B^2) with B the RMS bound over the same frames.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from data_tools.ground_grid import MIN_HEIGHT_PX

from ..baselines.apply import blind_ml_predictions, ground_blur_predictions
from ..bound import bound_table
from ..controls import control_row
from ..stats import mae_ratio_ci, sequence_bootstrap
from ..tables import interval_cell, md_table, pyplot, savefig, write_csv
from . import kept
from .common import BLUR_BINS_PX, blur_bin_label, middle_frames, oracle_picks, rmse_over_crb, subset
from .context import StudyContext
from .exp6_blur_strength import DOMAINS as LADDER_DOMAINS
from .exp6_blur_strength import MODELS as LADDER_MODELS
from .exp6_blur_strength import rung_domain
from .exp9_camera import CONTROL_DOMAINS

NAME = "exp11"
TITLE = "Experiment 11: the bound on speed from blur"

CAMERA_C0 = "kitti_camera_c0"
# (domain, model tag): exp6's rungs with blur worth bounding, and exp9's blur-alone camera: their domains and
# models, shared (one definition each, where those experiments make them).
SETS = ((rung_domain(1 / 4), f"velocity_{rung_domain(1 / 4)}"), (rung_domain(1 / 2), f"velocity_{rung_domain(1 / 2)}"),
        ("blurred_c0", "velocity_blurred_c0"), (CAMERA_C0, f"velocity_{CAMERA_C0}"))
DOMAINS = {d: LADDER_DOMAINS[d] for d, _ in SETS[:2]} | {CAMERA_C0: CONTROL_DOMAINS[CAMERA_C0]}
MODELS = {t: LADDER_MODELS[t] for _, t in SETS[:2]} | {f"velocity_{CAMERA_C0}": (CAMERA_C0, "speed_mps")}
USES_MODELS = ()
SEEDED_MODELS = tuple(tag for _, tag in SETS)
# The sets a study may leave out (study.skip_domains): the ladder's 9 and 18 ms rungs and the camera; its 36 ms
# end rung (the study's blurred_c0) stays.
SKIPPABLE = (*(d for d, _ in SETS[:2]), CAMERA_C0)
# exp6's ladder seeds: exp11 adds no seeds to the models it shares (where exp4, exp6 or exp9 give them more, those
# count: velnet.study.registry.seeds_of takes the most any experiment asks).
SEEDS_KEY = "ladder_seeds"
RENDERED_DOMAINS = tuple(d for d, _ in SETS)  # the bound re-renders their frames: never an imported dataset
EFFICIENCY_RANGE = (0.8, 1.3)  # the oracle's RMSE / CRB on frames of >= 2 px blur (the positive control)
# The blind reader as a study baseline, on every test sequence's middle frame of the 36 ms rung: it measures frames
# of READ_MIN_BLUR_PX or more, to a relative RMS error of the literature's figure for one blurred image of a known
# geometry, at half the mean baseline's MAE or better.
READ_DOMAIN = "blurred_c0"
READ_MIN_BLUR_PX = 5.0
READ_TARGETS = {"measured": 0.9, "rel_rms": 0.05, "mae_over_mean": 0.5}


def _sets(skip: tuple[str, ...]) -> list[tuple[str, str]]:
    """The (domain, model tag) pairs of SETS a study's skip_domains leaves in."""
    keep = kept(SKIPPABLE, skip, NAME)
    return [(d, t) for d, t in SETS if d in keep or d not in SKIPPABLE]


def planned_work(s, test_sequences) -> dict[str, int]:
    """The bound work `run` does at StudyConfig s, in velnet.study.plan's units: frames bounded (scene known and
    blind), the oracle's noise draws, the blind reader's reads; test_sequences(domain) -> sequences in its test split."""
    work = dict.fromkeys(("bound_frames", "blind_bound_frames", "oracle_draws", "blind_reads"), 0)
    for domain, _ in _sets(s.skip_domains):
        n = test_sequences(domain)
        bounded = min(s.bound_sequences, n)
        work["bound_frames"] += bounded
        work["blind_bound_frames"] += bounded
        work["oracle_draws"] += len(oracle_picks(bounded, s.bound_oracle_frames)) * s.bound_draws
        work["blind_reads"] += n if s.height >= MIN_HEIGHT_PX else 0  # under it the reader refuses at once
    return work


def run(study: StudyContext) -> dict:
    """Per test frame: the bound, the CNN's seed predictions, the physics baseline, the blind reader and the oracle
    (JSON rows); and the blind reader on the middle frame of every test sequence, with the domain's training mean."""
    n_seq, n_oracle, draws = study.bound_scale
    frames, reads, train_mean = [], [], {}
    for domain, tag in _sets(study.skip_domains):
        s, preds = study.predict_seeds(tag, domain)
        every = middle_frames(s, len(s))
        # The blind reader reads every sequence (a study baseline's scale); the bound its first n_seq.
        middle = subset(s, every)
        study.step(f"{domain}: the ground-grid reader on {len(every)} frames")
        blind = blind_ml_predictions(middle, study.camera(domain), study.render_config(domain).tone, study.workers)
        train_mean[domain] = study.train_mean(domain)
        reads += [{"domain": domain, "sequence": int(middle.labels.sequence[k]), "speed_mps": float(middle.targets[k]),
                   "blur_px_max": float(middle.labels.blur_px_max[k]), "blind_ml_mps": float(blind[k, 0]),
                   "blind_crb_mps": float(blind[k, 1])} for k in range(len(every))]
        rows = every[:n_seq]
        sub = subset(middle, np.arange(len(rows)))
        images = list(sub.labels.image)
        oracle = {images[i] for i in oracle_picks(len(images), n_oracle)}
        study.step(f"{domain}: the bounds of {len(images)} frames, the oracle on {len(oracle)}")
        b = bound_table(study.dataset(domain), "test", draws=draws, progress=False, images=images,
                        oracle_images=oracle, workers=study.workers, blind=True)
        phys = ground_blur_predictions(sub, study.camera(domain))
        for k, r in enumerate(rows):
            frames.append({"domain": domain, "model": tag, "exposure_ms": 1000.0 * study.exposure_s(domain),
                           "sequence": int(sub.labels.sequence[k]), "image": images[k],
                           "speed_mps": float(sub.targets[k]), "blur_px_max": float(b.blur_px_max[k]),
                           "crb_mps": float(b.crb_mps[k]), "crb_blind_mps": float(b.crb_blind_mps[k]),
                           "crb_grid_mps": float(b.crb_grid_mps[k]),
                           "cnn_mps": [float(p) for p in preds[:, r]], "physics_mps": float(phys[k]),
                           "blind_ml_mps": float(blind[k, 0]), "ml_rmse_mps": float(b.ml_rmse_mps[k]),
                           "efficiency": float(b.efficiency[k])})
    return {"frames": frames, "n_seeds": int(preds.shape[0]), "blind_reads": reads, "train_mean_mps": train_mean}


ESTIMATORS = (("cnn", "cnn_mps"), ("single_image_ground_blur", "physics_mps"),
              ("single_image_blind_ml", "blind_ml_mps"), ("oracle_ml", "ml_rmse_mps"))
BLIND_ESTIMATORS = ESTIMATORS[:3]  # the oracle knows the scene: the blind bound is not its yardstick


def _table(f: pd.DataFrame, by: str, groups, seed: int) -> pd.DataFrame:
    """RMSE / RMS(CRB) of every estimator per group (a domain, or a blur bin), over the blind bound too, with the
    CRB's share of the CNN's MSE and the texture's price (module doc)."""
    out = []
    for label, sel in groups:
        g = f[sel]
        if g.empty:
            continue
        both = g[np.isfinite(g.crb_mps) & np.isfinite(g.crb_blind_mps)]
        row = {by: label, "n_frames": len(g), "n_sequences": int((g.domain + g.sequence.astype(str)).nunique()),
               "median_blur_px_max": float(g.blur_px_max.median()),
               "rms_crb_rel": _rms_finite((g.crb_mps / g.speed_mps).to_numpy(float)),
               "rms_crb_blind_rel": _rms_finite((g.crb_blind_mps / g.speed_mps).to_numpy(float)),
               "rms_crb_grid_rel": _rms_finite((g.crb_grid_mps / g.speed_mps).to_numpy(float)),
               "blind_over_known_bound": (_rms_finite(both.crb_blind_mps.to_numpy(float))
                                          / _rms_finite(both.crb_mps.to_numpy(float))) if len(both) else math.nan}
        for name, col in ESTIMATORS:
            est, lo, hi, n = rmse_over_crb(g, col, seed)
            row.update({f"{name}_over_crb": est, f"{name}_lo": lo, f"{name}_hi": hi, f"{name}_n": n})
        for name, col in BLIND_ESTIMATORS:
            est, lo, hi, _ = rmse_over_crb(g, col, seed, bound="crb_blind_mps")
            row.update({f"{name}_over_blind": est, f"{name}_blind_lo": lo, f"{name}_blind_hi": hi})
        # The ground-grid reader over its own model's bound at the true speed (1: as good as its model allows).
        est, lo, hi, _ = rmse_over_crb(g, "blind_ml_mps", seed, bound="crb_grid_mps")
        row.update(single_image_blind_ml_over_grid=est, single_image_blind_ml_grid_lo=lo,
                   single_image_blind_ml_grid_hi=hi)
        row["crb_share_of_cnn_mse"] = row["cnn_over_crb"] ** -2 if row["cnn_over_crb"] > 0 else math.nan
        row["texture_share_of_cnn_gap"] = texture_share(rmse_over_crb(both, "cnn_mps", seed)[0],
                                                        row["blind_over_known_bound"])
        out.append(row)
    return pd.DataFrame(out)


def texture_share(cnn_over_crb: float, blind_over_known: float) -> float:
    """The share of an estimator's excess MSE over the known-scene bound that the blind bound accounts for:
    (b^2 - 1) / (r^2 - 1) with r its RMSE and b the blind bound, each over the known bound on the same frames
    (above 1 where it is under the blind bound: the texture's price covers all of its gap; NaN where it has none)."""
    if not (math.isfinite(cnn_over_crb) and math.isfinite(blind_over_known)) or cnn_over_crb <= 1.0:
        return math.nan
    return (blind_over_known ** 2 - 1.0) / (cnn_over_crb ** 2 - 1.0)


def _rms_finite(v: np.ndarray) -> float:
    """The RMS of the finite values of v (NaN, without numpy's empty-slice warning, where none is)."""
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean(v ** 2))) if len(v) else math.nan


def _frames(res: dict) -> pd.DataFrame:
    """The per-frame rows (JSON nulls back to NaN)."""
    f = pd.DataFrame(res["frames"])
    for c in ("crb_mps", "crb_blind_mps", "crb_grid_mps", "physics_mps", "blind_ml_mps", "ml_rmse_mps", "efficiency"):
        # A run from before the blind bound and reader has no such column: NaN, so its tables leave them empty.
        f[c] = pd.to_numeric(f[c], errors="coerce") if c in f else math.nan
    return f


def _tables(res: dict, seed: int = 0) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per domain, per blur bin) tables of RMSE / RMS(CRB)."""
    f = _frames(res)
    per_domain = _table(f, "domain", [(d, f.domain == d) for d in dict.fromkeys(f.domain)], seed)
    bins = [(blur_bin_label(lo, hi), (f.blur_px_max >= lo) & (f.blur_px_max < hi))
            for lo, hi in zip(BLUR_BINS_PX[:-1], BLUR_BINS_PX[1:])]
    return per_domain, _table(f, "blur_bin", bins, seed)


def _oracle_efficiency(f: pd.DataFrame, seed: int) -> tuple[float, float, float, int, int]:
    """(median efficiency, lo, hi, frames, sequences) of the oracle on frames of >= 2 px blur."""
    g = f[f.efficiency.notna() & (f.blur_px_max >= 2.0)] if len(f) else f
    if g.empty:
        return math.nan, math.nan, math.nan, 0, 0
    e = g.efficiency.to_numpy()
    seqs = (g.domain + "/" + g.sequence.astype(str)).to_numpy()
    est, lo, hi = sequence_bootstrap(lambda i: float(np.median(e[i])), seqs, seed=seed)
    return est, lo, hi, len(g), len(set(seqs))


def controls(res: dict) -> list[dict]:
    """The oracle's efficiency within EFFICIENCY_RANGE (the bound is computed right and reachable), and the blind
    reader's READ_TARGETS on READ_DOMAIN where it read any frame."""
    rows = []
    est, lo, hi, _, n_seq = _oracle_efficiency(_frames(res), 0)
    if math.isfinite(est):  # else no frame with 2 px of blur had the oracle: nothing to judge
        lo_t, hi_t = EFFICIENCY_RANGE
        rows += [control_row("oracle ML reaches the bound (>= 2 px blur)", "median ML RMSE / CRB", est, lo, hi, ">=",
                             lo_t, n_seq, 0),
                 control_row("oracle ML reaches the bound (>= 2 px blur)", "median ML RMSE / CRB", est, lo, hi, "<=",
                             hi_t, n_seq, 0)]
    t = blind_reader_table(res)
    t = t[(t.domain == READ_DOMAIN) & (t.n_read > 0)]
    for r in t.itertuples():
        what = f"({r.domain}, every test sequence's middle frame)"
        rows += [control_row(f"blind ML reader measures frames of >= {READ_MIN_BLUR_PX:g} px blur {what}",
                             "share measured", r.measured, r.measured_lo, r.measured_hi, ">=",
                             READ_TARGETS["measured"], r.n_sequences, 0),
                 control_row(f"blind ML reader's relative RMS error at >= {READ_MIN_BLUR_PX:g} px {what}",
                             "RMS (estimate - speed) / speed", r.rel_rms, r.rel_rms_lo, r.rel_rms_hi, "<=",
                             READ_TARGETS["rel_rms"], r.n_sequences, 0),
                 control_row(f"blind ML reader beats the mean baseline {what}", "MAE / mean baseline",
                             r.mae_over_mean, r.mae_over_mean_lo, r.mae_over_mean_hi, "<=",
                             READ_TARGETS["mae_over_mean"], r.n_sequences, 0)]
    return rows


def blind_reader_table(res: dict, seed: int = 0) -> pd.DataFrame:
    """Per domain, the blind reader on the middle frame of every test sequence (one frame a sequence: intervals
    resample frames): its measured share of frames of >= READ_MIN_BLUR_PX, its relative RMS error and median
    |relative error| there, its RMS error over the RMS of its own likelihood's bound there, and its MAE over the
    mean baseline's (the domain's training mean) on every frame it measured. Empty for a run from before it."""
    cols = ["domain", "n_sequences", "n_min_blur", "n_read", "measured", "measured_lo", "measured_hi", "rel_rms",
            "rel_rms_lo", "rel_rms_hi", "median_abs_rel", "rms_over_own_crb", "mae_mps", "mean_mae_mps",
            "mae_over_mean", "mae_over_mean_lo", "mae_over_mean_hi"]
    reads = pd.DataFrame(res.get("blind_reads", []))
    out = [_blind_reader_row(domain, g, float(res["train_mean_mps"][domain]), seed)
           for domain, g in (reads.groupby("domain", sort=False) if len(reads) else ())]
    return pd.DataFrame(out, columns=cols)


def _blind_reader_row(domain: str, g: pd.DataFrame, train_mean_mps: float, seed: int) -> dict:
    """One domain's row of blind_reader_table from its reads g (one a sequence)."""
    y, pred = g.speed_mps.to_numpy(float), g.blind_ml_mps.to_numpy(float)
    crb, seqs = g.blind_crb_mps.to_numpy(float), g.sequence.to_numpy()
    ok, big = np.isfinite(pred), g.blur_px_max.to_numpy(float) >= READ_MIN_BLUR_PX
    both, rel = ok & big, (pred - y) / y
    row = {"domain": domain, "n_sequences": len(g), "n_min_blur": int(big.sum()), "n_read": int(ok.sum())}
    if big.any():
        row.update(zip(("measured", "measured_lo", "measured_hi"),
                       sequence_bootstrap(lambda i: float(ok[i][big[i]].mean()) if big[i].any() else math.nan,
                                          seqs, seed=seed)))
    if both.any():
        row.update(zip(("rel_rms", "rel_rms_lo", "rel_rms_hi"),
                       sequence_bootstrap(lambda i: _rms_finite(rel[i][both[i]]), seqs, seed=seed)))
        row.update(median_abs_rel=float(np.median(np.abs(rel[both]))),
                   rms_over_own_crb=_rms_finite(pred[both] - y[both]) / _rms_finite(crb[both]))
    if ok.any():
        base = np.full(int(ok.sum()), train_mean_mps)
        row.update(mae_mps=float(np.abs(pred[ok] - y[ok]).mean()), mean_mae_mps=float(np.abs(base - y[ok]).mean()))
        row.update(zip(("mae_over_mean", "mae_over_mean_lo", "mae_over_mean_hi"),
                       mae_ratio_ci(y[ok], pred[ok], base, seqs[ok], seed=seed)))
    return row


def report(res: dict, out: Path) -> list[str]:
    """Tables per domain and per blur bin, the figure of error against blur with the bound as a line."""
    per_domain, per_bin = _tables(res)
    f = _frames(res)
    write_csv(out / "per_domain.csv", per_domain)
    write_csv(out / "per_blur_bin.csv", per_bin)
    write_csv(out / "frames.csv", f.assign(cnn_mps=[float(np.mean(p)) for p in f.cnn_mps]))
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5))
    mid = [np.sqrt(max(lo, 0.5) * min(hi, 40.0)) for lo, hi in zip(BLUR_BINS_PX[:-1], BLUR_BINS_PX[1:])]
    labels = [blur_bin_label(lo, hi) for lo, hi in zip(BLUR_BINS_PX[:-1], BLUR_BINS_PX[1:])]
    x = [mid[labels.index(b)] for b in per_bin.blur_bin]
    ax.plot(x, per_bin.rms_crb_rel, "k-", lw=2, label="Cramér–Rao bound, scene known (RMS, relative)")
    ax.plot(x, per_bin.rms_crb_blind_rel, "k--", lw=2, label="blind bound, texture unknown (RMS, relative)")
    for name, _ in ESTIMATORS:
        ax.plot(x, per_bin[f"{name}_over_crb"] * per_bin.rms_crb_rel, "o-", label=name)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("blur_px_max of the frame [px] (bin)")
    ax.set_ylabel("RMS error / speed (bound: RMS CRB / speed)")
    ax.legend(fontsize=8)
    savefig(fig, out / "bound.png")
    est, lo, hi, n, n_seq = _oracle_efficiency(f, 0)
    lines = ["## RMSE over the Cramér–Rao bound, per domain", "",
             "Each estimator's RMSE over the RMS of the frames' bounds, on the same frames (95 % intervals over test "
             "sequences, and training seeds for the CNN; the physics baseline on the frames it measured; every column "
             "in per_domain.csv). The bound holds for unbiased estimators that know the scene: a network that "
             "shrinks towards its training mean can sit below it on frames near that mean.", "",
             md_table(_readable(per_domain, "domain")), "", "## Per blur bin (all domains pooled)", "",
             md_table(_readable(per_bin, "blur_bin")), "", "![error against blur](bound.png)", "",
             "- Oracle ML (scene known) over the bound on frames of >= 2 px blur: median "
             + (f"{interval_cell(est, lo, hi)} ({n} frames of {n_seq} sequences)" if n else
                "– (no frame of >= 2 px blur was read by the oracle)")
             + f", target {EFFICIENCY_RANGE[0]}-{EFFICIENCY_RANGE[1]}.", "",
             "## Over the blind bound: the texture unknown", "",
             "The same errors over the RMS of the frames' blind bounds (`velnet bound --blind`: the ground's geometry "
             "known, its texture a power-law Gaussian field with its amplitude and slope unknown; data_tools.whittle). "
             "`blind / known` is the ratio of the two bounds on the frames where both are finite; `texture's share of "
             "the CNN's gap` is (B_blind^2 - B^2) / (MSE - B^2), the part of the CNN's excess mean squared error over "
             "the known-scene bound that not knowing the texture accounts for (above 1: the CNN is under the blind "
             "bound, which holds for unbiased readers of that model only). `rms_crb_grid_rel` is the bound of the "
             "ground-grid reader's own model (data_tools.ground_grid: the near ground alone, at the true speed, its "
             "nuisance fitted on the frame; frames of 64 px or more), and `single_image_blind_ml / grid` that "
             "reader's RMSE over it (1: as good as its model allows).", "",
             md_table(_blind_readable(per_domain, "domain")), "", md_table(_blind_readable(per_bin, "blur_bin"))]
    lines += _blind_reader_lines(res, out)
    lines += _worse_than_the_mean(f)
    above = per_domain[per_domain.cnn_over_crb >= 1]
    if len(above):
        share = above.crb_share_of_cnn_mse
        lines.append(f"- Where the CNN is above the bound ({', '.join(above.domain)}), the frame itself (noise, "
                     f"resolution) accounts for {100 * share.min():.2g}-{100 * share.max():.2g} % of its mean squared "
                     "error; the rest is not knowing the scene (depth, texture) and what the network does not learn.")
    return lines


def _blind_reader_lines(res: dict, out: Path) -> list[str]:
    """The report's section on the blind reader as a study baseline (blind_reader_table), its CSV written."""
    t = blind_reader_table(res)
    write_csv(out / "blind_reader.csv", t)
    lines = ["", "## The blind ML reader on every test sequence", "",
             "`single_image_blind_ml` is the ground-grid reader (`velnet blur-speed --method whittle`; "
             "velnet.baselines.ground_grid_blur): the near ground resampled on a grid in metres, one Whittle "
             "likelihood of its periodogram maximised over the speed, the texture's power law and the noise. It reads "
             "frames of 64 px high or more (designed at 128 px; a smaller frame's grid covers the same ground, "
             "coarser). Here it reads the middle frame of every test sequence (one frame a sequence; the tables "
             "above, its first sequences). `measured`: its share of the "
             f"frames of >= {READ_MIN_BLUR_PX:g} px blur it read (the rest: the likelihood's maximum at the search's "
             "top, too much blur to read, or at its floor, no blur seen); `rel_rms`, `median_abs_rel`: its "
             "relative error on those frames; `rms_over_own_crb`: its RMS error over the RMS of its likelihood's "
             "Cramér–Rao bound at its reads (1: as good as its model allows); "
             "`mae_over_mean`: its MAE over the mean baseline's (the domain's training mean) on every frame it read. "
             f"Targets on {READ_DOMAIN}: measured >= {READ_TARGETS['measured']:g}, relative RMS error <= "
             f"{READ_TARGETS['rel_rms']:g}, MAE / mean baseline <= {READ_TARGETS['mae_over_mean']:g} "
             "(reports/controls.csv).", ""]
    if t.empty or not t.n_read.sum():
        size = "no frames" if t.empty else f"{int(t.n_sequences.sum())} frames"
        return lines + [f"- The blind ML reader read none of {size}: it reads frames of 64 px high or more "
                        "(these are smaller), and none whose likelihood peaks at the search's top or floor."]
    view = t[["domain", "n_sequences", "n_min_blur"]].copy()
    view["measured"] = list(map(interval_cell, t.measured, t.measured_lo, t.measured_hi))
    view["rel_rms"] = list(map(interval_cell, t.rel_rms, t.rel_rms_lo, t.rel_rms_hi))
    view["median_abs_rel"] = t.median_abs_rel
    view["rms_over_own_crb"] = t.rms_over_own_crb
    view["MAE m/s"], view["mean baseline MAE m/s"] = t.mae_mps, t.mean_mae_mps
    view["mae_over_mean"] = list(map(interval_cell, t.mae_over_mean, t.mae_over_mean_lo, t.mae_over_mean_hi))
    return lines + [md_table(view)]


def _readable(t: pd.DataFrame, key: str) -> pd.DataFrame:
    """The table's ratios as 'value (lo-hi)' cells: one column an estimator."""
    out = t[[key, "n_frames", "n_sequences", "median_blur_px_max", "rms_crb_rel"]].copy()
    for name, _ in ESTIMATORS:
        out[f"{name} / CRB"] = list(map(interval_cell, t[f"{name}_over_crb"], t[f"{name}_lo"], t[f"{name}_hi"]))
    out["CRB share of CNN MSE"] = t.crb_share_of_cnn_mse
    return out


def _worse_than_the_mean(f: pd.DataFrame) -> list[str]:
    """Report lines naming each reader whose MAE on the frames it measured is over the MAE of answering the domain's
    mean test speed on those frames (a mean baseline a little better than the training mean's): no reading."""
    out = []
    for (name, col), (domain, g) in ((e, dg) for e in ESTIMATORS[:3] for dg in f.groupby("domain", sort=False)):
        pred = np.array([np.mean(p) for p in g[col]]) if col == "cnn_mps" else g[col].to_numpy(float)
        ok = np.isfinite(pred)
        if not ok.any():
            continue
        y = g.speed_mps.to_numpy(float)
        mae, mean_mae = np.abs(pred[ok] - y[ok]).mean(), np.abs(y.mean() - y[ok]).mean()
        if mae > mean_mae:
            out.append(f"- **Worse than no answer:** {name} on {domain}, MAE {mae:.2f} m/s on the {int(ok.sum())} "
                       f"frames it measured against {mean_mae:.2f} for the test frames' mean speed: its ratios above "
                       "measure a reader that does not read these frames, not what the frames allow.")
    return out


def _blind_readable(t: pd.DataFrame, key: str) -> pd.DataFrame:
    """The ratios over the blind bound as 'value (lo-hi)' cells, the two bounds' ratio and the texture's share."""
    out = t[[key, "n_frames", "rms_crb_blind_rel", "blind_over_known_bound"]].copy()
    out = out.rename(columns={"blind_over_known_bound": "blind / known"})
    for name, _ in BLIND_ESTIMATORS:
        out[f"{name} / blind"] = list(map(interval_cell, t[f"{name}_over_blind"], t[f"{name}_blind_lo"],
                                          t[f"{name}_blind_hi"]))
    out["texture's share of the CNN's gap"] = t.texture_share_of_cnn_gap
    out["rms_crb_grid_rel"] = t.rms_crb_grid_rel
    out["single_image_blind_ml / grid"] = list(map(interval_cell, t.single_image_blind_ml_over_grid,
                                                   t.single_image_blind_ml_grid_lo, t.single_image_blind_ml_grid_hi))
    return out


def headline(res: dict) -> list[dict]:
    """Headline rows for reports/README.md: the CNN's RMSE over the bound per domain."""
    per_domain, _ = _tables(res)
    return [{"experiment": "[exp11](exp11/README.md)", "result": f"CNN RMSE / Cramér–Rao bound, {r.domain}",
             "velnet": r.cnn_over_crb, "study": None} for r in per_domain.itertuples()]
