"""Bootstrap confidence intervals that resample whole test sequences (and training seeds), never single frames.

Frames of one sequence share a scene and a near-constant speed, so they are not independent
samples: an interval from resampled frames would be far too narrow. Models trained with several
seeds add a second source of spread (a seed moves a result as much as an effect does), so
`hierarchical_bootstrap` resamples seeds and sequences together.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

N_BOOT = 1000


def sequence_bootstrap(stat: Callable[[np.ndarray], float], sequences, n_boot: int = N_BOOT, seed: int = 0,
                       level: float = 0.95) -> tuple[float, float, float]:
    """(estimate, lo, hi): `stat(frame_indices)` on all frames and its percentile interval over resampled sequences."""
    return hierarchical_bootstrap(lambda _s, i: stat(i), 1, sequences, n_boot=n_boot, seed=seed, level=level)


def _errors(y, pred) -> np.ndarray:
    """|pred - y| as (n_seeds, N) for predictions (N,) or (n_seeds, N)."""
    return np.abs(np.atleast_2d(np.asarray(pred, float)) - np.asarray(y, float)[None])


def mae_ci(y, pred, sequences, seed: int = 0) -> tuple[float, float, float]:
    """(Seed-mean) MAE with its 95 % interval over test sequences (and seeds, for preds (n_seeds, N))."""
    e = _errors(y, pred)
    return hierarchical_bootstrap(lambda s, i: e[np.ix_(s, i)].mean(), len(e), sequences, seed=seed)


def mae_ratio_ci(y, pred, baseline_pred, sequences, seed: int = 0) -> tuple[float, float, float]:
    """(Seed-mean) MAE(pred) / MAE(baseline) with its 95 % interval (< 1: better than the baseline)."""
    e, b = _errors(y, pred), _errors(y, baseline_pred)[0]
    return hierarchical_bootstrap(lambda s, i: e[np.ix_(s, i)].mean() / max(b[i].mean(), 1e-12), len(e), sequences,
                                  seed=seed)


def mae_difference_ci(y, pred_a, pred_b, sequences, seed: int = 0) -> tuple[float, float, float]:
    """MAE(a) - MAE(b) on the same frames with its 95 % interval (< 0: a is better).

    Predictions are (N,) or (n_seeds, N): seed-mean MAEs, seed k of a resampled with seed k of b.
    """
    ea, eb = _errors(y, pred_a), _errors(y, pred_b)
    n = min(len(ea), len(eb))
    ea, eb = ea[:n], eb[:n]
    return hierarchical_bootstrap(lambda s, i: ea[np.ix_(s, i)].mean() - eb[np.ix_(s, i)].mean(), n, sequences,
                                  seed=seed)


def hierarchical_bootstrap(stat: Callable[[np.ndarray, np.ndarray], float], n_seeds: int, sequences,
                           n_boot: int = N_BOOT, seed: int = 0, level: float = 0.95) -> tuple[float, float, float]:
    """(estimate, lo, hi) of `stat(seed_indices, frame_indices)` over resampled training seeds and test sequences.

    Each replicate draws n_seeds seeds and as many sequences as there are, both with replacement
    (a two-stage bootstrap: seeds and test worlds are independent sources of spread). With one
    seed it is the sequence bootstrap. The estimate uses every seed and every frame.
    """
    seq = np.asarray(sequences)
    ids, inverse = np.unique(seq, return_inverse=True)
    members = [np.nonzero(inverse == k)[0] for k in range(len(ids))]
    all_seeds = np.arange(int(n_seeds))
    est = float(stat(all_seeds, np.arange(len(seq))))
    if len(ids) < 2:
        return est, float("nan"), float("nan")
    rng = np.random.default_rng([seed, 4242])
    vals = np.empty(n_boot)
    for b in range(n_boot):
        seeds = rng.integers(0, n_seeds, n_seeds) if n_seeds > 1 else all_seeds
        pick = rng.integers(0, len(ids), len(ids))
        vals[b] = stat(seeds, np.concatenate([members[k] for k in pick]))
    a = (1 - level) / 2
    return est, float(np.nanquantile(vals, a)), float(np.nanquantile(vals, 1 - a))

