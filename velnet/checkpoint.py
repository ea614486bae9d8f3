"""Checkpoints: a dict of tensors and primitives only, loadable with weights_only=True, written atomically."""

from __future__ import annotations

import io
import os
import platform
from pathlib import Path

import torch

from data_tools.config import atomic_write_bytes

from . import __version__
from .config import Config, config_from_dict
from .errors import VelnetError

FORMAT = "velnet-checkpoint/1"


def versions() -> dict:
    """Library versions recorded in every checkpoint."""
    import torchvision

    return {"velnet": __version__, "torch": str(torch.__version__), "torchvision": str(torchvision.__version__),
            "python": platform.python_version()}


def save_checkpoint(path: str | os.PathLike, payload: dict) -> None:
    """Serialise `payload` (plus format and versions) to `path` atomically."""
    buf = io.BytesIO()
    torch.save({"format": FORMAT, "versions": versions(), **payload}, buf)
    atomic_write_bytes(path, buf.getvalue())


def load_checkpoint(path: str | os.PathLike) -> dict:
    """Load a velnet checkpoint with weights_only=True; VelnetError for missing, corrupt or foreign files."""
    p = Path(path)
    if not p.is_file():
        raise VelnetError(f"checkpoint not found: {p}")
    if p.stat().st_size == 0:
        raise VelnetError(f"checkpoint {p}: empty file")
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # e.g. torch's note on old pickle protocols: the error below says it
            ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise VelnetError(f"checkpoint {p}: corrupt or not a torch checkpoint ({type(exc).__name__})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise VelnetError(f"checkpoint {p}: not a velnet checkpoint (expected format '{FORMAT}')")
    for key in ("model", "config"):
        if key not in ckpt:
            raise VelnetError(f"checkpoint {p}: missing '{key}'")
    return ckpt


def checkpoint_config(ckpt: dict, path: str | os.PathLike = "checkpoint") -> Config:
    """The resolved run config stored in a checkpoint; VelnetError when it is not a valid config."""
    from data_tools.config import ConfigError

    if not isinstance(ckpt.get("config"), dict):
        raise VelnetError(f"checkpoint {path}: 'config' is a {type(ckpt.get('config')).__name__}, not a table")
    try:
        return config_from_dict(ckpt["config"])
    except ConfigError as exc:
        raise VelnetError(f"checkpoint {path}: invalid config ({exc})") from None


def model_from_checkpoint(path: str | os.PathLike, return_checkpoint: bool = False):
    """(model in eval mode, Config[, the checkpoint dict]) rebuilt from a checkpoint alone."""
    from dataclasses import replace

    from .model import VelocityVGG

    ckpt = load_checkpoint(path)
    cfg = checkpoint_config(ckpt, path)
    if not isinstance(ckpt["model"], dict) or not all(isinstance(v, torch.Tensor) for v in ckpt["model"].values()):
        raise VelnetError(f"checkpoint {path}: 'model' is not a state_dict of tensors")
    # Rebuild without re-reading any pretrained file: the checkpoint holds every weight.
    model = VelocityVGG(replace(cfg.model, pretrained=""))
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as exc:
        first = " ".join(str(exc).split())[:160]
        raise VelnetError(f"checkpoint {path}: weights do not match its model config ({first})") from None
    model.eval()
    return (model, cfg, ckpt) if return_checkpoint else (model, cfg)
