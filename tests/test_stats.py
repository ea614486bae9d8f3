"""Sequence bootstrap: intervals cover the truth, resample sequences (not frames), and compare fairly."""

import numpy as np
import pytest

from velnet.scoring import r2_ci, score
from velnet.stats import hierarchical_bootstrap, mae_difference_ci, mae_ratio_ci, sequence_bootstrap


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


def _synthetic(rng, n_seeds, n_seq, frames, seed_sd, seq_sd, noise_sd, mu):
    """Errors (n_seeds, N) with known seed and sequence effects around a true mean mu, and sequence ids."""
    seqs = np.repeat(np.arange(n_seq), frames)
    e = (mu + seed_sd * rng.standard_normal(n_seeds)[:, None] + seq_sd * rng.standard_normal(n_seq)[seqs][None]
         + noise_sd * rng.standard_normal((n_seeds, len(seqs))))
    return e, seqs


def test_hierarchical_bootstrap_covers_with_seed_and_sequence_effects():
    # The truth is mu; a replicate study draws new seeds and new test worlds. Seeds move the result as
    # much as sequences do, so an interval over sequences alone must under-cover while the two-stage one holds.
    rng = np.random.default_rng(7)
    mu, hits_h, hits_s, reps = 1.0, 0, 0, 150
    for _ in range(reps):
        e, seqs = _synthetic(rng, 5, 60, 3, seed_sd=0.3, seq_sd=0.6, noise_sd=0.2, mu=mu)
        _, lo, hi = hierarchical_bootstrap(lambda s, i, e=e: e[np.ix_(s, i)].mean(), 5, seqs, n_boot=300)
        hits_h += lo <= mu <= hi
        _, lo, hi = sequence_bootstrap(lambda i, e=e: e[:, i].mean(), seqs, n_boot=300)
        hits_s += lo <= mu <= hi
    assert hits_h / reps >= 0.85, hits_h / reps
    assert hits_s / reps <= hits_h / reps - 0.1, (hits_s / reps, hits_h / reps)


def test_hierarchical_bootstrap_one_seed_is_the_sequence_bootstrap():
    rng = np.random.default_rng(3)
    e, seqs = _synthetic(rng, 1, 30, 4, 0.0, 0.5, 0.1, 1.0)
    a = hierarchical_bootstrap(lambda s, i: e[np.ix_(s, i)].mean(), 1, seqs)
    b = sequence_bootstrap(lambda i: e[0, i].mean(), seqs)
    assert a == b


def test_score_over_seeds_reports_seed_spread_and_wider_intervals():
    rng = np.random.default_rng(5)
    seqs = np.repeat(np.arange(40), 3)
    y = np.repeat(rng.uniform(0, 30, 40), 3)
    preds = y[None] + rng.normal(0, 1, (5, 1)) + rng.normal(0, 2, (5, len(y)))  # each seed has its own bias
    one = score(y, preds[0], y.mean(), seqs)
    five = score(y, preds, y.mean(), seqs)
    assert five["n_seeds"] == 5 and one["n_seeds"] == 1 and "mae_seed_sd" not in one
    per_seed = [np.abs(p - y).mean() for p in preds]
    assert np.isclose(five["mae_mps"], np.mean(per_seed)) and np.isclose(five["mae_seed_sd"], np.std(per_seed, ddof=1))
    assert five["ratio_lo"] < five["mae_over_baseline"] < five["ratio_hi"]


def test_controls_are_judged_on_the_whole_interval():
    from velnet.controls import NO_SKILL_RATIO, control_row, judged

    assert judged(0.31, 0.49, "<=", 0.5) and not judged(0.31, 0.67, "<=", 0.5)  # a point estimate of 0.45 is not enough
    assert judged(0.92, 0.97, ">=", 0.9) and not judged(0.88, 0.97, ">=", 0.9)
    assert not judged(float("nan"), float("nan"), "<=", 0.5)  # no interval, nothing established
    row = control_row("negative: x", "MAE / mean baseline", 1.02, 0.95, 1.09, ">=", NO_SKILL_RATIO, 200, 5)
    assert row["met"] and row["target"] == ">= 0.9" and row["n_seeds"] == 5
    with pytest.raises(ValueError):
        judged(0.1, 0.2, "<", 0.5)
