"""Training and evaluation of the velocity regressor (train_one_epoch / evaluate / train).

Runs on one process or under `torchrun --nproc_per_node=N` (DDP: gloo on CPU, nccl on GPU).
Resumable: last.pt after every epoch holds everything needed to continue; with
`deterministic = true` a killed and resumed run ends with the same weights and metrics.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import torch
import torch.distributed as dist

from data_tools.files import (
    atomic_write_json,
    atomic_write_text,
    check_apart,
    check_outputs,
    csv_text,
    output_lock,
    strict_json,
)

from .calibration import fit_calibration, interval_report
from .checkpoint import model_from_checkpoint, save_checkpoint
from .config import Config, config_to_dict, unit_of, unit_tail
from .data import Split, check_targets, load_split, read_labels
from .ego_solve import align_sign
from .errors import VelnetError
from .field_losses import dense_validation_loss, sign_contrast_loss, solve_validation_loss
from .inference import batched_forward, exposure_side, predict_batches, prepare
from .motion_field import dense_targets, mirror_dense
from .posterior import fit_posterior, has_posterior
from .scoring import mean_baseline, regression_metrics, target_metrics
from .steps import augment, mirror_targets, motion_field_step, setup_distributed, shard_indices, train_step
from .train_state import init_or_resume, save_epoch


def train_one_epoch(model, opt, sched, split: Split, cfg: Config, epoch: int, rank: int, world: int,
                    device: torch.device, progress: bool = True) -> float:
    """One pass over this rank's shard; returns the mean Euclidean loss (normalised targets)."""
    from tqdm import tqdm

    tcfg, dcfg = cfg.train, cfg.data
    model.train()
    idx = shard_indices(len(split), epoch, tcfg.seed, rank, world)
    per_rank_batch = max(1, tcfg.batch_size // world)
    steps = len(idx) // per_rank_batch
    if tcfg.max_steps_per_epoch:
        steps = min(steps, tcfg.max_steps_per_epoch)
    if steps == 0:
        raise VelnetError(f"training split has {len(split)} frames: fewer than one batch of {tcfg.batch_size}")
    gen = torch.Generator().manual_seed(tcfg.seed * 7919 + epoch * 31 + rank)
    torch.manual_seed(tcfg.seed * 104_729 + epoch * 131 + rank)  # dropout masks
    raw = model.module if hasattr(model, "module") else model
    mean, std = raw.target_mean.cpu(), raw.target_std.cpu()
    if mean.ndim == 0:
        mean, std = mean.item(), std.item()
    side = exposure_side(raw, split.exposure_s)
    total, count = 0.0, 0
    bar = tqdm(range(steps), desc=f"epoch {epoch + 1}/{tcfg.epochs}", disable=not progress or rank != 0,
               leave=False, dynamic_ncols=True)
    for s in bar:
        b = idx[s * per_rank_batch:(s + 1) * per_rank_batch]
        x, flip = augment(split.images[b], gen, dcfg)
        y = mirror_targets(split.targets[b], flip, dcfg.targets)  # a mirrored frame's lateral motion is mirrored
        x, y = x.to(device), ((y - mean) / std).to(device)
        if split.dense is not None:  # a motion_field model: its field, depth and velocity losses
            dense = mirror_dense(split.dense[b], flip).to(device)
            loss = motion_field_step(model, opt, x, y, dense, side[b].to(device), not raw.cfg.sign_invariant, tcfg,
                                     device)
        else:
            loss = train_step(model, opt, x, y, tcfg, device, None if side is None else side[b].to(device),
                              unsigned=(raw.target_mean, raw.target_std) if raw.cfg.sign_invariant else None)
        sched.step()
        total += loss.item() * len(b)
        count += len(b)
        bar.set_postfix(loss=f"{total / count:.4f}")
    return total / max(1, count)


def evaluate(model, split: Split, cfg: Config, device: torch.device) -> tuple[dict, np.ndarray]:
    """Metrics dict and predictions (target units, (N,) or (N, D)) of `model` on a loaded split.

    Several targets: per-target metrics under "targets" and their normalised mean "nmae" (target_metrics).
    """
    raw = model.module if hasattr(model, "module") else model
    pred = predict_batches(raw, split.images, batch_size=max(cfg.train.batch_size, 32),
                           precision=cfg.train.precision, channels_last=cfg.train.channels_last, device=device,
                           exposure_s=split.exposure_s)
    if raw.cfg.sign_invariant:  # scored up to one global sign
        pred = align_sign(torch.from_numpy(pred), split.targets, raw.target_std.cpu()).numpy()
    if raw.n_outputs == 1:
        return regression_metrics(split.targets.numpy(), pred), pred
    return target_metrics(split.targets.numpy(), pred, cfg.data.targets, raw.target_std.cpu().numpy()), pred


def selection_score(metrics: dict) -> float:
    """What the best epoch is chosen by: validation MAE (one target), the mean normalised MAE (several); a
    motion_field model's validation field and depth loss (plus a second stage's velocity and sign-contrast losses
    at their weights), what it trains (its velocities go through a solve calibrated after training, and a
    velocity score mixes axes that improve as the field forms with ones that worsen: a hand-held run's best
    normalised MAE was at epoch 4 of 20, before its field had formed)."""
    if "dense_loss" in metrics:
        return metrics["dense_loss"]
    return metrics["nmae"] if "nmae" in metrics else metrics["mae_mps"]


def history_row(metrics: dict, targets: tuple[str, ...] = ("speed_mps",)) -> dict:
    """The validation columns of metrics.csv: MAE and RMSE in the target's unit (val_mae_mps for the speed, val_mae_m
    for a depth), or nmae and each target's MAE (several)."""
    if "nmae" not in metrics:
        named, sfx = in_target_units(metrics, targets[:1]), unit_tail(targets[0])
        return {f"val_mae{sfx}": named[f"mae{sfx}"], f"val_rmse{sfx}": named[f"rmse{sfx}"]}
    return {"val_nmae": metrics["nmae"], **{f"val_mae_{t}": m["mae_mps"] for t, m in metrics["targets"].items()}}


# ---------------------------------------------------------------- the run

def run_dir(cfg: Config) -> Path:
    """runs/<name>/ for a config."""
    return Path(cfg.train.out_dir) / cfg.train.name


def _configure_torch(tcfg) -> None:
    """Threads and determinism switches."""
    if tcfg.threads:
        torch.set_num_threads(tcfg.threads)
    if tcfg.deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)
        torch.backends.cudnn.benchmark = False


def check_dataset(cfg: Config) -> None:
    """Refuse a dataset whose target column is missing or not finite, or that lacks a split."""
    dcfg = cfg.data
    labels = read_labels(dcfg.path)
    check_targets(labels, dcfg.targets, dcfg.path, "data.target")
    if cfg.model.takes_exposure:
        e = labels["exposure_s"] if "exposure_s" in labels.columns else None
        if e is None or not pd.api.types.is_numeric_dtype(e) or not (np.isfinite(e) & (e > 0)).all():
            key = "model.exposure_input" if cfg.model.exposure_input else "model.head = motion_field"
            raise VelnetError(f"{key}: {dcfg.path}/labels.csv needs an exposure_s column of positive "
                              "seconds on every row (a dataset rendered with exposure_s > 0 or auto_exposure)")
    for s in ("train", "val", "test"):
        if not (labels.split == s).any():
            raise VelnetError(f"{dcfg.path}: no '{s}' sequences; render more sequences (at least 3)")


def with_dense(split: Split, cfg: Config) -> Split:
    """The split with a motion_field model's dense targets loaded (velnet.motion_field.dense_targets)."""
    from .data import load_motion_labels

    size_hw = (cfg.data.image_height, cfg.data.image_width)
    return replace(split, dense=dense_targets(load_motion_labels(cfg.data.path, split.labels), size_hw,
                                              cfg.model.dense_stride))


def train(cfg: Config, resume: bool = False, progress: bool = True) -> dict:
    """Train on cfg.data.path, write runs/<name>/ (config, metrics, last/best checkpoints, predictions, summary).

    The data and the batch size are checked (read only) first; then rank 0 takes the run folder's lock
    for the whole run (a second `train` of the same folder is refused), and nothing is written there
    until any resumed state has been checked too.
    """
    rank, world, device = setup_distributed()
    tcfg, dcfg = cfg.train, cfg.data
    _configure_torch(tcfg)
    out = run_dir(cfg)
    check_apart([("train.out_dir/train.name", out)], [("dataset", dcfg.path)])
    size_hw = (dcfg.image_height, dcfg.image_width)
    check_dataset(cfg)
    depth = cfg.model.depth_input
    train_split = load_split(dcfg.path, "train", size_hw, dcfg.targets, progress=progress and rank == 0, depth=depth)
    val_split = load_split(dcfg.path, "val", size_hw, dcfg.targets, depth=depth)
    if cfg.model.head == "motion_field":
        train_split, val_split = with_dense(train_split, cfg), with_dense(val_split, cfg)
    if len(train_split) // world < max(1, tcfg.batch_size // world):
        raise VelnetError(f"train.batch_size: {tcfg.batch_size} is more than the {len(train_split)} training frames "
                          f"({world} process(es)); lower it or render more data")
    with output_lock(out, wait=False) if rank == 0 else contextlib.nullcontext():
        return _train_locked(cfg, out, train_split, val_split, resume, progress, rank, world, device)


def _train_locked(cfg: Config, out: Path, train_split: Split, val_split: Split, resume: bool, progress: bool,
                  rank: int, world: int, device: torch.device) -> dict:
    """train's work, with the run folder's lock held by rank 0."""
    tcfg = cfg.train
    if rank == 0 and (out / "last.pt").exists() and not resume:
        raise VelnetError(f"{out} already holds a run; use --resume to continue it or pick another train.name")
    state = init_or_resume(cfg, out, train_split, world, device, resume)
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / "config.json", config_to_dict(cfg))
    net = torch.nn.parallel.DistributedDataParallel(state.model) if world > 1 else state.model
    if tcfg.compile:
        net = torch.compile(net)
    for epoch in range(state.epoch, tcfg.epochs):
        t0, c0 = time.time(), time.process_time()
        loss = train_one_epoch(net, state.opt, state.sched, train_split, cfg, epoch, rank, world, device, progress)
        state.epoch, state.step = epoch + 1, state.step + state.steps_per_epoch
        if rank == 0:
            metrics, _ = evaluate(state.model, val_split, cfg, device)
            dense = {}
            if val_split.dense is not None:
                dense = dense_validation_row(state.model, val_split, cfg, device)
                metrics["dense_loss"] = dense.pop("selection_loss")
            row = {"epoch": epoch + 1, "train_loss": loss, **history_row(metrics, cfg.data.targets), **dense,
                   "lr": state.opt.param_groups[0]["lr"], "epoch_time_s": time.time() - t0,
                   # this process's CPU-seconds (user + sys, every thread) of the epoch and its validation
                   "epoch_cpu_s": time.process_time() - c0}
            state.history.append(row)
            save_epoch(out, cfg, state, selection_score(metrics))
            if progress:
                val = (f"val_mae {metrics['mae_mps']:.3f} {unit_of(cfg.data.targets[0])}".rstrip()
                       if "nmae" not in metrics else f"val_nmae {metrics['nmae']:.3f}")
                print(f"epoch {epoch + 1}/{tcfg.epochs}  train_loss {loss:.4f}  {val}  ({row['epoch_time_s']:.0f} s)",
                      flush=True)
        if world > 1:
            dist.barrier()
    if world > 1:
        _write_shard_record(out, state.model, rank, world, len(train_split), tcfg.seed)
        dist.barrier()
    summary = {}
    if rank == 0:
        summary = _final_test(cfg, out, train_split, val_split, device)
    if world > 1:
        dist.barrier()
        dist.destroy_process_group()
    return summary


def dense_validation_row(model, val_split: Split, cfg: Config, device: torch.device) -> dict:
    """A motion_field model's validation losses for metrics.csv (val_dense_loss; a second stage's val_solve_loss and
    val_contrast_loss) and `selection_loss`, what its best epoch is chosen by: each at the weight it trains with."""
    tcfg = cfg.train
    raw = model.module if hasattr(model, "module") else model
    with torch.no_grad():
        pred = batched_forward(prepare(raw).trunk, val_split.images, 64, device=device)
    signed = not cfg.model.sign_invariant
    row = {"val_dense_loss": dense_validation_loss(raw, pred, val_split.dense, signed)}
    total = row["val_dense_loss"]
    side = exposure_side(raw, val_split.exposure_s).to(pred.device)
    if tcfg.velocity_weight:  # a second stage trains the solve's velocity: its best epoch weighs it too
        row["val_solve_loss"] = solve_validation_loss(raw, pred, val_split.targets, side, signed, tcfg.velocity_solve)
        total += tcfg.velocity_weight * row["val_solve_loss"]
    if tcfg.sign_contrast_weight:  # and the sign contrast where it trains it
        with torch.no_grad():
            row["val_contrast_loss"] = float(sign_contrast_loss(raw, pred, val_split.dense.to(pred.device),
                                                                val_split.targets[:, :3].to(pred.device), side))
        total += tcfg.sign_contrast_weight * row["val_contrast_loss"]
    return {**row, "selection_loss": total}


def _write_shard_record(out: Path, model, rank: int, world: int, n: int, seed: int) -> None:
    """Under DDP, each rank records its first-epoch shard and a checksum of its final weights."""
    params = torch.cat([p.detach().float().flatten() for p in model.parameters()])
    atomic_write_json(out / f"ddp_rank{rank}.json", {
        "rank": rank, "world": world, "epoch0_indices": shard_indices(n, 0, seed, rank, world).tolist(),
        "param_sum": float(params.double().sum()), "param_sq_sum": float(params.double().pow(2).sum())})


def calibrate_checkpoint(path: Path, ckpt: dict, model, train_split: Split, val_split: Split, cfg: Config) -> dict:
    """Fit the conformal intervals, OOD score and camera on the validation split; store them in checkpoint `ckpt`
    (a posterior-solving model first gets its axes' variance scales from the same split, in its weights)."""
    payload = {k: v for k, v in ckpt.items() if k not in ("format", "versions")}
    if has_posterior(model):
        fit_posterior(model, val_split)
        payload["model"] = model.state_dict()
    cal = fit_calibration(model, val_split, train_split, cfg.data.path, seed=cfg.train.seed)
    save_checkpoint(path, {**payload, "calibration": cal})
    return cal


def _final_test(cfg: Config, out: Path, train_split: Split, val_split: Split, device) -> dict:
    """Calibrate and test the best checkpoint: predictions.csv and summary.json (baseline, interval coverage)."""
    size_hw = (cfg.data.image_height, cfg.data.image_width)
    test_split = load_split(cfg.data.path, "test", size_hw, cfg.data.targets, depth=cfg.model.depth_input)
    model, _, ckpt = model_from_checkpoint(out / "best.pt", return_checkpoint=True)
    cal = calibrate_checkpoint(out / "best.pt", ckpt, model, train_split, val_split, cfg)
    model.to(device)
    metrics, pred = evaluate(model, test_split, cfg, device)
    df, y = test_split.labels, test_split.targets.numpy()
    ids = {"image": df.image, "sequence": df.sequence, "frame": df.frame}
    targets = cfg.data.targets
    if model.n_outputs == 1:  # named by the target and its unit (the speed's as ever: speed_mps, pred_mps)
        t, mean = targets[0], float(train_split.targets.mean())
        extra = {"baseline_mean": in_target_units(regression_metrics(y, mean_baseline(mean, len(test_split))),
                                                  targets),
                 "train_mean_mps" if t == "speed_mps" else f"train_mean_{t}": mean}
        preds = pd.DataFrame({**ids, t: y, "pred_mps" if t == "speed_mps" else f"pred_{t}": pred})
    else:  # each target beside its prediction, and each target's own training-mean baseline
        means = train_split.targets.numpy().mean(axis=0)
        extra = {"baseline_mean": {t: in_target_units(regression_metrics(y[:, k], mean_baseline(means[k], len(y))),
                                                      (t,))
                                   for k, t in enumerate(cfg.data.targets)},
                 "train_mean": dict(zip(cfg.data.targets, map(float, means)))}
        preds = pd.DataFrame({**ids, **{c: v for k, t in enumerate(cfg.data.targets)
                                        for c, v in ((t, y[:, k]), (f"pred_{t}", pred[:, k]))}})
    atomic_write_text(out / "predictions.csv", csv_text(preds))
    best_key = "best_val_nmae" if model.n_outputs > 1 else "best_val_mae" + unit_tail(targets[0])
    summary = {**in_target_units(metrics, targets), "split": "test",
               "data": str(cfg.data.path), **extra, best_key: ckpt["best_val_mae_mps"],
               "intervals": interval_report(cal, model.cpu(), test_split, 0.9, seed=cfg.train.seed,
                                            targets=cfg.data.targets),
               "ood_threshold": cal["ood"]["threshold"]}
    atomic_write_json(out / "summary.json", summary)
    return summary


def evaluate_checkpoint(checkpoint: str, data: str, split: str = "test", out: str | None = None) -> dict:
    """Metrics JSON of a checkpoint on a dataset split; written to `out` (default beside the checkpoint)."""
    if split not in ("train", "val", "test", "all"):
        raise VelnetError(f"--split must be train, val, test or all, got '{split}'")
    path = Path(out) if out else Path(checkpoint).with_name(f"eval_{Path(data).name}_{split}.json")
    check_outputs([("--out", path)], [("checkpoint", checkpoint), ("dataset", data)])
    model, cfg = model_from_checkpoint(checkpoint)
    size_hw = (cfg.data.image_height, cfg.data.image_width)
    labels = read_labels(data)
    part = labels if split == "all" else labels[labels.split == split]
    if len(part) == 0:
        raise VelnetError(f"{data}: split '{split}' is empty")
    check_targets(part, cfg.data.targets, data, "the checkpoint's target")
    s = load_split(data, None if split == "all" else split, size_hw, cfg.data.targets, depth=cfg.model.depth_input)
    metrics, _ = evaluate(model, s, replace(cfg, train=replace(cfg.train, channels_last=False)),
                          torch.device("cpu"))
    result = {**in_target_units(metrics, cfg.data.targets), "split": split, "data": str(data),
              "checkpoint": str(checkpoint)}
    atomic_write_json(path, result)
    result["written_to"] = str(path)
    return result


def in_target_units(metrics: dict, targets: tuple[str, ...]) -> dict:
    """evaluate()'s metrics named by the model's own target and unit: mae_<unit> / rmse_<unit> (mae_mps for the
    speed, mae_m for median_depth_m), with `target` and `unit` beside them (per target for several)."""
    def named(m: dict, t: str) -> dict:
        sfx = unit_tail(t)
        return {("mae" + sfx if k == "mae_mps" else "rmse" + sfx if k == "rmse_mps" else k): v for k, v in m.items()}

    if len(targets) == 1:
        return {"target": targets[0], "unit": unit_of(targets[0]), **named(metrics, targets[0])}
    return {**metrics, "targets": {t: {"unit": unit_of(t), **named(m, t)} for t, m in metrics["targets"].items()}}


def summary_json(summary: dict) -> str:
    """Pretty JSON for printing."""
    return strict_json(summary)
