"""Checkpoints: a dict of tensors and primitives only, loadable with weights_only=True, written atomically."""

from __future__ import annotations

import io
import os
import platform
from pathlib import Path

import torch

from data_tools.files import atomic_write_bytes

from . import __version__
from .config import Config, config_from_dict
from .errors import VelnetError

FORMAT = "velnet-checkpoint/1"
# What only last.pt carries: resuming needs it, using a model does not (best.pt leaves it out).
RESUME_ONLY = ("optimizer", "scheduler", "rng_torch")
PROGRESS_KEYS = ("epoch", "step", "history", "best_val_mae_mps")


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
    _check_archive(p)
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


def _check_archive(p: Path) -> None:
    """Refuse an archive whose entries are compressed before torch inflates them (VelnetError).

    torch.save stores every entry uncompressed, so a velnet checkpoint never holds more than its size
    on disk; a deflated entry (a few MB that inflate to GiB) was not written by velnet and would be
    inflated in full before any shape could be checked.
    """
    import zipfile

    try:
        with zipfile.ZipFile(p) as z:
            infos = z.infolist()
    except (zipfile.BadZipFile, OSError, ValueError):
        return  # not a zip archive: torch.load says what it is (or refuses it) below
    packed = [i.filename for i in infos if i.compress_type != zipfile.ZIP_STORED]
    declared = sum(i.file_size for i in infos)
    if packed or declared > p.stat().st_size + 1024 * len(infos):
        raise VelnetError(f"checkpoint {p}: holds compressed entries ({len(packed)}, declaring {declared} bytes in "
                          f"{p.stat().st_size}); velnet's checkpoints are never compressed, so it is refused unread")


def require_resumable(ckpt: dict, path: str | os.PathLike) -> None:
    """VelnetError unless the checkpoint holds what resuming needs (best.pt and its copies do not)."""
    missing = [k for k in RESUME_ONLY + PROGRESS_KEYS if k not in ckpt]
    if missing:
        raise VelnetError(f"checkpoint {path}: has no {', '.join(missing)} to resume from (is it a copy of best.pt?); "
                          "resume from the run's own last.pt")


def require_single_target(cfg: Config, path: str | os.PathLike, what: str) -> None:
    """VelnetError (one line) when a checkpoint predicts several targets and `what` reads one (the speed)."""
    if len(cfg.data.targets) > 1:
        raise VelnetError(f"checkpoint {path} predicts {len(cfg.data.targets)} targets ({', '.join(cfg.data.targets)}); "
                          f"{what} reads a model of one target")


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

    from .motion_field import build_network

    ckpt = load_checkpoint(path)
    cfg = checkpoint_config(ckpt, path)
    if not isinstance(ckpt["model"], dict) or not all(isinstance(v, torch.Tensor) for v in ckpt["model"].values()):
        raise VelnetError(f"checkpoint {path}: 'model' is not a state_dict of tensors")
    bad = [k for k, v in ckpt["model"].items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise VelnetError(f"checkpoint {path}: weights are not finite (NaN or inf in {bad[0]}"
                          f"{f' and {len(bad) - 1} more' if len(bad) > 1 else ''}); training diverged or the file "
                          "was altered")
    # Rebuild without re-reading any pretrained file: the checkpoint holds every weight.
    model = build_network(replace(cfg.model, pretrained=""), len(cfg.data.targets))
    # Each tensor must have the dtype of the model's own: load_state_dict casts silently, so an int64 weight
    # would load truncated and change the answer (5.99 against 6.83 m/s); BatchNorm's counters stay integers.
    own = model.state_dict()
    wrong = [k for k, v in ckpt["model"].items() if k in own and v.dtype != own[k].dtype]
    if wrong:
        k = wrong[0]
        raise VelnetError(f"checkpoint {path}: {k} is {str(ckpt['model'][k].dtype).removeprefix('torch.')}, the model "
                          f"holds {str(own[k].dtype).removeprefix('torch.')} there; the file was altered")
    try:
        model.load_state_dict(ckpt["model"])
    except RuntimeError as exc:
        first = " ".join(str(exc).split())[:160]
        raise VelnetError(f"checkpoint {path}: weights do not match its model config ({first})") from None
    why = model.camera_error(cfg) if hasattr(model, "camera_error") else None
    if why:
        raise VelnetError(f"checkpoint {path}: {why}; the file was altered")
    model.eval()
    return (model, cfg, ckpt) if return_checkpoint else (model, cfg)
