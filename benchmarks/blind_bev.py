"""Where the blind reader goes next: the blur speed read from a bird's-eye view of the near ground.

    python -m benchmarks.blind_bev [--frames 24] [--seed 5] [--spacing-m M] [--rows 96] [--cols 96]

velnet's blind reader (velnet.baselines.whittle_blur) models each 32 px ground patch as one box of L px; at 128 px
its patches are shorter than twice the blurs they must read (L = 9-22 px at 10-25 m/s), where a box's spectrum
cannot be resolved. This probe resamples the near ground onto a bird's-eye grid (metres; `--spacing-m` a sample,
`--rows` along the travel from the bottom image row, `--cols` across it). Straight travel blurs every ground point
there by the same box of V T metres along the travel, so one 2-D periodogram of the grid holds many box lengths.

Its likelihood (debiased Whittle: texture, the renderer's low-pass, the frame's noise) is
velnet.baselines.ground_grid_blur's, whose doc says what it models; `velnet blur-speed --method whittle` reads one
image with it (its grid's sample the bottom row's footprint, 0.029 m at 128 px: this probe's default too).

Renders blur-alone frames (`blurred` at coupling 0, 36 ms, 128 px) and their sharp twins (the negative control: a
sharp frame must read no blur), reads both, and prints a row a frame with the patch reader beside it. Single thread.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from data_tools.ground_grid import frame_profile, grid_spacing_m, linear_grey


def _summary(name: str, pairs: list[tuple[float, float | None]]) -> str:
    """Measured share, median |error| and RMS relative error of (truth, estimate) pairs."""
    got = np.array([(t, e) for t, e in pairs if e is not None])
    if not len(got):
        return f"{name}: measured 0 of {len(pairs)}"
    rel = (got[:, 1] - got[:, 0]) / got[:, 0]
    return (f"{name}: measured {len(got)} of {len(pairs)}, median |error| {100 * np.median(np.abs(rel)):.1f} %, "
            f"RMS {100 * np.sqrt(np.mean(rel ** 2)):.1f} %, median signed {100 * np.median(rel):+.1f} %")


def main(argv: list[str] | None = None) -> int:
    """Render, read with both readers, print the table."""
    import torch
    from PIL import Image

    from data_tools.camera import Camera
    from data_tools.metrics import to_gray_255
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset
    from velnet.baselines.whittle_blur import whittle_blur_speed
    from velnet.data import dataset_render_config, read_labels

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--spacing-m", type=float, default=None,
                    help="the grid's sample (m); default: the bottom row's footprint, as velnet blur-speed --method whittle")
    ap.add_argument("--rows", type=int, default=96)
    ap.add_argument("--cols", type=int, default=96)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    root = Path(tempfile.mkdtemp(prefix="velnet-bev-"))
    over = {"width": 128, "height": 128, "n_sequences": args.frames, "frames_per_sequence": 1,
            "context_coupling": 0.0, "seed": args.seed, "split_fractions": (0.0, 0.0, 1.0)}
    render_dataset(preset_config("blurred", {**over, "exposure_s": 0.036}), root / "blurred", progress=False)
    render_dataset(preset_config("sharp", over), root / "sharp", progress=False)
    rc = dataset_render_config(root / "blurred")
    cam = Camera.from_render_config(rc).with_exposure(0.036)
    labels = read_labels(root / "blurred")
    args.spacing_m = grid_spacing_m(cam) if args.spacing_m is None else args.spacing_m
    rows, t_read = [], 0.0
    print(f"{len(labels)} frames at 128 px, 36 ms, seed {args.seed}; ground grid {args.rows} x {args.cols} at "
          f"{args.spacing_m:.4f} m")
    print("speed_mps  blur_px  grid_mps  grid_crb_mps  grid_on_sharp_mps  patch_reader_mps")
    for r in labels.itertuples():
        read = {}
        for kind in ("blurred", "sharp"):
            rgb = np.asarray(Image.open(root / kind / r.image).convert("RGB"))
            t0 = time.process_time()
            profile = frame_profile(linear_grey(rgb, rc.tone), cam, args.spacing_m, args.rows, args.cols,
                                    rc.aa_samples, rc.texture_lod_bias)
            r = profile.read()
            t_read += time.process_time() - t0
            read[kind] = None if r.at_top else r.speed_mps  # the floor kept: the sharp twin's read is its floor
            if kind == "blurred":
                # The bound of this likelihood at the true speed, its nuisance fitted there on the frame itself.
                read["crb"] = profile.crb_mps(r.blur_speed_mps, *profile.best_density(r.blur_speed_mps))
                read["patch"] = whittle_blur_speed(to_gray_255(rgb.astype(np.float64)), cam).speed_mps
        rows.append((r.blur_speed_mps, read["blurred"], read["sharp"], read["patch"], read["crb"]))
        cell = (lambda x: "     -" if x is None else f"{x:6.2f}")
        print(f"{r.blur_speed_mps:8.2f}  {r.blur_px_max:7.1f}  {cell(read['blurred'])}  {read['crb']:12.3f}  "
              f"{cell(read['sharp']):>17}  {cell(read['patch']):>16}", flush=True)
    print(_summary("ground grid", [(t, e) for t, e, _, _, _ in rows]))
    print(_summary("patch reader", [(t, p) for t, _, _, p, _ in rows]))
    got = np.array([(t, e, b) for t, e, _, _, b in rows if e is not None])
    if len(got):
        eff = np.abs(got[:, 1] - got[:, 0]) / got[:, 2]
        print(f"its bound: RMS {100 * np.sqrt(np.mean((got[:, 2] / got[:, 0]) ** 2)):.1f} % of the speed; "
              f"|error| / bound median {np.median(eff):.2f}, RMS error / RMS bound "
              f"{math.sqrt(np.mean((got[:, 1] - got[:, 0]) ** 2) / np.mean(got[:, 2] ** 2)):.2f}")
    sharp = [s for _, _, s, _, _ in rows if s is not None]
    print(f"sharp twins (no blur): read at most {max(sharp, default=math.nan):.2f} m/s, median "
          f"{np.median(sharp) if sharp else math.nan:.2f} ({len(sharp)} of {len(rows)} with a maximum)")
    print(f"CPU-s: the ground-grid reader {t_read / (2 * len(rows)):.1f} a frame")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
