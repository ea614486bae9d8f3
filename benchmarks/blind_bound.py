"""The blind bound and its reader on renders: `python -m benchmarks.blind_bound [--frames N] [--size PX]`.

Renders blur-alone frames (`blurred` at coupling 0, 36 ms, a seed of its own) and their sharp twins, then per frame:
the known-scene bound and the blind (Whittle) bound (`velnet bound --blind`), the blind ML reader
(velnet.baselines.whittle_blur) and the box-signature reader (`velnet blur-speed`), both with the render's camera,
and the same blind reader on the sharp twin blurred by the model's own geometry (the ground's motion field over the
exposure, 64 samples) plus the render's noise level: where the reader misses both, the miss is the spectral model's,
not the renderer's. Prints one row a frame and the medians; the work is single-threaded.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np


def _model_blur(sharp: np.ndarray, cam, speed_mps: float, rng) -> np.ndarray:
    """The sharp grey frame blurred along the flat ground's motion field at speed_mps over cam's exposure, + noise."""
    from scipy import ndimage

    h, w = sharp.shape
    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    p = math.radians(cam.pitch_deg)
    fwd = np.array([0.0, -math.sin(p), math.cos(p)]) * speed_mps
    du, dv = cam.motion_field_px_per_s(xx, yy, cam.ground_depth_m(xx, yy), fwd, np.zeros(3))
    acc = np.zeros_like(sharp)
    for k in range(64):
        t = ((k + 0.5) / 64 - 0.5) * cam.exposure_s
        acc += ndimage.map_coordinates(sharp, [yy - 0.5 - dv * t, xx - 0.5 - du * t], order=1, mode="nearest")
    return acc / 64 + 2.0 * rng.standard_normal(sharp.shape)


def main(argv: list[str] | None = None) -> int:
    """Render, bound and read; print the table."""
    import torch
    from PIL import Image

    from data_tools.camera import Camera
    from data_tools.metrics import to_gray_255
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset
    from data_tools.whittle import Profile, ground_patches, periodograms
    from velnet.baselines.ground_blur import ground_blur_speed
    from velnet.baselines.whittle_blur import speed_from_profile
    from velnet.bound import bound_table

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--size", type=int, default=128)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    root = Path(tempfile.mkdtemp(prefix="velnet-blind-"))
    over = {"width": args.size, "height": args.size, "n_sequences": args.frames, "frames_per_sequence": 1,
            "context_coupling": 0.0, "seed": 5, "split_fractions": (0.0, 0.0, 1.0)}
    render_dataset(preset_config("blurred", {**over, "exposure_s": 0.036}), root / "blurred", progress=False)
    render_dataset(preset_config("sharp", over), root / "sharp", progress=False)
    t0 = time.process_time()
    table = bound_table(root / "blurred", "test", progress=False, blind=True)
    bound_s = time.process_time() - t0
    from velnet.data import dataset_render_config

    cam = Camera.from_render_config(dataset_render_config(root / "blurred")).with_exposure(0.036)
    patches = ground_patches(cam)
    rng = np.random.default_rng(0)
    rows, t_read = [], 0.0
    for r in table.itertuples():
        gray = to_gray_255(np.asarray(Image.open(root / "blurred" / r.image).convert("RGB"), np.float64))
        sharp = to_gray_255(np.asarray(Image.open(root / "sharp" / r.image).convert("RGB"), np.float64))
        t0 = time.process_time()
        blind = speed_from_profile(Profile(periodograms(gray, patches), patches))
        t_read += time.process_time() - t0
        box = ground_blur_speed(gray, cam)
        synth = speed_from_profile(Profile(periodograms(_model_blur(sharp, cam, r.blur_speed_mps, rng), patches),
                                           patches))
        rows.append((r.blur_speed_mps, r.blur_px_max, r.crb_rel, r.crb_blind_rel, blind.speed_mps, box.speed_mps,
                     synth.speed_mps))
    print(f"{len(rows)} frames at {args.size} px, 36 ms; {len(patches)} ground patches of {patches.size_px} px")
    print("speed_mps  blur_px  crb_known_%  crb_blind_%  blind/known  whittle_mps  box_mps  whittle_on_model_blur_mps")
    fmt = (lambda x: "     -" if x is None or not math.isfinite(x) else f"{x:6.2f}")
    for v, px, ck, cb, wb, bx, sy in rows:
        print(f"{v:8.2f}  {px:7.1f}  {100 * ck:10.3f}  {100 * cb:10.3f}  {cb / ck:10.1f}  {fmt(wb)}  {fmt(bx)}  {fmt(sy)}")
    ratio = np.array([cb / ck for _, _, ck, cb, *_ in rows])
    print(f"median blind / known bound {np.median(ratio):.1f} (range {ratio.min():.1f}-{ratio.max():.1f}); "
          f"blind >= known on {int((ratio >= 1).sum())} of {len(ratio)}")
    for name, k in (("whittle", 4), ("box", 5), ("whittle on the model's own blur", 6)):
        got = [(row[k], row[0]) for row in rows if row[k] is not None]
        rel = [abs(e - v) / v for e, v in got]
        print(f"{name}: measured {len(got)} of {len(rows)}" +
              (f", median |error| {100 * np.median(rel):.1f} % of the speed" if rel else ""))
    print(f"CPU-s: both bounds {bound_s:.0f} ({bound_s / len(rows):.1f} a frame), the blind reader "
          f"{t_read / len(rows):.1f} a frame")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
