"""One batched forward pass for every caller: training's evaluation, fc7 features, calibration, predict.

Inputs are uint8 images (N, 3, H, W); the network sees them as float [0, 1] and normalises its
own pixels (VelocityVGG.normalize). benchmarks.train measured bf16 autocast with channels_last at
3.2x (64 px, width 0.25) to 5.1x (224 px, width 1) the fp32 inference speed on this CPU.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import numpy as np
import torch

CPU = torch.device("cpu")


def autocast(precision: str, device: torch.device = CPU):
    """bf16 autocast context for precision 'bf16', a no-op for 'fp32'."""
    if precision == "bf16":
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def to_unit(images_u8: torch.Tensor) -> torch.Tensor:
    """uint8 images (N, 3, H, W) -> float32 in [0, 1], the network's input scale."""
    return images_u8.float() / 255.0


def batches(images_u8: torch.Tensor, batch_size: int, device: torch.device = CPU,
            channels_last: bool = False) -> Iterator[torch.Tensor]:
    """Consecutive float [0, 1] input batches (n, 3, H, W) of uint8 images, on `device`."""
    for i in range(0, len(images_u8), batch_size):
        x = to_unit(images_u8[i:i + batch_size].to(device))
        yield x.contiguous(memory_format=torch.channels_last) if channels_last else x


def batched_forward(fn: Callable[[torch.Tensor], torch.Tensor], images_u8: torch.Tensor, batch_size: int = 128,
                    precision: str = "fp32", channels_last: bool = False,
                    device: torch.device = CPU) -> torch.Tensor | None:
    """fn over input batches under autocast, outputs float32 on the CPU concatenated (None for no images)."""
    out = []
    for x in batches(images_u8, batch_size, device, channels_last):
        with autocast(precision, device):
            out.append(fn(x).float().cpu())
    return torch.cat(out) if out else None


def prepare(model: torch.nn.Module, channels_last: bool = False) -> torch.nn.Module:
    """Eval mode, and channels_last weights when asked (done outside inference mode: weights stay autograd-usable)."""
    model.eval()
    if channels_last:
        model.to(memory_format=torch.channels_last)
    return model


def predict_batches(model, images_u8: torch.Tensor, batch_size: int = 64, precision: str = "fp32",
                    channels_last: bool = False, device: torch.device = CPU) -> np.ndarray:
    """Predictions (N,) in the model's target units (m/s for speed) of uint8 images (N, 3, H, W)."""
    prepare(model, channels_last)
    with torch.inference_mode():
        y = batched_forward(lambda x: model.to_mps(model(x).float()), images_u8, batch_size, precision,
                            channels_last, device)
    return y.numpy() if y is not None else np.zeros(0)


def fc7_features(model, images_u8: torch.Tensor, batch_size: int = 128) -> np.ndarray:
    """Post-ReLU fc7 features (N, fc7_dim) float32 of uint8 images, bf16 with channels_last."""
    prepare(model, channels_last=True)
    with torch.inference_mode():
        y = batched_forward(model.fc7, images_u8, batch_size, "bf16", channels_last=True)
    return y.numpy() if y is not None else np.zeros((0, model.fc7_dim), np.float32)
