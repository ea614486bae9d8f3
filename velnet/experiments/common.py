"""What several experiments share: the bounded test frames and an estimator's RMSE over their Cramér–Rao bound."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from ..data import Split
from ..stats import hierarchical_bootstrap
from ..tables import pyplot, savefig

BLUR_BINS_PX = (0.0, 2.0, 5.0, 10.0, 20.0, 1e9)  # exp11's and exp12's bins of a frame's blur_px_max


def blur_bin_label(lo: float, hi: float) -> str:
    """The name of a blur bin [lo, hi) px ('>= lo px' for the open last one)."""
    return f"{lo:g}-{hi:g} px" if hi < 1e8 else f">= {lo:g} px"


def oracle_picks(n_frames: int, n_oracle: int) -> np.ndarray:
    """Indices of the n_oracle of n_frames bounded frames the ML oracle reads, spread evenly over them (a stride
    would round 90 of 200 down to 67); distinct, min(n_oracle, n_frames) of them."""
    if not (n_oracle and n_frames):
        return np.zeros(0, int)
    return np.linspace(0, n_frames - 1, min(n_oracle, n_frames)).round().astype(int)


def middle_frames(s: Split, n_sequences: int) -> np.ndarray:
    """Row indices of the middle frame of each of the first n_sequences test sequences (sorted by sequence)."""
    lab = s.labels
    rows = []
    for seq in sorted(lab.sequence.unique())[:n_sequences]:
        idx = np.nonzero(lab.sequence.to_numpy() == seq)[0]
        rows.append(idx[np.argsort(lab.frame.to_numpy()[idx])][len(idx) // 2])
    return np.asarray(rows, dtype=int)


def subset(s: Split, rows: np.ndarray) -> Split:
    """The split's frames `rows`."""
    return Split(s.images[rows], s.targets[rows], s.labels.iloc[rows].reset_index(drop=True),
                 None if s.exposure_s is None else s.exposure_s[rows])


def rmse_over_crb(f: pd.DataFrame, column: str, seed: int, bound: str = "crb_mps") -> tuple[float, float, float, int]:
    """(RMSE / RMS(bound), lo, hi, n frames) of one estimator on frames f (its measured frames with a finite bound;
    seeds pooled); bound: the column of the frames' bound (m/s), the known-scene CRB unless named.

    f has speed_mps, crb_mps, domain, sequence and the estimator's column: 'cnn_mps' (a list of seed predictions a
    frame), 'ml_rmse_mps' (the oracle's RMSE a frame) or point predictions (NaN where it measured nothing).
    The CNN's interval resamples its seeds with the sequences where every frame has the same seeds (one domain);
    pooled over domains of different seed counts, each frame's seed-mean squared error is resampled by sequence.
    """
    if column == "cnn_mps":
        per_frame = [np.asarray(p, float) for p in f.cnn_mps]
        y = f.speed_mps.to_numpy()
        if len({len(p) for p in per_frame}) == 1:
            err2 = (np.stack(per_frame) - y[:, None]) ** 2  # (N, seeds): seeds resampled with the sequences
        else:  # domains with different seed counts pooled (a blur bin): each frame's seed-mean squared error
            err2 = np.array([[np.mean((p - t) ** 2)] for p, t in zip(per_frame, y)])
        ok = np.ones(len(f), bool)
    elif column == "ml_rmse_mps":
        ok = f.ml_rmse_mps.notna().to_numpy()
        err2 = (f.ml_rmse_mps.to_numpy() ** 2)[:, None]
    else:
        ok = f[column].notna().to_numpy()
        err2 = ((f[column].to_numpy() - f.speed_mps.to_numpy()) ** 2)[:, None]
    crb2 = f[bound].to_numpy(float) ** 2
    ok = ok.copy() & np.isfinite(crb2)
    if not ok.any():
        return math.nan, math.nan, math.nan, 0
    err2, crb2, seqs = err2[ok], crb2[ok], (f.domain + "/" + f.sequence.astype(str)).to_numpy()[ok]

    def stat(si, fi):
        return float(np.sqrt(err2[fi][:, si % err2.shape[1]].mean() / crb2[fi].mean()))

    est, lo, hi = hierarchical_bootstrap(stat, err2.shape[1], seqs, seed=seed)
    return est, lo, hi, int(ok.sum())


def scatter_figure(res: dict, out: Path, name: str, axes: list[str] | tuple[str, ...]) -> None:
    """Predicted against true, per axis (columns, `axes` names them) and test set (rows of res["scatter"]:
    {"true", "pred"} each, (N, len(axes))); an axis a set does not move is left blank and says so."""
    plt = pyplot()
    sets = list(res["scatter"])
    fig, axs = plt.subplots(len(sets), len(axes), figsize=(2.2 * len(axes), 2.1 * len(sets)), squeeze=False,
                            layout="constrained")
    for i, d in enumerate(sets):
        y, p = np.asarray(res["scatter"][d]["true"]), np.asarray(res["scatter"][d]["pred"])
        for k, t in enumerate(axes):
            ax = axs[i, k]
            if i == 0:
                ax.set_title(t, fontsize=8)
            if k == 0:
                ax.set_ylabel(d, fontsize=7)
            ax.tick_params(labelsize=6)
            # a set that does not move an axis holds its truth at zero: a plot of rounding noise says nothing
            if np.ptp(y[:, k]) <= 1e-9 * max(1.0, float(np.abs(y).max())):
                ax.text(0.5, 0.5, "does not move", ha="center", va="center", fontsize=7, transform=ax.transAxes)
                ax.set_xticks([])
                ax.set_yticks([])
                continue
            ax.scatter(y[:, k], p[:, k], s=3, alpha=0.4)
            lim = [min(y[:, k].min(), p[:, k].min()), max(y[:, k].max(), p[:, k].max())]
            ax.plot(lim, lim, "k--", lw=0.8)
            # one range on both axes: a prediction held at the prior plots as a flat line, not as a zoom on its noise
            pad = 0.05 * (lim[1] - lim[0])
            ax.set_xlim(lim[0] - pad, lim[1] + pad)
            ax.set_ylim(lim[0] - pad, lim[1] + pad)
    fig.supxlabel("true")
    fig.supylabel("predicted (seed mean)")
    savefig(fig, out / name)
