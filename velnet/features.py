"""Frozen-network features: fc7 (post-ReLU) of a trained or untrained VGG cached to disk, and input saliency."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import torch

from data_tools.files import atomic_write_bytes

from .data import Split
from .inference import exposure_side, layer_features, to_unit


def cached_fc7(cache: Path, model, split: Split, layer: str = "fc7") -> np.ndarray:
    """A layer's features of a split (fc7 by default), read from `cache` (.npy) when present, else extracted and
    written atomically."""
    cache = Path(cache)
    if cache.is_file():
        feats = np.load(cache)
        if len(feats) == len(split):
            return feats
    feats = layer_features(model, split.images, layer)
    buf = io.BytesIO()
    np.save(buf, feats)
    atomic_write_bytes(cache, buf.getvalue())
    return feats


def input_saliency(model, images_u8: torch.Tensor, exposure_s=None) -> np.ndarray:
    """|d prediction / d input| summed over colour channels, (N, H, W), each map normalised to sum 1."""
    model.eval()
    side = exposure_side(model, exposure_s)
    x = to_unit(images_u8).requires_grad_(True)
    model(x, side).sum().backward()
    s = x.grad.abs().sum(dim=1).numpy()
    return s / s.sum(axis=(1, 2), keepdims=True).clip(1e-12)


def periphery_fraction(saliency: np.ndarray, border: float = 0.25) -> np.ndarray:
    """Share of each saliency map (N, H, W) in the outer ring (`border` of each side) of the image."""
    n, h, w = saliency.shape
    bh, bw = int(round(h * border)), int(round(w * border))
    centre = saliency[:, bh:h - bh, bw:w - bw].sum(axis=(1, 2))
    return 1.0 - centre
