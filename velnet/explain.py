"""What a prediction looked at, as a PNG beside it: input-gradient saliency for the speed regressor, the
predicted field and depth for a motion-field model (velnet predict --explain)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch


def explanation_paths(explain: str | None, n_images: int) -> list[Path]:
    """Where --explain writes each image's saliency: the name itself for one image, NAME_k.png for image k of many."""
    if not explain:
        return []
    base = Path(explain)
    if n_images == 1:
        return [base]
    return [base.with_name(f"{base.stem}_{k}{base.suffix or '.png'}") for k in range(n_images)]


def write_explanation(model, x_u8: torch.Tensor, path: Path, exposure_s: float | None = None) -> None:
    """Input-gradient saliency of one input (1, 3, H, W) overlaid on it, written as a PNG atomically; for a
    motion_field model its predicted field and depth (write_field_explanation)."""
    from .features import input_saliency
    from .motion_field import MotionFieldNet

    if isinstance(model, MotionFieldNet):
        write_field_explanation(model, x_u8, path)
        return
    sal = input_saliency(model, x_u8, None if exposure_s is None else [exposure_s])[0]
    sal = sal / max(float(sal.max()), 1e-12)
    img = x_u8[0].permute(1, 2, 0).numpy().astype(np.float64)
    heat = np.stack([sal, sal ** 2, np.zeros_like(sal)], axis=-1) * 255.0
    overlay = np.clip(0.5 * img + 0.8 * heat, 0, 255).astype(np.uint8)
    _write_panels(path, [x_u8[0].permute(1, 2, 0).numpy(), overlay])


def write_field_explanation(model, x_u8: torch.Tensor, path: Path) -> None:
    """A motion_field model's input (1, 3, H, W), its predicted field (hue: direction, brightness: length, the
    longest arrow full) and its depth (bright: near), side by side as a PNG, atomically. Through a global shutter
    the field's sign is not in the frame: its hues are then known up to a half turn."""
    from matplotlib.colors import hsv_to_rgb

    with torch.no_grad():
        dense = model.trunk(x_u8.float() / 255.0)
        field, log_depth = model.field_px(dense), dense[:, 2:3]
    H, W = x_u8.shape[-2:]
    up = torch.nn.functional.interpolate(torch.cat([field, log_depth], 1).float(), size=(H, W), mode="nearest")[0]
    du, dv, logz = up.numpy().astype(np.float64)
    mag = np.hypot(du, dv)
    hsv = np.stack([(np.arctan2(dv, du) / (2 * np.pi)) % 1.0, np.ones_like(mag), mag / max(mag.max(), 1e-12)], -1)
    near = (logz.max() - logz) / max(float(np.ptp(logz)), 1e-12)
    depth = np.repeat((255 * near)[..., None], 3, axis=-1)
    _write_panels(path, [x_u8[0].permute(1, 2, 0).numpy(), 255 * hsv_to_rgb(hsv), depth])


def _write_panels(path: Path, panels: list[np.ndarray]) -> None:
    """Images (H, W, 3) in 0-255 side by side, 4x nearest-neighbour, as a PNG written atomically."""
    import io

    from PIL import Image

    from data_tools.files import atomic_write_bytes

    both = np.concatenate([np.clip(p, 0, 255).astype(np.uint8) for p in panels], axis=1)
    pil = Image.fromarray(both).resize((both.shape[1] * 4, both.shape[0] * 4), Image.NEAREST)
    buf = io.BytesIO()
    pil.save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())
