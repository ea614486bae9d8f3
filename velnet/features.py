"""Frozen-network features: fc7 (post-ReLU) of a trained or untrained VGG, cached to disk."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import torch

from data_tools.config import atomic_write_bytes

from .data import Split


def extract_fc7(model, images_u8: torch.Tensor, batch_size: int = 128) -> np.ndarray:
    """Post-ReLU fc7 features (N, fc7_dim) float32 of uint8 images (N, 3, H, W), model in eval mode.

    bf16 autocast with channels_last: the fastest inference variant measured by benchmarks.train.
    """
    model.eval().to(memory_format=torch.channels_last)  # outside inference mode: weights stay autograd-usable
    out = []
    with torch.inference_mode():
        _fc7_loop(model, images_u8, batch_size, out)
    return np.concatenate(out) if out else np.zeros((0, model.fc7_dim), np.float32)


def _fc7_loop(model, images_u8: torch.Tensor, batch_size: int, out: list) -> None:
    """extract_fc7's forward passes, appending (n, fc7_dim) arrays to `out`."""
    for i in range(0, len(images_u8), batch_size):
        x = (images_u8[i:i + batch_size].float() / 255.0).contiguous(memory_format=torch.channels_last)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            out.append(model.fc7(x).float().numpy())


def cached_fc7(cache: Path, model, split: Split) -> np.ndarray:
    """fc7 features of a split, read from `cache` (.npy) when present, else extracted and written atomically."""
    cache = Path(cache)
    if cache.is_file():
        feats = np.load(cache)
        if len(feats) == len(split):
            return feats
    feats = extract_fc7(model, split.images)
    buf = io.BytesIO()
    np.save(buf, feats)
    atomic_write_bytes(cache, buf.getvalue())
    return feats


def input_saliency(model, images_u8: torch.Tensor) -> np.ndarray:
    """|d prediction / d input| summed over colour channels, (N, H, W), each map normalised to sum 1."""
    model.eval()
    x = (images_u8.float() / 255.0).requires_grad_(True)
    model(x).sum().backward()
    s = x.grad.abs().sum(dim=1).numpy()
    return s / s.sum(axis=(1, 2), keepdims=True).clip(1e-12)


def periphery_fraction(saliency: np.ndarray, border: float = 0.25) -> np.ndarray:
    """Share of each saliency map (N, H, W) in the outer ring (`border` of each side) of the image."""
    n, h, w = saliency.shape
    bh, bw = int(round(h * border)), int(round(w * border))
    centre = saliency[:, bh:h - bh, bw:w - bw].sum(axis=(1, 2))
    return 1.0 - centre
