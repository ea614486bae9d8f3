"""Positive and negative controls, judged on their whole 95 % interval, never on a point estimate.

A control is met only when its interval lies entirely on the right side of its target: a blur-alone
ratio of 0.45 whose interval reaches 0.67 does not meet "<= 0.5". A negative control ("no better
than the mean") cannot ask for an interval wholly above 1 (a model with no skill sits at 1 and its
interval straddles it), so it is an equivalence test: the whole interval above NO_SKILL_RATIO, i.e.
the model is at most 10 % better than the mean baseline even at the interval's optimistic end.
"""

from __future__ import annotations

import math

NO_SKILL_RATIO = 0.9
CONTROL_COLUMNS = ("control", "measure", "value", "lo", "hi", "target", "met", "n_test_sequences", "n_seeds")


def judged(lo: float, hi: float, op: str, target: float) -> bool:
    """Whether the interval [lo, hi] lies wholly on the right side of `op target` ('<=' or '>=')."""
    if op not in ("<=", ">="):
        raise ValueError(f"control target op: '<=' or '>=', got '{op}'")
    if math.isnan(lo) or math.isnan(hi):
        return False  # no interval (one test sequence): nothing is established
    return hi <= target if op == "<=" else lo >= target


def control_row(control: str, measure: str, value: float, lo: float, hi: float, op: str, target: float,
                n_test_sequences: int, n_seeds: int, **extra) -> dict:
    """One row of reports/controls.csv: the measure with its interval, the target and the verdict on the interval."""
    return {"control": control, "measure": measure, "value": float(value), "lo": float(lo), "hi": float(hi),
            "target": f"{op} {target:g}", "met": judged(lo, hi, op, target), "n_test_sequences": int(n_test_sequences),
            "n_seeds": int(n_seeds), **extra}


def ratio_control(control: str, m: dict, op: str, target: float, n_test_sequences: int) -> dict:
    """A control on MAE / mean-baseline MAE from a velnet.scoring.score dict (seed mean, seed sd beside it)."""
    return control_row(control, "MAE / mean baseline", m["mae_over_baseline"], m["ratio_lo"], m["ratio_hi"], op,
                       target, n_test_sequences, m.get("n_seeds", 1), seed_sd=m.get("ratio_seed_sd", float("nan")))


def r2_control(control: str, m: dict, op: str, target: float, n_test_sequences: int) -> dict:
    """A control on test R² from a velnet.scoring.score dict."""
    return control_row(control, "test R²", m["r2"], m["r2_lo"], m["r2_hi"], op, target, n_test_sequences,
                       m.get("n_seeds", 1), seed_sd=m.get("r2_seed_sd", float("nan")))
