"""One way to score a regression: MAE, RMSE, R², correlation, the mean baseline and their intervals.

Every experiment, the study's baselines and `train` score predictions here, so one rule decides
each number: R² and the correlation are NaN where undefined (constant truth or prediction, fewer
than three frames); intervals resample whole test sequences (velnet/stats.py).
"""

from __future__ import annotations

import numpy as np

from .stats import hierarchical_bootstrap, mae_ci, mae_ratio_ci, sequence_bootstrap


def r2(y, pred) -> float:
    """Coefficient of determination (NaN for constant or empty targets)."""
    y, pred = np.asarray(y, np.float64), np.asarray(pred, np.float64)
    ss = float(((y - y.mean()) ** 2).sum()) if len(y) else 0.0
    return 1 - float(((pred - y) ** 2).sum()) / ss if ss > 0 else float("nan")


def correlation(y, pred) -> float:
    """Pearson correlation of prediction with truth; NaN under three frames or when either is constant."""
    y, pred = np.asarray(y, np.float64), np.asarray(pred, np.float64)
    if len(y) < 3 or np.std(y) == 0 or np.std(pred) == 0:
        return float("nan")
    return float(np.corrcoef(y, pred)[0, 1])


def regression_metrics(y, pred) -> dict:
    """MAE, RMSE (target units, m/s for speed), R² and n of predictions against ground truth."""
    y, pred = np.asarray(y, np.float64), np.asarray(pred, np.float64)
    err = pred - y
    out = {"mae_mps": float(np.abs(err).mean()) if len(y) else float("nan"),
           "rmse_mps": float(np.sqrt((err ** 2).mean())) if len(y) else float("nan"), "r2": r2(y, pred),
           "n": int(len(y))}
    if np.isnan(out["r2"]):  # written as null in JSON: say why beside it
        out["r2_undefined"] = "no frames" if not len(y) else "every target is the same value"
    return out


def target_metrics(y, pred, names: tuple[str, ...], scale) -> dict:
    """regression_metrics per target of (N, D) predictions, and `nmae`: the mean over targets of MAE / scale.

    `scale` (D,) is each target's training standard deviation: MAEs of targets in different units (m/s,
    deg/s) become comparable, and their mean is what a several-target run selects its best epoch by.
    """
    y, pred = np.asarray(y, np.float64).reshape(len(y), -1), np.asarray(pred, np.float64).reshape(len(pred), -1)
    per = {t: regression_metrics(y[:, k], pred[:, k]) for k, t in enumerate(names)}
    nmae = float(np.mean([per[t]["mae_mps"] / max(float(s), 1e-12) for t, s in zip(names, np.ravel(scale))]))
    return {"targets": per, "nmae": nmae, "n": int(len(y))}


def r2_ci(y, pred, sequences, seed: int = 0) -> tuple[float, float, float]:
    """R² with its sequence-bootstrap 95 % interval."""
    y, pred = np.asarray(y, np.float64), np.asarray(pred, np.float64)
    return sequence_bootstrap(lambda i: r2(y[i], pred[i]), sequences, seed=seed)


def mean_baseline(train_mean: float, n: int) -> np.ndarray:
    """The mean baseline's predictions: the training split's mean target for each of n test frames."""
    return np.full(int(n), float(train_mean))


def score(y, pred, train_mean: float, sequences=None, seed: int = 0) -> dict:
    """regression_metrics plus corr, the mean baseline's MAE and the ratio to it, with 95 % intervals over sequences.

    `pred` is (N,) for one model or (n_seeds, N) for one model trained with several seeds: each
    metric is then the mean of the seeds' metrics (a single network's skill, not an ensemble's),
    with its spread over seeds beside it (`*_seed_sd`). `train_mean` is the training split's mean
    target (the baseline's one answer); with `sequences` (one id per test frame) the MAE, the ratio
    and R² get 95 % intervals from resampling test sequences and seeds together (mae_lo/hi,
    ratio_lo/hi, r2_lo/hi; velnet.stats.hierarchical_bootstrap).
    """
    y = np.asarray(y, np.float64)
    preds = np.atleast_2d(np.asarray(pred, np.float64))
    base = mean_baseline(train_mean, len(y))
    b = regression_metrics(y, base)["mae_mps"]
    per_seed = [regression_metrics(y, p) for p in preds]
    m = {k: float(np.mean([r[k] for r in per_seed])) for k in ("mae_mps", "rmse_mps", "r2")}
    m["n"] = int(len(y))
    if np.isnan(m["r2"]):  # written as null in JSON: say why beside it
        m["r2_undefined"] = "no frames" if not len(y) else "every target is the same value"
    out = {**m, "corr": float(np.mean([correlation(y, p) for p in preds])), "baseline_mae_mps": b,
           "mae_over_baseline": m["mae_mps"] / b if b > 0 else float("nan"), "n_seeds": int(len(preds))}
    if len(preds) > 1:
        out["mae_seed_sd"] = float(np.std([r["mae_mps"] for r in per_seed], ddof=1))
        out["ratio_seed_sd"] = out["mae_seed_sd"] / b if b > 0 else float("nan")
        out["r2_seed_sd"] = float(np.std([r["r2"] for r in per_seed], ddof=1))
    if sequences is not None:
        seqs = np.asarray(sequences)
        _, out["mae_lo"], out["mae_hi"] = mae_ci(y, preds, seqs, seed=seed)
        _, out["ratio_lo"], out["ratio_hi"] = mae_ratio_ci(y, preds, base, seqs, seed=seed)
        _, out["r2_lo"], out["r2_hi"] = hierarchical_bootstrap(
            lambda s, i: float(np.mean([r2(y[i], preds[k, i]) for k in s])), len(preds), seqs, seed=seed)
    return out
