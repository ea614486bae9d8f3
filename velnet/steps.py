"""The pieces of a training step: this rank's shard of an epoch (torchrun's environment), blur-safe augmentation
and the labels a mirror changes, the optimiser and its schedule, and one optimiser step of each kind of model."""

from __future__ import annotations

import math
import os

import torch
import torch.distributed as dist

from .field_losses import motion_field_loss, velocity_loss
from .inference import autocast, to_unit
from .model import euclidean_loss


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
    loss = motion_field_loss(raw, pred.float(), y, dense, exposure_s, signed, tcfg)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return loss
