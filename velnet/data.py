"""Dataset folders (images/, labels.csv, manifest.json) loaded into memory as uint8 tensors.

Splits are by sequence, as written by the renderer or the importers. Images are
resized to the network input only when they differ from it; every image of a run
goes through the same resize, so blur in pixels keeps one scale per run.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

from .errors import VelnetError


@dataclass
class Split:
    """One split in memory: images (N, 3, H, W) uint8, targets (N,) float32 ((N, D) for D target columns), label rows,
    exposures (N,) s or None."""

    images: torch.Tensor
    targets: torch.Tensor
    labels: pd.DataFrame  # noqa: F821 (pandas loads on first use: predict does not need it)
    exposure_s: torch.Tensor | None = None  # labels' exposure_s where the dataset has it (models with exposure input)
    dense: torch.Tensor | None = None  # (N, 4, h, w) dense targets of a motion_field model (velnet.motion_field)

    def __len__(self) -> int:
        """Number of frames."""
        return len(self.targets)


def read_labels(root: str | os.PathLike) -> pd.DataFrame:  # noqa: F821
    """labels.csv of a dataset folder, checked: UTF-8, parseable, not empty, image paths confined to the folder."""
    import pandas as pd

    from data_tools.config import MAX_TABLE_INPUT_BYTES, ConfigError, read_bounded
    from data_tools.files import confined

    root = Path(root)
    path = root / "labels.csv"
    if not path.exists():
        raise VelnetError(f"{root} is not a velnet dataset folder (no labels.csv); make one with 'velnet render'")
    try:
        raw = read_bounded(path, "labels.csv", MAX_TABLE_INPUT_BYTES)  # a regular file, size-capped
    except ConfigError as exc:
        raise VelnetError(str(exc)) from None
    try:
        df = pd.read_csv(io.BytesIO(raw), encoding="utf-8", dtype={"image": str, "scene_class": str}, keep_default_na=False,
                         na_values=[""])
    except pd.errors.EmptyDataError:
        raise VelnetError(f"{path}: empty file (no header, no rows)") from None
    except UnicodeDecodeError as exc:
        raise VelnetError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    except (pd.errors.ParserError, ValueError) as exc:
        raise VelnetError(f"{path}: not a readable CSV ({' '.join(str(exc).split())[:120]})") from None
    for col in ("image", "sequence", "split"):
        if col not in df.columns:
            raise VelnetError(f"{path} has no '{col}' column")
    if df.empty:
        raise VelnetError(f"{path}: no rows")
    for n, rel in enumerate(df.image, 2):
        try:
            confined(root, rel if isinstance(rel, str) else "", f"{path}:{n}: image")
        except ConfigError as exc:
            raise VelnetError(str(exc)) from None
    return df


def check_targets(labels, targets: tuple[str, ...], root, what: str) -> None:
    """VelnetError naming `what` when a target column is missing from labels or is not finite numbers on every row
    (an empty cell is NaN): no metric, loss or verdict is made of a missing label."""
    import pandas as pd

    for t in targets:
        if t not in labels.columns:
            raise VelnetError(f"{what}: {root}/labels.csv has no column '{t}'")
        if not pd.api.types.is_numeric_dtype(labels[t]) or not np.isfinite(labels[t].to_numpy(float)).all():
            raise VelnetError(f"{what}: column '{t}' of {root}/labels.csv is not all finite numbers")


def to_rgb_float(img: Image.Image) -> np.ndarray:
    """Any PIL image (RGB, RGBA, L, LA, P, I;16, I, F) -> float32 RGB (H, W, 3) in [0, 1]."""
    if img.mode in ("I;16", "I;16B", "I;16L", "I"):
        a = np.asarray(img, dtype=np.float64)
        scale = 65535.0 if img.mode != "I" or a.max() > 255 else 255.0
        a = np.clip(a / scale, 0, 1)
        return np.repeat(a[..., None], 3, axis=2).astype(np.float32)
    if img.mode == "F":
        a = np.asarray(img, dtype=np.float64)
        a = np.clip(a / (255.0 if a.max() > 1 else 1.0), 0, 1)
        return np.repeat(a[..., None], 3, axis=2).astype(np.float32)
    if img.mode != "RGB":
        img = img.convert("RGBA").convert("RGB") if img.mode in ("P", "LA", "PA") else img.convert("RGB")
    return np.asarray(img, dtype=np.float32) / 255.0


def load_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as float32 RGB (H, W, 3) in [0, 1]; VelnetError names what is wrong."""
    from data_tools.config import ConfigError
    from data_tools.files import open_image

    p = Path(path)
    try:
        with open_image(p) as im:
            arr = to_rgb_float(im)
    except ConfigError as exc:
        raise VelnetError(str(exc)) from None
    if not np.isfinite(arr).all():
        raise VelnetError(f"{p}: has NaN or infinite pixel values")
    return arr


def resize_batch(x: torch.Tensor, size_hw: tuple[int, int]) -> torch.Tensor:
    """Resize float (N, 3, H, W) to size_hw with antialiased bilinear interpolation (no-op when equal)."""
    if tuple(x.shape[-2:]) == tuple(size_hw):
        return x
    return F.interpolate(x, size=size_hw, mode="bilinear", antialias=True, align_corners=False)


def dataset_render_config(root: str | os.PathLike):
    """The RenderConfig a dataset folder was rendered with, or a one-line error (no manifest, imported, other renderer).

    What re-renders a frame (velnet.bound) or knows its camera (a motion_field model's solve) reads.
    """
    from data_tools.config import ConfigError, from_dict
    from data_tools.files import read_json
    from data_tools.presets import RenderConfig
    from data_tools.render import RENDERER_VERSION

    root = Path(root)
    if not root.is_dir() or not (root / "labels.csv").is_file():
        raise VelnetError(f"{root} is not a velnet dataset folder (no labels.csv)")
    if not (root / "manifest.json").is_file():
        raise VelnetError(f"{root} has no manifest.json: a bound re-renders the frames from the manifest's config")
    try:
        manifest = read_json(root / "manifest.json", "manifest")
        if not isinstance(manifest, dict) or manifest.get("source") != "render":
            raise VelnetError(f"{root} is an imported dataset: a bound needs the scene, which only a rendered "
                              "dataset's manifest holds")
        if manifest.get("renderer_version") != RENDERER_VERSION:
            raise VelnetError(f"{root} was rendered by renderer version {manifest.get('renderer_version')}, this is "
                              f"{RENDERER_VERSION}: its frames would not re-render; render it again")
        if not isinstance(manifest.get("config"), dict):
            raise VelnetError(f"{root}/manifest.json: 'config' is not a table of render settings")
        return from_dict(RenderConfig, manifest["config"])
    except (ConfigError, KeyError, TypeError, ValueError) as exc:
        raise VelnetError(f"{root}/manifest.json: {exc}") from None


def load_motion_labels(root: str | os.PathLike, labels) -> torch.Tensor:
    """Dense labels (N, 3, H, W) float32 of a dataset's rows (du_px, dv_px, depth_m; data_tools.motion_labels).

    Refuses a dataset rendered without `motion_labels = true` in one line.
    """
    from data_tools.config import ConfigError
    from data_tools.motion_labels import MOTION_DIR, read_motion_labels

    root = Path(root)
    if not (root / MOTION_DIR).is_dir():
        raise VelnetError(f"{root} has no dense motion labels ({MOTION_DIR}/); render it with motion_labels = true")
    rc = dataset_render_config(root)  # the labels are the render's size: each file is checked against it
    out = []
    for rel in labels.image:
        path = root / MOTION_DIR / (Path(rel).stem + ".npy")
        try:
            out.append(torch.from_numpy(read_motion_labels(path, (rc.height, rc.width))))
        except ConfigError as exc:
            raise VelnetError(str(exc)) from None
    return torch.stack(out) if out else torch.zeros((0, 3, 1, 1))


def image_to_input(arr: np.ndarray, size_hw: tuple[int, int]) -> torch.Tensor:
    """float RGB (H, W, 3) in [0, 1] -> network input (1, 3, h, w) at the run's input size."""
    x = torch.from_numpy(np.ascontiguousarray(arr)).permute(2, 0, 1)[None].float()
    return resize_batch(x, size_hw).clamp(0, 1)


def depth_code(depth_m: torch.Tensor) -> torch.Tensor:
    """Depth (N, 1, H, W) m (+inf for the sky) -> its code in [0, 1]: sqrt(min(1, 1 m / depth)), 0 for the sky.

    The square root of inverse depth keeps a uint8 step under 6 % of the depth out to 50 m."""
    inv = torch.where(torch.isfinite(depth_m), 1.0 / depth_m.clamp_min(1.0), torch.zeros_like(depth_m))
    return inv.sqrt()


def load_split(root: str | os.PathLike, split: str | None, size_hw: tuple[int, int],
               target: str | tuple[str, ...] = "speed_mps", progress: bool = False, depth: bool = False) -> Split:
    """Load one split ('train', 'val', 'test', or None for all) into memory at the input size.

    `target` is one label column (targets (N,)) or a list of them (targets (N, D)). With `depth` the images have a
    fourth channel, the frame's true depth (depth_code, from its motion labels; model.depth_input).
    """
    from tqdm import tqdm

    root = Path(root)
    df = read_labels(root)
    for t in (target,) if isinstance(target, str) else target:
        if t not in df.columns:
            raise VelnetError(f"{root}/labels.csv has no target column '{t}'")
    if split is not None:
        df = df[df.split == split].reset_index(drop=True)
    imgs = []
    for rel in tqdm(df.image, desc=f"load {root.name}/{split or 'all'}", disable=not progress, leave=False):
        arr = load_image(root / rel)
        x = image_to_input(arr, size_hw)
        imgs.append((x[0] * 255.0).round().to(torch.uint8))
    images = torch.stack(imgs) if imgs else torch.zeros((0, 3, *size_hw), dtype=torch.uint8)
    if depth:
        z = load_motion_labels(root, df)[:, 2:3]
        code = resize_batch(depth_code(z), size_hw).clamp(0, 1) if len(df) else torch.zeros((0, 1, *size_hw))
        images = torch.cat([images, (code * 255.0).round().to(torch.uint8)], dim=1)
    cols = target if isinstance(target, str) else list(target)
    targets = torch.tensor(df[cols].to_numpy(dtype=np.float32))
    if targets.ndim == 2 and targets.shape[1] == 1:
        targets = targets[:, 0]  # a list of one is the one target
    exposure = torch.tensor(df.exposure_s.to_numpy(dtype=np.float32)) if "exposure_s" in df.columns else None
    return Split(images, targets, df, exposure)
