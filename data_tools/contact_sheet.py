"""A contact sheet of every preset: `python -m data_tools.contact_sheet OUT.png`."""

from __future__ import annotations

import sys

import numpy as np
from PIL import Image, ImageDraw

from .presets import PRESETS, preset_config
from .render import render_frame, sequence_context


def contact_sheet(size: int = 96, per_row: int = 6, seed: int = 1) -> Image.Image:
    """One row per preset, `per_row` frames from different sequences, labelled with preset and class."""
    rows = []
    for preset in PRESETS:
        over = {"width": size, "height": size, "seed": seed, "n_sequences": per_row, "frames_per_sequence": 3}
        if preset in ("blurred", "sharp", "frame_avg", "dusk"):
            over["scene_classes"] = ("highway", "rural", "residential", "city", "campus", "indoor")
        cfg = preset_config(preset, over)
        tiles = []
        for s in range(per_row):
            img, row = render_frame(cfg, sequence_context(cfg, s), min(1, cfg.frames_per_sequence - 1))
            tile = Image.fromarray(img)
            d = ImageDraw.Draw(tile)
            label = f"{preset} {row['scene_class']} {row['speed_mps']:.1f}m/s"
            d.rectangle([0, 0, size, 10], fill=(0, 0, 0))
            d.text((2, 0), label[: size // 5], fill=(255, 255, 255))
            tiles.append(np.asarray(tile))
        rows.append(np.concatenate(tiles, axis=1))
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
