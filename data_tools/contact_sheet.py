"""A contact sheet of every preset, and paired sharp/blurred frames: `python -m data_tools.contact_sheet OUT.png`."""

from __future__ import annotations

import sys

import numpy as np
from PIL import Image, ImageDraw

from .presets import PRESETS, camera_at_exposure, preset_config
from .render import render_frame, sequence_context


def _label(img: np.ndarray, text: str, size: int) -> np.ndarray:
    """A tile with a one-line caption on a black band."""
    tile = Image.fromarray(img)
    d = ImageDraw.Draw(tile)
    d.rectangle([0, 0, size, 10], fill=(0, 0, 0))
    d.text((2, 0), text[: size // 5], fill=(255, 255, 255))
    return np.asarray(tile)


def blur_pairs_row(size: int = 96, seed: int = 1, speeds_mps=(3.0, 12.0, 25.0)) -> np.ndarray:
    """Sharp / blurred (36 ms) / 4x absolute difference of the same scene and pose at low, middle, high speed."""
    tiles = []
    for k, v in enumerate(speeds_mps):
        common = {"width": size, "height": size, "seed": seed + k, "n_sequences": 1, "frames_per_sequence": 2,
                  "context_coupling": 0.0, "global_speed_mps": (v, v), "speed_variation": 0.0,
                  "scene_classes": ("residential",)}
        cs = preset_config("sharp", common)
        cb = preset_config("blurred", {**common, "exposure_s": 0.036})
        a, _ = render_frame(cs, sequence_context(cs, 0), 1)
        b, row = render_frame(cb, sequence_context(cb, 0), 1)
        diff = np.clip(4 * np.abs(a.astype(int) - b.astype(int)), 0, 255).astype(np.uint8)
        tiles += [_label(a, f"sharp {v:.0f}m/s", size), _label(b, f"36ms {row['blur_px_max']:.0f}px", size),
                  _label(diff, "4x |diff|", size)]
    return np.concatenate(tiles, axis=1)


def camera_row(size: int = 96, seed: int = 1, speeds_mps=(3.0, 12.0, 25.0)) -> np.ndarray:
    """Clean blurred (36 ms) / the same through the KITTI-like camera at 36 ms / 4x absolute difference."""
    tiles = []
    for k, v in enumerate(speeds_mps):
        common = {"width": size, "height": size, "seed": seed + k, "n_sequences": 1, "frames_per_sequence": 2,
                  "context_coupling": 0.0, "global_speed_mps": (v, v), "speed_variation": 0.0,
                  "scene_classes": ("residential",), "exposure_s": 0.036}
        clean = preset_config("blurred", common)
        cam = preset_config("blurred", {**common, **camera_at_exposure(0.036)})
        a, _ = render_frame(clean, sequence_context(clean, 0), 1)
        b, _ = render_frame(cam, sequence_context(cam, 0), 1)
        diff = np.clip(4 * np.abs(a.astype(int) - b.astype(int)), 0, 255).astype(np.uint8)
        tiles += [_label(a, f"clean {v:.0f}m/s", size), _label(b, "camera 36ms", size), _label(diff, "4x |diff|", size)]
    return np.concatenate(tiles, axis=1)


def contact_sheet(size: int = 96, per_row: int = 9, seed: int = 1) -> Image.Image:
    """One row per preset, `per_row` frames from different sequences, then sharp/blurred and clean/camera pairs."""
    rows = []
    for preset in PRESETS:
        over = {"width": size, "height": size, "seed": seed, "n_sequences": per_row, "frames_per_sequence": 3}
        if preset in ("blurred", "sharp", "frame_avg", "dusk"):
            over["scene_classes"] = ("highway", "rural", "residential", "city", "campus", "indoor")
        cfg = preset_config(preset, over)
        tiles = []
        for s in range(per_row):
            img, row = render_frame(cfg, sequence_context(cfg, s), min(1, cfg.frames_per_sequence - 1))
            tiles.append(_label(img, f"{preset} {row['scene_class']} {row['speed_mps']:.1f}m/s", size))
        rows.append(np.concatenate(tiles, axis=1))
    if per_row == 9:
        rows += [blur_pairs_row(size, seed), camera_row(size, seed)]
    return Image.fromarray(np.concatenate(rows, axis=0))


def main(argv=None) -> int:
    """Write the contact sheet PNG."""
    argv = sys.argv[1:] if argv is None else argv
    out = argv[0] if argv else "reports/contact_sheet.png"
    contact_sheet().save(out)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
