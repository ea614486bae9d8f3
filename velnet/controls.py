"""Positive and negative controls, judged on their whole 95 % interval, never on a point estimate.

A control is met only when its interval lies entirely on the right side of its target: a blur-alone
ratio of 0.45 whose interval reaches 0.67 does not meet "<= 0.5". A negative control ("no better
than the mean") cannot ask for an interval wholly above 1 (a model with no skill sits at 1 and its
interval straddles it), so it is an equivalence test: the whole interval above NO_SKILL_RATIO, i.e.
the model is at most 10 % better than the mean baseline even at the interval's optimistic end.

A verdict needs a study that can give one. With one training seed the interval resamples test sequences only and
cannot hold the seed's own variance, and a few dozen test sequences carry chance class means (at coupling 0 a
54-sequence, one-seed quickstart put sharp_c0 at 0.89 (0.82-0.97) where five seeds on 200 give 0.999). So a control
is judged only at MIN_JUDGED_SEEDS seeds and MIN_JUDGED_TEST_SEQUENCES test sequences; below that `judged` is
False and `met` is None (an empty cell): the row shows the measure working, not a finding.
"""

from __future__ import annotations

import math

NO_SKILL_RATIO = 0.9
# 200 test sequences: the smallest test split on which velnet's controls have been seen to agree across hosts,
# precisions and seeds (study.toml, exp8, exp9: 200 each, 3-5 seeds); the 54-sequence quickstart flipped.
# 3 seeds: the fewest that give the seed's variance an estimate beside the test sequences' (a sd of 2 is a guess).
MIN_JUDGED_SEEDS, MIN_JUDGED_TEST_SEQUENCES = 3, 200
CONTROL_COLUMNS = ("control", "measure", "value", "lo", "hi", "target", "met", "judged", "n_test_sequences",
                   "n_seeds")


def judged(lo: float, hi: float, op: str, target: float) -> bool:
    """Whether the interval [lo, hi] lies wholly on the right side of `op target` ('<=' or '>=')."""
    if op not in ("<=", ">="):
        raise ValueError(f"control target op: '<=' or '>=', got '{op}'")
    if math.isnan(lo) or math.isnan(hi):
        return False  # no interval (one test sequence): nothing is established
    return hi <= target if op == "<=" else lo >= target


def can_judge(n_test_sequences: int, n_seeds: int) -> bool:
    """Whether a study of n_test_sequences test sequences and n_seeds training seeds is large enough for a verdict.

    n_seeds 0 marks an estimator nothing trained (exp11's oracle): no seed variance to hold, the sequences alone count.
    """
    seeds_ok = int(n_seeds) == 0 or int(n_seeds) >= MIN_JUDGED_SEEDS
    return seeds_ok and int(n_test_sequences) >= MIN_JUDGED_TEST_SEQUENCES


def at_scale(row: dict) -> dict:
    """The row with `judged` set from its scale and its interval's verdict `met` kept only where judged (else None).

    Applied where a row is made and again where a report reads it, so results written before the rule are
    reported under it without retraining."""
    ok = can_judge(row["n_test_sequences"], row["n_seeds"])
    return {**row, "met": bool(row["met"]) if ok and row.get("met") is not None else None, "judged": ok}


def control_row(control: str, measure: str, value: float, lo: float, hi: float, op: str, target: float,
                n_test_sequences: int, n_seeds: int, **extra) -> dict:
    """One row of reports/controls.csv: the measure with its interval, the target and the verdict on the interval."""
    return at_scale({"control": control, "measure": measure, "value": float(value), "lo": float(lo), "hi": float(hi),
                     "target": f"{op} {target:g}", "met": judged(lo, hi, op, target),
                     "n_test_sequences": int(n_test_sequences), "n_seeds": int(n_seeds), **extra})


def ratio_control(control: str, m: dict, op: str, target: float, n_test_sequences: int) -> dict:
    """A control on MAE / mean-baseline MAE from a velnet.scoring.score dict (seed mean, seed sd beside it)."""
    return control_row(control, "MAE / mean baseline", m["mae_over_baseline"], m["ratio_lo"], m["ratio_hi"], op,
                       target, n_test_sequences, m.get("n_seeds", 1), seed_sd=m.get("ratio_seed_sd", float("nan")))


def r2_control(control: str, m: dict, op: str, target: float, n_test_sequences: int) -> dict:
    """A control on test R² from a velnet.scoring.score dict."""
    return control_row(control, "test R²", m["r2"], m["r2_lo"], m["r2_hi"], op, target, n_test_sequences,
                       m.get("n_seeds", 1), seed_sd=m.get("r2_seed_sd", float("nan")))
