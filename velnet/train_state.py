"""What an epoch changes and last.pt keeps: a fresh model (seeded, its targets normalised on the training split) or
the state a killed run left, and the checkpoints and metrics.csv written after each epoch (atomically)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import torch

from data_tools.files import atomic_write_text, csv_text

from .checkpoint import RESUME_ONLY, load_checkpoint, require_resumable, save_checkpoint
from .config import Config, config_to_dict
from .data import Split
from .errors import VelnetError
from .inference import exposure_side
from .motion_field import MotionFieldNet, build_network
from .steps import make_optimizer, make_scheduler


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
        set_prior(model, train_split)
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
    if tcfg.init_from and not (resume and (out / "last.pt").exists()):
        warm_start(model, cfg)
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


def warm_start(model: torch.nn.Module, cfg: Config) -> None:
    """Load train.init_from's weights into a fresh model of cfg.model (its normalisation, camera and prior with
    them), refusing a checkpoint of another model config."""
    path = Path(cfg.train.init_from)
    if not path.is_file():
        raise VelnetError(f"train.init_from: no checkpoint at {path}")
    ckpt = load_checkpoint(path)
    if "model" not in ckpt or "model_config" not in ckpt:
        raise VelnetError(f"train.init_from: {path} holds no velnet model (its 'model' or 'model_config' is missing)")
    if ckpt["model_config"] != config_to_dict(cfg.model):
        diff = sorted(k for k in set(ckpt["model_config"]) | set(config_to_dict(cfg.model))
                      if ckpt["model_config"].get(k) != config_to_dict(cfg.model).get(k))
        raise VelnetError(f"train.init_from: {path} is a model of another config (model.{', model.'.join(diff)})")
    model.load_state_dict(ckpt["model"])


def set_solve_camera(model: MotionFieldNet, cfg: Config, train_split: Split) -> None:
    """The camera a motion_field model solves with: the dataset's, at the network's input size, and its readout."""
    from data_tools.camera import Camera

    from .data import dataset_render_config

    rc = dataset_render_config(cfg.data.path)
    cam = Camera.from_render_config(rc).at_size(cfg.data.image_width, cfg.data.image_height)
    model.focal_px.fill_(cam.focal_px)
    model.input_wh.copy_(torch.tensor([float(cam.width_px), float(cam.height_px)]))
    model.readout_s.fill_(rc.readout_s)


def set_prior(model: MotionFieldNet, train_split: Split) -> None:
    """The prior a motion_field model's posterior solve takes: the training labels' mean (target_mean) and
    covariance (prior_cov), in the targets' units; an axis the set never moves gets a width of 1e-3."""
    y = train_split.targets.double().reshape(len(train_split.targets), -1)
    cov = torch.cov(y.T) if len(y) > 1 else torch.zeros(y.shape[1], y.shape[1], dtype=torch.float64)
    model.target_mean.copy_(y.mean(dim=0).float())
    model.prior_cov.copy_((cov + 1e-6 * torch.eye(len(cov), dtype=cov.dtype)).float())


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
    write_metrics_csv(out / "metrics.csv", state.history)


def write_metrics_csv(path: Path, history: list[dict]) -> None:
    """metrics.csv from the per-epoch history, atomically."""
    atomic_write_text(path, csv_text(pd.DataFrame(history)))
