"""Sequence bootstrap: intervals cover the truth, resample sequences (not frames), and compare fairly."""

import numpy as np

from velnet.scoring import r2_ci
from velnet.stats import mae_difference_ci, mae_ratio_ci, sequence_bootstrap


def test_interval_brackets_estimate_and_widens_with_correlated_frames():
    rng = np.random.default_rng(0)
    seqs = np.repeat(np.arange(20), 10)
    # Each sequence has its own offset: frames within a sequence are not independent.
    err = np.abs(rng.normal(1.0, 0.5, 20))[seqs] + 0.01 * rng.standard_normal(200)
    est, lo, hi = sequence_bootstrap(lambda i: err[i].mean(), seqs)
    assert lo < est < hi
    # Treating every frame as its own sequence would give a much narrower (wrong) interval.
    _, flo, fhi = sequence_bootstrap(lambda i: err[i].mean(), np.arange(200))
    assert (hi - lo) > 2 * (fhi - flo)


def test_one_sequence_has_no_interval():
    est, lo, hi = sequence_bootstrap(lambda i: float(len(i)), np.zeros(5))
    assert est == 5 and np.isnan(lo) and np.isnan(hi)


def test_ratio_difference_and_r2():
    rng = np.random.default_rng(1)
    seqs = np.repeat(np.arange(30), 5)
    y = rng.uniform(0, 30, 150)
    good = y + rng.normal(0, 1, 150)
    mean = np.full(150, y.mean())
    ratio, lo, hi = mae_ratio_ci(y, good, mean, seqs)
    assert hi < 0.3 and lo < ratio < hi
    d, lo, hi = mae_difference_ci(y, good, mean, seqs)
    assert hi < 0 and lo < d
    r2, lo, hi = r2_ci(y, good, seqs)
    assert r2 > 0.95 and lo > 0.9 and hi <= 1.0
    # The mean predictor is no better than itself.
    _, lo, hi = mae_ratio_ci(y, mean, mean, seqs)
    assert lo == hi == 1.0
