"""Speed of single images from a checkpoint alone: the `velnet predict` library function."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .checkpoint import model_from_checkpoint
from .data import image_to_input, load_image
from .errors import VelnetError


@dataclass
class Prediction:
    """One image's result: a speed in m/s, or the error that stopped it."""

    path: str
    speed_mps: float | None = None
    error: str | None = None


@torch.no_grad()
def predict_images(paths: list[str], checkpoint: str) -> list[Prediction]:
    """Predict each image's speed; a bad image gets an error entry, the others are still predicted."""
    model, cfg = model_from_checkpoint(checkpoint)
    size_hw = (cfg.data.image_height, cfg.data.image_width)
    out = []
    for p in paths:
        try:
            x = image_to_input(load_image(p), size_hw)
        except VelnetError as exc:
            out.append(Prediction(str(p), error=str(exc)))
            continue
        out.append(Prediction(str(p), speed_mps=float(model.to_mps(model(x))[0])))
    return out
