"""Bootstrap confidence intervals that resample whole test sequences, never single frames.

Frames of one sequence share a scene and a near-constant speed, so they are not independent
samples: an interval from resampled frames would be far too narrow.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

N_BOOT = 1000


def sequence_bootstrap(stat: Callable[[np.ndarray], float], sequences, n_boot: int = N_BOOT, seed: int = 0,
                       level: float = 0.95) -> tuple[float, float, float]:
    """(estimate, lo, hi): `stat(frame_indices)` on all frames and its percentile interval over resampled sequences."""
    seq = np.asarray(sequences)
    ids, inverse = np.unique(seq, return_inverse=True)
    members = [np.nonzero(inverse == k)[0] for k in range(len(ids))]
    est = float(stat(np.arange(len(seq))))
    if len(ids) < 2:
        return est, float("nan"), float("nan")
    rng = np.random.default_rng([seed, 4242])
    vals = np.empty(n_boot)
    for b in range(n_boot):
        pick = rng.integers(0, len(ids), len(ids))
        vals[b] = stat(np.concatenate([members[k] for k in pick]))
    a = (1 - level) / 2
    return est, float(np.nanquantile(vals, a)), float(np.nanquantile(vals, 1 - a))


def mae_ci(y, pred, sequences, seed: int = 0) -> tuple[float, float, float]:
    """MAE with its sequence-bootstrap 95 % interval."""
    err = np.abs(np.asarray(pred, float) - np.asarray(y, float))
    return sequence_bootstrap(lambda i: err[i].mean(), sequences, seed=seed)


def mae_ratio_ci(y, pred, baseline_pred, sequences, seed: int = 0) -> tuple[float, float, float]:
    """MAE(pred) / MAE(baseline) with its sequence-bootstrap 95 % interval (< 1: better than the baseline)."""
    e = np.abs(np.asarray(pred, float) - np.asarray(y, float))
    b = np.abs(np.asarray(baseline_pred, float) - np.asarray(y, float))
    return sequence_bootstrap(lambda i: e[i].mean() / max(b[i].mean(), 1e-12), sequences, seed=seed)


def mae_difference_ci(y, pred_a, pred_b, sequences, seed: int = 0) -> tuple[float, float, float]:
    """MAE(a) - MAE(b) on the same frames with its sequence-bootstrap 95 % interval (< 0: a is better)."""
    ea = np.abs(np.asarray(pred_a, float) - np.asarray(y, float))
    eb = np.abs(np.asarray(pred_b, float) - np.asarray(y, float))
    return sequence_bootstrap(lambda i: ea[i].mean() - eb[i].mean(), sequences, seed=seed)
