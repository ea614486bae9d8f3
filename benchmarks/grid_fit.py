"""How well the ground-grid reader's model fits a frame: its periodogram over the fitted expectation, by band.

    python -m benchmarks.grid_fit [--frames 30] [--seed 5] [--exposure-s 0.009]

The ground-grid reader (velnet.baselines.ground_grid_blur) models the near ground as an isotropic power-law texture
through the renderer's low-pass, plus the frame's noise. Where that model is right, the periodogram over its fitted
expectation is about 1 in every band of (|f_z| along the travel, |f_x| across it); a band far from 1 is what the
model misses, and the speed is what it bends to fit it. This renders blur-alone frames (`blurred` at coupling 0,
128 px, the design seed by default) and their sharp twins, fits each at its true speed (the twin at none), and prints
the median over frames of each band's mean ratio; then each twin's image anisotropy by scene class (the power of its
bottom 24 rows at 0.3-0.5 cycles a pixel along the columns over that along the rows: about 1 for a scene whose
ground is isotropic at the bottom, where a pixel's footprint is near square on the ground). Single thread.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import numpy as np

BANDS_PER_M = (0, 2, 4, 6, 9, 12, 18)  # band edges (cycles a metre) of |f_z| and |f_x| on the ground grid


def band_ratios(profile, speed_mps: float) -> np.ndarray:
    """(len(BANDS_PER_M) - 1,) ** 2 mean periodogram / fitted expectation per (|f_z|, |f_x|) band (NaN: < 6 bins)
    of one frame's ground grid, its nuisance fitted at speed_mps."""
    j, x = profile.best_density(speed_mps)
    e = (math.exp(x[1]) * profile.expected(np.exp(-x[0] * profile.log_f) * profile.signal(speed_mps, j))
         + math.exp(x[2]) * profile.noise)
    rows, cols = profile.mask.shape
    spacing = 1.0 / (2 * rows * profile.fz[1, 0])
    dz, dx = np.meshgrid(np.fft.fftfreq(rows, spacing), np.fft.fftfreq(cols, spacing), indexing="ij")
    az, ax = np.abs(dz[profile.mask]), np.abs(dx[profile.mask])
    ratio, edges = profile.per / e, BANDS_PER_M
    out = np.full((len(edges) - 1, len(edges) - 1), np.nan)
    for a in range(len(edges) - 1):
        for b in range(len(edges) - 1):
            m = (az >= edges[a]) & (az < edges[a + 1]) & (ax >= edges[b]) & (ax < edges[b + 1])
            out[a, b] = ratio[m].mean() if m.sum() > 5 else np.nan
    return out


def bottom_anisotropy(gray: np.ndarray, rows: int = 24) -> float:
    """Power at 0.3-0.5 cycles a pixel along the columns over that along the rows, of the bottom `rows` rows of a
    linear grey image (H, W), each row's and column's mean out, Hann-tapered."""
    g = gray[-rows:, gray.shape[1] // 8: -gray.shape[1] // 8]
    g = g - g.mean(axis=0) - g.mean(axis=1, keepdims=True) + g.mean()
    p = np.abs(np.fft.fft2(g * np.outer(np.hanning(g.shape[0]), np.hanning(g.shape[1])))) ** 2
    fv, fu = np.meshgrid(np.abs(np.fft.fftfreq(g.shape[0])), np.abs(np.fft.fftfreq(g.shape[1])), indexing="ij")
    return float(p[(fv >= 0.3) & (fu < 0.08)].mean() / p[(fu >= 0.3) & (fv < 0.08)].mean())


def _table(name: str, ratios: list[np.ndarray]) -> str:
    """The median over frames of each band's ratio, rows |f_z|, columns |f_x|."""
    med = np.nanmedian(np.stack(ratios), axis=0)
    e = BANDS_PER_M
    head = " " * 14 + "".join(f"{f'fx {e[b]}-{e[b + 1]}':>9}" for b in range(len(e) - 1))
    lines = [f"{name} ({len(ratios)} frames): periodogram / fitted expectation, median over frames", head]
    lines += [f"  fz {e[a]:2d}-{e[a + 1]:2d} /m  " + "".join(f"{v:9.2f}" for v in med[a]) for a in range(len(e) - 1)]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Render, fit, print the two band tables and the anisotropy by scene class."""
    import pandas as pd
    import torch
    from PIL import Image

    from data_tools.camera import Camera
    from data_tools.ground_grid import frame_profile, grid_spacing_m, linear_grey
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset
    from velnet.data import dataset_render_config, read_labels

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--exposure-s", type=float, default=0.009)
    args = ap.parse_args(argv)
    if args.frames < 1 or not args.exposure_s > 0:
        ap.error("--frames must be at least 1 and --exposure-s above 0")
    torch.set_num_threads(1)
    root = Path(tempfile.mkdtemp(prefix="velnet-gridfit-"))
    over = {"width": 128, "height": 128, "n_sequences": args.frames, "frames_per_sequence": 1,
            "context_coupling": 0.0, "seed": args.seed, "split_fractions": (0.0, 0.0, 1.0)}
    render_dataset(preset_config("blurred", {**over, "exposure_s": args.exposure_s}), root / "blurred", progress=False)
    render_dataset(preset_config("sharp", over), root / "sharp", progress=False)
    rc = dataset_render_config(root / "blurred")
    cam = Camera.from_render_config(rc).with_exposure(args.exposure_s)
    spacing = grid_spacing_m(cam)
    fits: dict[str, list[np.ndarray]] = {"blurred": [], "sharp": []}
    aniso = []
    for r in read_labels(root / "blurred").itertuples():
        for kind, speed in (("blurred", r.blur_speed_mps), ("sharp", 0.0)):
            gray = linear_grey(np.asarray(Image.open(root / kind / r.image).convert("RGB")), rc.tone)
            profile = frame_profile(gray, cam, spacing, samples_per_px=rc.aa_samples, lod_bias=rc.texture_lod_bias)
            fits[kind].append(band_ratios(profile, speed))
            if kind == "sharp":
                aniso.append((r.scene_class, bottom_anisotropy(gray)))
    print(f"{args.frames} frames at 128 px, seed {args.seed}; blurred at {1000 * args.exposure_s:g} ms; the ground "
          f"grid at {spacing:.4f} m")
    print(_table("blurred, fitted at the true speed", fits["blurred"]))
    print(_table("sharp twins, fitted at no blur", fits["sharp"]))
    a = pd.DataFrame(aniso, columns=["scene_class", "anisotropy"]).groupby("scene_class").anisotropy
    print("sharp twins' bottom-row anisotropy (0.3-0.5 cycles a pixel, along the columns over along the rows):")
    print(a.agg(["median", "min", "max", "count"]).round(2).to_string())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
