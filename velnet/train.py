"""Training and evaluation of the velocity regressor (train_one_epoch / evaluate / train).

Runs on one process or under `torchrun --nproc_per_node=N` (DDP: gloo on CPU, nccl on GPU).
Resumable: last.pt after every epoch holds everything needed to continue; with
`deterministic = true` a killed and resumed run ends with the same weights and metrics.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from dataclasses import dataclass, field, replace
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
from .checkpoint import RESUME_ONLY, load_checkpoint, model_from_checkpoint, require_resumable, save_checkpoint
from .config import Config, config_to_dict, unit_of, unit_tail
from .data import Split, check_targets, load_split, read_labels
from .ego_solve import align_sign
from .errors import VelnetError
from .inference import autocast, exposure_side, predict_batches, to_unit
from .model import euclidean_loss
from .motion_field import (
    MotionFieldNet,
    build_network,
    dense_targets,
    mirror_dense,
    motion_field_loss,
    velocity_loss,
)
from .scoring import mean_baseline, regression_metrics, target_metrics

# ---------------------------------------------------------------- distribution

def dist_info() -> tuple[int, int]:
    """(rank, world size) from torchrun's environment; (0, 1) when not distributed."""
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


def setup_distributed() -> tuple[int, int, torch.device]:
    """Initialise the process group under torchrun (gloo on CPU, nccl on GPU)."""
    rank, world = dist_info()
    if torch.cuda.is_available():
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
        torch.cuda.set_device(device)
    else:
        device = torch.device("cpu")
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    return rank, world, device


def shard_indices(n: int, epoch: int, seed: int, rank: int, world: int) -> torch.Tensor:
    """This rank's training indices for an epoch: a (seed, epoch) permutation, dealt round-robin, equal lengths."""
    g = torch.Generator().manual_seed(seed * 100_003 + epoch)
    perm = torch.randperm(n, generator=g)
    per_rank = n // world
    return perm[rank::world][:per_rank]


# ---------------------------------------------------------------- pieces

# What a mirror image (x -> -x in the camera frame) does to a label: the x component of a velocity changes
# sign, and of an angular velocity (a pseudovector) the y and z components do. Every other label keeps its value.
MIRROR_SIGN = {"vx_mps": -1.0, "wy_dps": -1.0, "wz_dps": -1.0, "yaw_rate_dps": -1.0}


def mirror_targets(y: torch.Tensor, flip: torch.Tensor, targets: tuple[str, ...]) -> torch.Tensor:
    """Targets (n,) or (n, D) of a batch with the mirrored frames' (flip (n,) bool) lateral components negated."""
    sign = torch.tensor([MIRROR_SIGN.get(t, 1.0) for t in targets], dtype=y.dtype)
    if not (sign < 0).any() or not flip.any():
        return y
    return torch.where(flip.view(-1, *([1] * (y.ndim - 1))), y * (sign if y.ndim > 1 else sign[0]), y)


def augment(x_u8: torch.Tensor, gen: torch.Generator, data_cfg) -> tuple[torch.Tensor, torch.Tensor]:
    """uint8 (N, 3, H, W) -> (float [0, 1] with blur-safe augmentation, which frames were mirrored (N,) bool).

    Mirror and photometric jitter only. Never resizes, crops with rescale, rotates or blurs: each would
    change blur length or direction without changing the label (a mirror changes the labels MIRROR_SIGN
    names, and train_one_epoch changes them with it).
    """
    x = to_unit(x_u8)
    n = x.shape[0]
    flip = torch.zeros(n, dtype=torch.bool)
    if data_cfg.hflip:
        flip = torch.rand(n, generator=gen) < 0.5
        x = torch.where(flip.view(n, 1, 1, 1), x.flip(-1), x)
    if data_cfg.brightness > 0 or data_cfg.contrast > 0:  # on the colours alone (a depth channel is not light)
        b = 1 + (torch.rand(n, 1, 1, 1, generator=gen) * 2 - 1) * data_cfg.brightness
        c = 1 + (torch.rand(n, 1, 1, 1, generator=gen) * 2 - 1) * data_cfg.contrast
        rgb = x[:, :3]
        mean = rgb.mean(dim=(1, 2, 3), keepdim=True)
        x = torch.cat([((rgb - mean) * c + mean) * b, x[:, 3:]], dim=1)
    return x.clamp(0, 1), flip


def make_optimizer(model: torch.nn.Module, tcfg) -> torch.optim.Optimizer:
    """SGD with momentum or AdamW (its implementation: train.adamw_impl); no weight decay on biases and norm parameters."""
    decay, no_decay = [], []
    for p in model.parameters():
        (decay if p.ndim > 1 else no_decay).append(p)
    groups = [{"params": decay, "weight_decay": tcfg.weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
    if tcfg.optimizer == "sgd":
        return torch.optim.SGD(groups, lr=tcfg.lr, momentum=tcfg.momentum)
    impl = tcfg.adamw_impl
    return torch.optim.AdamW(groups, lr=tcfg.lr, foreach=impl == "foreach", fused=impl == "fused")


def make_scheduler(opt, tcfg, steps_per_epoch: int):
    """Per-step LR schedule: linear warmup, then cosine, step (x0.1 at 2/3) or constant."""
    total = max(1, tcfg.epochs * steps_per_epoch)
    warm = tcfg.warmup_epochs * steps_per_epoch

    def factor(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        p = (step - warm) / max(1, total - warm)
        if tcfg.schedule == "cosine":
            return 0.5 * (1 + math.cos(math.pi * min(p, 1.0)))
        if tcfg.schedule == "step":
            return 0.1 if p >= 2 / 3 else 1.0
        return 1.0

    return torch.optim.lr_scheduler.LambdaLR(opt, factor)


def train_step(model, opt, x: torch.Tensor, y: torch.Tensor, tcfg, device: torch.device,
               exposure_s: torch.Tensor | None = None, unsigned: tuple | None = None) -> torch.Tensor:
    """One optimiser step on a batch x (n, 3, H, W) in [0, 1] with normalised targets y (n,); returns the loss.

    exposure_s (n,) in s goes to a model with the exposure input (None otherwise); unsigned (target mean, std):
    the loss up to one global sign of the output (model.sign_invariant).
    """
    if tcfg.channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    with autocast(tcfg.precision, device):
        pred = model(x) if exposure_s is None else model(x, exposure_s)
    if unsigned is None:
        loss = euclidean_loss(pred.float(), y)
    else:
        pred = pred.float().reshape(len(y), -1)
        loss = velocity_loss(pred, y.reshape(len(y), -1), unsigned[0].to(device), unsigned[1].to(device), signed=False)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return loss


def motion_field_step(model, opt, x: torch.Tensor, y: torch.Tensor, dense: torch.Tensor, exposure_s: torch.Tensor,
                      signed: bool, tcfg, device: torch.device) -> torch.Tensor:
    """One optimiser step of a motion_field model: y (n, 6) normalised, dense (n, 4, h, w), exposure_s (n,) s."""
    if tcfg.channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    raw = model.module if hasattr(model, "module") else model
    with autocast(tcfg.precision, device):
        pred = model(x)  # the dense prediction (through DDP where it wraps the model)
    loss = motion_field_loss(raw, pred.float(), y, dense, exposure_s, signed)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return loss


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
        pred = align_sign(torch.from_numpy(pred), split.targets).numpy()
    if raw.n_outputs == 1:
        return regression_metrics(split.targets.numpy(), pred), pred
    return target_metrics(split.targets.numpy(), pred, cfg.data.targets, raw.target_std.cpu().numpy()), pred


def selection_score(metrics: dict) -> float:
    """What the best epoch is chosen by: validation MAE (one target), the mean normalised MAE (several)."""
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


def _write_metrics_csv(path: Path, history: list[dict]) -> None:
    """metrics.csv from the per-epoch history, atomically."""
    atomic_write_text(path, csv_text(pd.DataFrame(history)))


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


@dataclass
class TrainState:
    """Everything an epoch changes and last.pt keeps: model, optimiser, schedule, progress so far."""

    model: torch.nn.Module
    opt: torch.optim.Optimizer
    sched: torch.optim.lr_scheduler.LRScheduler
    steps_per_epoch: int
    epoch: int = 0
    step: int = 0
    best_val_mae_mps: float = float("inf")
    history: list = field(default_factory=list)


def init_or_resume(cfg: Config, out: Path, train_split: Split, world: int, device: torch.device,
                   resume: bool) -> TrainState:
    """A fresh model (seeded, targets normalised on the training split), or the state in out/last.pt."""
    tcfg = cfg.train
    torch.manual_seed(tcfg.seed)
    model = build_network(cfg.model, len(cfg.data.targets))
    if isinstance(model, MotionFieldNet):
        set_solve_camera(model, cfg, train_split)
    if tcfg.normalize_targets:
        y = train_split.targets
        if y.ndim == 1:
            model.target_mean.fill_(float(y.mean()))
            model.target_std.fill_(float(y.std().clamp_min(1e-3)))
        else:
            model.target_mean.copy_(y.mean(dim=0))
            model.target_std.copy_(y.std(dim=0).clamp_min(1e-3))
    if cfg.model.exposure_input:
        # A fixed exposure (std 0) gives a code of 0 for every frame: the input then carries nothing, as it should.
        log_e = exposure_side(model, train_split.exposure_s).double().log()
        model.exposure_log_mean.fill_(float(log_e.mean()))
        model.exposure_log_std.fill_(float(log_e.std().clamp_min(1e-3)) if len(log_e) > 1 else 1.0)
    model.to(device)
    if tcfg.channels_last:
        model = model.to(memory_format=torch.channels_last)
    opt = make_optimizer(model, tcfg)
    per_rank_batch = max(1, tcfg.batch_size // world)
    steps_per_epoch = (len(train_split) // world) // per_rank_batch
    if tcfg.max_steps_per_epoch:
        steps_per_epoch = min(steps_per_epoch, tcfg.max_steps_per_epoch)
    sched = make_scheduler(opt, tcfg, max(1, steps_per_epoch))
    state = TrainState(model, opt, sched, steps_per_epoch)
    if resume and (out / "last.pt").exists():
        ckpt = load_checkpoint(out / "last.pt")
        require_resumable(ckpt, out / "last.pt")
        if ckpt["config"] != config_to_dict(cfg):
            raise VelnetError(f"{out}/last.pt was written with another config; resume with the same settings")
        model.load_state_dict(ckpt["model"])
        opt.load_state_dict(ckpt["optimizer"])
        sched.load_state_dict(ckpt["scheduler"])
        state.epoch, state.best_val_mae_mps, state.step = ckpt["epoch"], ckpt["best_val_mae_mps"], ckpt["step"]
        state.history = list(ckpt["history"])
        torch.set_rng_state(ckpt["rng_torch"])
    return state


def set_solve_camera(model: MotionFieldNet, cfg: Config, train_split: Split) -> None:
    """The camera a motion_field model solves with: the dataset's, at the network's input size, and its readout."""
    from data_tools.camera import Camera

    from .data import dataset_render_config

    rc = dataset_render_config(cfg.data.path)
    cam = Camera.from_render_config(rc).at_size(cfg.data.image_width, cfg.data.image_height)
    model.focal_px.fill_(cam.focal_px)
    model.input_wh.copy_(torch.tensor([float(cam.width_px), float(cam.height_px)]))
    model.readout_s.fill_(rc.readout_s)


def with_dense(split: Split, cfg: Config) -> Split:
    """The split with a motion_field model's dense targets loaded (velnet.motion_field.dense_targets)."""
    from .data import load_motion_labels

    size_hw = (cfg.data.image_height, cfg.data.image_width)
    return replace(split, dense=dense_targets(load_motion_labels(cfg.data.path, split.labels), size_hw))


def save_epoch(out: Path, cfg: Config, state: TrainState, val_mae_mps: float) -> None:
    """last.pt (and best.pt when validation improved) and metrics.csv after an epoch, each written atomically."""
    payload = {"model": state.model.state_dict(), "optimizer": state.opt.state_dict(),
               "scheduler": state.sched.state_dict(), "epoch": state.epoch, "step": state.step,
               "config": config_to_dict(cfg), "model_config": config_to_dict(cfg.model), "history": state.history,
               "rng_torch": torch.get_rng_state(), "best_val_mae_mps": state.best_val_mae_mps}
    if val_mae_mps < state.best_val_mae_mps:
        state.best_val_mae_mps = payload["best_val_mae_mps"] = val_mae_mps
        # best.pt is for use, not for resuming: no optimizer, scheduler or RNG state (last.pt has them).
        save_checkpoint(out / "best.pt", {k: v for k, v in payload.items() if k not in RESUME_ONLY})
    save_checkpoint(out / "last.pt", payload)
    _write_metrics_csv(out / "metrics.csv", state.history)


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
        train_split = with_dense(train_split, cfg)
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
            row = {"epoch": epoch + 1, "train_loss": loss, **history_row(metrics, cfg.data.targets),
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


def _write_shard_record(out: Path, model, rank: int, world: int, n: int, seed: int) -> None:
    """Under DDP, each rank records its first-epoch shard and a checksum of its final weights."""
    params = torch.cat([p.detach().float().flatten() for p in model.parameters()])
    atomic_write_json(out / f"ddp_rank{rank}.json", {
        "rank": rank, "world": world, "epoch0_indices": shard_indices(n, 0, seed, rank, world).tolist(),
        "param_sum": float(params.double().sum()), "param_sq_sum": float(params.double().pow(2).sum())})


def calibrate_checkpoint(path: Path, ckpt: dict, model, train_split: Split, val_split: Split, cfg: Config) -> dict:
    """Fit the conformal intervals, OOD score and camera on the validation split; store them in checkpoint `ckpt`."""
    cal = fit_calibration(model, val_split, train_split, cfg.data.path, seed=cfg.train.seed)
    payload = {k: v for k, v in ckpt.items() if k not in ("format", "versions")}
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
