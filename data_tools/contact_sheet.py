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


def _pair_row(size: int, seed: int, speeds_mps, first: tuple[str, dict], second: tuple[str, dict], labels) -> np.ndarray:
    """Per speed: a frame of `first` / of `second` ((preset, overrides)) of one scene and pose / 4x |difference|.

    labels(speed_mps, second's label row) gives the two frames' captions.
    """
    tiles = []
    for k, v in enumerate(speeds_mps):
        common = {"width": size, "height": size, "seed": seed + k, "n_sequences": 1, "frames_per_sequence": 2,
                  "context_coupling": 0.0, "global_speed_mps": (v, v), "speed_variation": 0.0,
                  "scene_classes": ("residential",)}
        cfg_a, cfg_b = (preset_config(preset, {**common, **over}) for preset, over in (first, second))
        a, _ = render_frame(cfg_a, sequence_context(cfg_a, 0), 1)
        b, row = render_frame(cfg_b, sequence_context(cfg_b, 0), 1)
        diff = np.clip(4 * np.abs(a.astype(int) - b.astype(int)), 0, 255).astype(np.uint8)
        label_a, label_b = labels(v, row)
        tiles += [_label(a, label_a, size), _label(b, label_b, size), _label(diff, "4x |diff|", size)]
    return np.concatenate(tiles, axis=1)


def blur_pairs_row(size: int = 96, seed: int = 1, speeds_mps=(3.0, 12.0, 25.0)) -> np.ndarray:
    """Sharp / blurred (36 ms) / 4x absolute difference of the same scene and pose at low, middle, high speed."""
    return _pair_row(size, seed, speeds_mps, ("sharp", {}), ("blurred", {"exposure_s": 0.036}),
                     lambda v, row: (f"sharp {v:.0f}m/s", f"36ms {row['blur_px_max']:.0f}px"))


def camera_row(size: int = 96, seed: int = 1, speeds_mps=(3.0, 12.0, 25.0)) -> np.ndarray:
    """Clean blurred (36 ms) / the same through the KITTI-like camera at 36 ms / 4x absolute difference."""
    return _pair_row(size, seed, speeds_mps, ("blurred", {"exposure_s": 0.036}),
                     ("blurred", {"exposure_s": 0.036, **camera_at_exposure(0.036)}),
                     lambda v, row: (f"clean {v:.0f}m/s", "camera 36ms"))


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
