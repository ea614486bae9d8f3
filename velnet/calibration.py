"""What a checkpoint knows about its own trustworthiness: conformal intervals, an OOD score, its camera.

Fitted once at the end of training on the validation split (never the test split) and stored in
best.pt as tensors and primitives:

- split-conformal intervals: the sorted absolute validation residuals give, for any coverage
  1 - a, the half-width q = the ceil((n + 1)(1 - a))-th smallest residual; pred +- q covers
  a new exchangeable frame with probability >= 1 - a. A second, locally adaptive variant scales
  the residual by the image's MC-dropout spread (the classifier's dropout left on); a motion-field
  model's third scales it by each axis's posterior standard deviation (what the frame holds);
- an out-of-distribution score: the channel means and standard deviations of every conv block
  (feature statistics, from colour up to scene layout), standardised, then the Mahalanobis
  distance in the top principal components of the training images plus the norm of what those
  components miss, with a threshold at the 99th percentile of held-out images (fc7 alone is too
  weak: docs/predict.md);
- the training camera: image size, focal length in px and exposure, from the dataset manifest.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from data_tools.files import read_json
from data_tools.poses import focal_from_fov_px

from .inference import batched_forward, batches, exposure_side, predict_batches
from .model import block_statistics
from .posterior import has_posterior, posterior_spread, scored_prediction

MC_PASSES = 8
OOD_COMPONENTS = 32
OOD_PERCENTILE = 99.0
OOD_SPREAD_FLOOR = 0.1  # a feature's training spread counts as at least this share of the median feature's
METHODS = ("absolute", "mc_dropout", "posterior")


# Targets that are never negative: their intervals are cut at 0. A signed target (vx_mps, wy_dps) is not cut.
NONNEGATIVE_TARGETS = frozenset({"speed_mps", "blur_speed_mps", "median_depth_m", "blur_px_max"})


def conformal_halfwidth(sorted_scores: np.ndarray, coverage: float):
    """The split-conformal quantile of calibration scores for `coverage` (inf when too few scores).

    Scores (n,) give one half-width; scores (n, D), each column sorted, one per target (D,).
    """
    n = len(sorted_scores)
    k = math.ceil((n + 1) * coverage)
    if np.ndim(sorted_scores) == 2:
        width = np.shape(sorted_scores)[1]
        return np.asarray(sorted_scores[k - 1], np.float64) if 1 <= k <= n else np.full(width, np.inf)
    return float(sorted_scores[k - 1]) if 1 <= k <= n else float("inf")


@torch.no_grad()
def mc_dropout(model, images_u8: torch.Tensor, passes: int = MC_PASSES, seed: int = 0,
               batch_size: int = 128, exposure_s=None) -> tuple[np.ndarray, np.ndarray]:
    """(mean, std) in m/s (N,) over `passes` forward passes with only the dropout layers in training mode.

    Dropout lives in the classifier only, so the convolutional trunk is the same in every pass: it runs
    once per batch and the classifier `passes` times, which draws the same dropout masks in the same
    order as full passes would (bit-identical output, ~passes x less convolution).
    """
    model.eval()
    drops = [m for m in model.modules() if isinstance(m, torch.nn.Dropout)]
    if any(not any(m is d for d in model.vgg.classifier.modules()) for m in drops):
        raise RuntimeError("mc_dropout expects dropout in the classifier only")
    side = exposure_side(model, exposure_s)
    trunks = [model.trunk(x) for x in batches(images_u8, batch_size)]
    sides = [None if side is None else side[i * batch_size:(i + 1) * batch_size] for i in range(len(trunks))]
    gen_state = torch.get_rng_state()
    torch.manual_seed(seed)
    try:
        for m in drops:
            m.train()
        runs = []
        for _ in range(passes):
            out = [model.to_mps(model.head(t, e).float()) for t, e in zip(trunks, sides)]
            runs.append(torch.cat(out).numpy() if out else np.zeros(0))
    finally:
        for m in drops:
            m.eval()
        torch.set_rng_state(gen_state)
    r = np.stack(runs)
    return r.mean(axis=0), r.std(axis=0)


@torch.no_grad()
def ood_features(model, images_u8: torch.Tensor, batch_size: int = 128) -> np.ndarray:
    """Channel mean and std after each conv block's max-pool, (N, 2 * sum of block widths), float64."""
    model.eval()
    y = batched_forward(lambda x: block_statistics(model.block_outputs(x)), images_u8, batch_size)
    return y.double().numpy() if y is not None else np.zeros((0, 0))


def _pca(X: np.ndarray, k: int) -> dict:
    """Mean, top-k principal axes and their (floored) variances of rows X."""
    mean = X.mean(axis=0)
    _, sing, vt = np.linalg.svd(X - mean, full_matrices=False)
    k = int(max(1, min(k, (len(X) - 1) // 4, vt.shape[0])))
    var = sing[:k] ** 2 / max(len(X) - 1, 1)
    return {"mean": mean, "components": vt[:k], "variance": np.maximum(var, 1e-3 * var[0] + 1e-12), "k": k}


def _raw_scores(pca: dict, feats: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(RMS whitened PCA coordinate, residual norm) of feature rows under a PCA."""
    X = np.asarray(feats, np.float64) - pca["mean"]
    z = X @ pca["components"].T
    return np.sqrt(((z ** 2) / pca["variance"]).mean(axis=1)), np.linalg.norm(X - z @ pca["components"], axis=1)


def fit_ood(train_feats: np.ndarray, val_feats: np.ndarray, train_sequences=None, k: int = OOD_COMPONENTS,
            folds: int = 5) -> dict:
    """PCA of standardised training OOD features (ood_features), and the threshold from images it did not see.

    k stays well under the number of training images so the whitened coordinates are estimated,
    not interpolated. Held-out scores come from the validation images and from training
    sequences left out of the PCA in turn (a handful of validation sequences alone cannot show
    how much scenes vary); the threshold is their 99th percentile.
    """
    X = np.asarray(train_feats, np.float64)
    # A channel that never fires on the training images has a spread of 0: a held-out image that stirs it would
    # stand thousands of spreads away and set the threshold alone. Spreads are floored at a tenth of the median's.
    sd = X.std(axis=0)
    mu, sd = X.mean(axis=0), np.maximum(sd, OOD_SPREAD_FLOOR * float(np.median(sd))) + 1e-6
    X = (X - mu) / sd
    val_feats = (np.asarray(val_feats, np.float64) - mu) / sd
    pca = _pca(X, k)
    seqs = np.asarray(train_sequences) if train_sequences is not None else np.arange(len(X))
    ids = np.unique(seqs)
    held_maha, held_res = [], []
    V_maha, V_res = _raw_scores(pca, val_feats)
    held_maha.append(V_maha)
    held_res.append(V_res)
    if len(ids) >= 2:
        for f in range(min(folds, len(ids))):
            out = np.isin(seqs, ids[f::min(folds, len(ids))])
            if out.all() or (~out).sum() < 2:
                continue
            m, r = _raw_scores(_pca(X[~out], pca["k"]), X[out])
            held_maha.append(m)
            held_res.append(r)
    res_all = np.concatenate(held_res)
    scale = float(max(np.median(res_all), 1e-9)) if len(res_all) else 1.0
    scores = np.concatenate(held_maha) + res_all / scale
    return {"feature_mean": torch.tensor(mu), "feature_std": torch.tensor(sd),
            "mean": torch.tensor(pca["mean"], dtype=torch.float32),
            "components": torch.tensor(pca["components"], dtype=torch.float32),
            "variance": torch.tensor(pca["variance"], dtype=torch.float32), "k": pca["k"], "residual_scale": scale,
            "threshold": float(np.percentile(scores, OOD_PERCENTILE)) if len(scores) else float("inf"),
            "n_held_out": int(len(scores))}


def ood_scores(ood: dict, feats: np.ndarray) -> np.ndarray:
    """Distance (N,) of OOD features from the training data: RMS whitened PCA coordinate + relative residual norm."""
    feats = (np.asarray(feats, np.float64) - ood["feature_mean"].numpy()) / ood["feature_std"].numpy()
    pca = {"mean": ood["mean"].double().numpy(), "components": ood["components"].double().numpy(),
           "variance": ood["variance"].double().numpy()}
    maha, resid = _raw_scores(pca, feats)
    return maha + resid / ood["residual_scale"]


def training_camera(data_path: str | Path, labels) -> dict:
    """The training camera from a dataset's manifest and labels: size, focal length (px), exposure range (s)."""
    cam = {"width_px": None, "height_px": None, "focal_px": None, "exposure_s": None,
           "exposure_min_s": None, "exposure_max_s": None}
    try:
        man = read_json(Path(data_path) / "manifest.json", "manifest")
    except (OSError, ValueError):
        man = {}
    size = man.get("size")
    cfg = man.get("config", {}) if isinstance(man.get("config"), dict) else {}
    if isinstance(size, list) and len(size) == 2:
        cam["width_px"], cam["height_px"] = int(size[0]), int(size[1])
        fov = cfg.get("fov_deg")
        if isinstance(fov, (int, float)) and 0 < fov < 180:
            cam["focal_px"] = focal_from_fov_px(size[0], fov)
    if "exposure_s" in labels.columns:
        e = labels.exposure_s.to_numpy(float)
        e = e[np.isfinite(e)]
        if len(e):
            cam.update(exposure_s=float(np.median(e)), exposure_min_s=float(e.min()), exposure_max_s=float(e.max()))
    return cam


def fit_calibration(model, val_split, train_split, data_path: str | Path, seed: int = 0) -> dict:
    """Everything `predict` needs to qualify an answer, fitted on the validation split.

    Several targets: residuals (n, D), each column sorted, and one sigma floor per target: every target
    gets its own conformal interval.
    """
    y = val_split.targets.numpy().astype(np.float64)
    pred = predict_batches(model, val_split.images, batch_size=128, exposure_s=val_split.exposure_s)
    _, sigma = mc_dropout(model, val_split.images, seed=seed, exposure_s=val_split.exposure_s)
    abs_res = np.abs(scored_prediction(model, pred, y) - y)
    if abs_res.ndim == 1:
        sigma_floor = float(max(np.median(sigma), 1e-6)) * 0.1
    else:
        sigma_floor = torch.tensor(np.maximum(np.median(sigma, axis=0), 1e-6) * 0.1, dtype=torch.float64)
    norm = abs_res / np.maximum(sigma, np.asarray(sigma_floor))
    posterior = {}
    if has_posterior(model):
        _, sd, obs = posterior_spread(model, val_split.images, val_split.exposure_s)
        posterior = {"posterior_residuals": torch.tensor(np.sort(abs_res / np.maximum(sd, 1e-12), axis=0),
                                                         dtype=torch.float64),
                     "observable_share": torch.tensor(obs.mean(axis=0), dtype=torch.float64),
                     "axis_var_scale": model.axis_var_scale.double().cpu()}
    return {**posterior,
        "abs_residuals_mps": torch.tensor(np.sort(abs_res, axis=0), dtype=torch.float64),
        "normalised_residuals": torch.tensor(np.sort(norm, axis=0), dtype=torch.float64),
        "sigma_floor_mps": sigma_floor, "mc_passes": MC_PASSES, "n_val": int(len(y)),
        "ood": fit_ood(ood_features(model, train_split.images), ood_features(model, val_split.images),
                       train_split.labels.sequence.to_numpy()),
        "camera": training_camera(data_path, train_split.labels),
    }


def intervals(cal: dict, pred: np.ndarray, sigma: np.ndarray | None, coverage: float,
              method: str = "absolute", targets: tuple[str, ...] = ("speed_mps",)) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) in the targets' units of conformal intervals at `coverage`, (N,) or (N, D) as `pred`.

    Targets that are never negative (NONNEGATIVE_TARGETS: speed, depth) are cut at 0; signed ones are not.
    """
    pred = np.asarray(pred, np.float64)
    floor = cal["sigma_floor_mps"]
    floor = floor.numpy() if isinstance(floor, torch.Tensor) else floor
    if method == "mc_dropout":
        q = conformal_halfwidth(cal["normalised_residuals"].numpy(), coverage)
        half = q * np.maximum(np.asarray(sigma, np.float64), floor)
    elif method == "posterior":  # sigma: each axis's posterior standard deviation
        q = conformal_halfwidth(cal["posterior_residuals"].numpy(), coverage)
        half = q * np.maximum(np.asarray(sigma, np.float64), 1e-12)
    else:
        half = np.broadcast_to(conformal_halfwidth(cal["abs_residuals_mps"].numpy(), coverage), pred.shape)
    cut = np.array([t in NONNEGATIVE_TARGETS for t in targets])
    lo = pred - half
    lo = np.where(cut if pred.ndim == 2 else cut[0], np.maximum(lo, 0.0), lo)
    return lo, pred + half


def interval_report(cal: dict, model, split, coverage: float = 0.9, seed: int = 0,
                    targets: tuple[str, ...] = ("speed_mps",)) -> dict:
    """Empirical coverage and mean width of both interval methods on a labelled split (the test split).

    Several targets: the same per target under "targets".
    """
    y = split.targets.numpy().astype(np.float64)
    pred = scored_prediction(model, predict_batches(model, split.images, batch_size=128,
                                                    exposure_s=split.exposure_s), y)
    _, sigma = mc_dropout(model, split.images, seed=seed, exposure_s=split.exposure_s)
    spread = {"mc_dropout": sigma}
    out = {"coverage_target": coverage, "n": int(len(y))}
    if "posterior_residuals" in cal:
        _, spread["posterior"], obs = posterior_spread(model, split.images, split.exposure_s)
        out["observable_share"] = {t: float(obs[:, k].mean()) for k, t in enumerate(targets)}

    def rates(yk, lo, hi):
        return {"coverage": float(((yk >= lo) & (yk <= hi)).mean()) if len(yk) else float("nan"),
                "mean_width_mps": float((hi - lo).mean()) if len(yk) else float("nan")}

    for method in available_methods(cal):
        lo, hi = intervals(cal, pred, spread.get(method), coverage, method, targets)
        if y.ndim == 1:
            out[method] = rates(y, lo, hi)
        else:
            for k, t in enumerate(targets):
                out.setdefault("targets", {}).setdefault(t, {})[method] = rates(y[:, k], lo[:, k], hi[:, k])
    return out


def available_methods(cal: dict) -> tuple[str, ...]:
    """The interval methods a calibration holds: posterior only for a posterior-solving model's."""
    return tuple(m for m in METHODS if m != "posterior" or "posterior_residuals" in cal)


# ---------------------------------------------------------------- reading it back

CAMERA_KEYS = ("width_px", "height_px", "focal_px", "exposure_s", "exposure_min_s", "exposure_max_s")


class CalibrationError(ValueError):
    """A checkpoint's calibration does not have the schema fit_calibration writes; the message names the key."""


def _number(cal: dict, key: str, lo: float = 0.0, allow_inf: bool = False, name: str = "") -> float:
    """cal[key] as a float >= lo (finite unless allow_inf); CalibrationError naming the key otherwise."""
    v = cal.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v) or v < lo \
            or (math.isinf(v) and not allow_inf):
        raise CalibrationError(f"'{name or key}' must be a number >= {lo}, got {v!r}")
    return float(v)


def _tensor(cal: dict, key: str, ndim: int, name: str = "") -> torch.Tensor:
    """cal[key] as a finite floating tensor of `ndim` dimensions; CalibrationError naming the key otherwise."""
    v = cal.get(key)
    if not isinstance(v, torch.Tensor) or v.ndim != ndim or not v.is_floating_point() or not torch.isfinite(v).all():
        what = f"a {tuple(v.shape)} {v.dtype} tensor" if isinstance(v, torch.Tensor) else type(v).__name__
        raise CalibrationError(f"'{name or key}' must be a finite {ndim}-d float tensor, got {what}")
    return v


def _residuals(cal: dict, key: str, n_outputs: int = 1) -> None:
    """Sorted, non-negative residuals (what the conformal quantile reads): (n,), or (n, D) sorted per column."""
    r = _tensor(cal, key, 1 if n_outputs == 1 else 2)
    if n_outputs > 1 and r.shape[1] != n_outputs:
        raise CalibrationError(f"'{key}' has {r.shape[1]} columns for the model's {n_outputs} targets")
    if len(r) and (r.min() < 0 or (r[1:] < r[:-1]).any()):
        raise CalibrationError(f"'{key}' must be sorted and non-negative (an interval's width is read from it)")


def validate_calibration(cal, ood_dim: int, n_outputs: int = 1) -> dict:
    """The calibration dict when it has fit_calibration's schema with OOD features of `ood_dim`; else CalibrationError."""
    if not isinstance(cal, dict):
        raise CalibrationError(f"is a {type(cal).__name__}, not a table")
    for key in ("abs_residuals_mps", "normalised_residuals") + (("posterior_residuals",)
                                                                 if "posterior_residuals" in cal else ()):
        _residuals(cal, key, n_outputs)
    if n_outputs == 1:
        _number(cal, "sigma_floor_mps", lo=1e-12)
    else:
        floor = _tensor(cal, "sigma_floor_mps", 1)
        if len(floor) != n_outputs or (floor <= 0).any():
            raise CalibrationError(f"'sigma_floor_mps' must hold {n_outputs} positive numbers")
    for key in ("mc_passes", "n_val"):
        if isinstance(cal.get(key), bool) or not isinstance(cal.get(key), int) or cal[key] < 0:
            raise CalibrationError(f"'{key}' must be a non-negative integer, got {cal.get(key)!r}")
    ood = cal.get("ood")
    if not isinstance(ood, dict):
        raise CalibrationError(f"'ood' must be a table, got {type(ood).__name__}")
    vectors = {k: _tensor(ood, k, 1, f"ood.{k}") for k in ("feature_mean", "feature_std", "mean", "variance")}
    comps = _tensor(ood, "components", 2, "ood.components")
    k = ood.get("k")
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k == comps.shape[0] == len(vectors["variance"]):
        raise CalibrationError(f"'ood.k' ({k!r}) must equal the rows of ood.components ({comps.shape[0]}) and "
                               f"the length of ood.variance ({len(vectors['variance'])})")
    dims = {name: len(v) for name, v in vectors.items() if name != "variance"} | {"components": comps.shape[1]}
    if set(dims.values()) != {ood_dim}:
        raise CalibrationError(f"OOD feature sizes {dims} do not match the model's {ood_dim} block statistics")
    if (vectors["feature_std"] <= 0).any() or (vectors["variance"] <= 0).any():
        raise CalibrationError("'ood.feature_std' and 'ood.variance' must be positive")
    _number(ood, "residual_scale", lo=1e-12, name="ood.residual_scale")
    _number(ood, "threshold", allow_inf=True, name="ood.threshold")
    cam = cal.get("camera")
    if not isinstance(cam, dict):
        raise CalibrationError(f"'camera' must be a table, got {type(cam).__name__}")
    for key in CAMERA_KEYS:
        if cam.get(key) is not None:
            _number(cam, key, lo=1e-12 if key in ("focal_px", "width_px", "height_px") else 0.0, name=f"camera.{key}")
    lo, hi = cam.get("exposure_min_s"), cam.get("exposure_max_s")
    if lo is not None and hi is not None and lo > hi:
        raise CalibrationError(f"camera.exposure_min_s {lo} is above camera.exposure_max_s {hi}")
    return cal


def ood_dim(model, size_hw: tuple[int, int]) -> int:
    """Length of the model's OOD feature vector (ood_features) at input size (H, W)."""
    return int(ood_features(model, torch.zeros((1, 3, *size_hw), dtype=torch.uint8)).shape[1])
