"""Blur-visibility benchmark: how much the motion blur of a `blurred` render changes its pixels.

    python -m benchmarks.blur_visibility [--sequences N] [--frames F] [--seed S] [--camera]

Renders paired `sharp` / `blurred` frames (same seed, so the same scene, pose and sensor
noise; context_coupling 0 so speeds cover 0.5-30 m/s in every class) at the quickstart's
scale (64x64, exposure x3) and at 128x128 (the default 12 ms), and prints, overall and by
speed: the study's gradient metric ratio sharp/blurred (Table 1 measured 1.127 on
vKITTI/KITTI), the mean absolute paired difference in grey levels, and the fraction of
pixels that change by more than 3 grey levels (`--settings 1242x375:0.012` measures at KITTI's frame
size instead, a few minutes per 20 pairs; KITTI's cameras expose at most 2 ms, so `1242x375:0.002` is
the blur KITTI itself can hold). Targets: ratio >= 1.08 over the domain, and at least a quarter of the
pixels visibly changed at 15-30 m/s.

The instrument's scale: the same ratio for the sharp frames against themselves through a Gaussian
lens PSF (`--optics-sigma`, px; no motion at all). A real camera's lens, focus and demosaicing blur
by about that much, and a renderer does not, so a ratio of a real frame to a rendered one (the
study's 1.127) measures optics as well as motion.

`--camera` measures every setting twice: clean, and through the KITTI-like camera at the same fixed
exposure (lens, Bayer filter, photon noise, sRGB; `data_tools.presets.camera_at_exposure`), the sharp
twin then being the same camera with no motion during the exposure (the same noise). It adds the
camera alone: the clean sharp frame's metric over the camera's still frame's.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from data_tools.metrics import gradient_blur_metric, to_gray_255
from data_tools.presets import camera_at_exposure, preset_config
from data_tools.psf import convolve_image, gaussian_psf
from data_tools.render import render_frame, sequence_context

SPEED_BINS_MPS = ((0.0, 5.0), (5.0, 10.0), (10.0, 15.0), (15.0, 30.0))
RATIO_TARGET = 1.08
CHANGED_TARGET = 0.25
CHANGED_GREY = 3.0


def paired_frames(size: tuple[int, int], exposure_s: float, n_sequences: int, frames: int, seed: int,
                  camera: bool = False):
    """Yield (speed_mps, sharp uint8 (H, W, 3), blurred uint8 (H, W, 3)) pairs of the same scene and pose.

    With `camera` both go through the KITTI-like camera at exposure_s, the sharp one a still exposure.
    """
    common = {"width": size[0], "height": size[1], "seed": seed, "n_sequences": n_sequences,
              "frames_per_sequence": frames, "context_coupling": 0.0}
    if camera:
        cam = {**common, **camera_at_exposure(exposure_s)}
        cfg_b, cfg_s = preset_config("blurred", cam), preset_config("blurred", {**cam, "blur_speed_scale": 0.0})
    else:
        cfg_b = preset_config("blurred", {**common, "exposure_s": exposure_s})
        cfg_s = preset_config("sharp", common)
    for s in range(n_sequences):
        ctx_b, ctx_s = sequence_context(cfg_b, s), sequence_context(cfg_s, s)
        for f in range(frames):
            img_b, row = render_frame(cfg_b, ctx_b, f)
            img_s, _ = render_frame(cfg_s, ctx_s, f)
            yield row["speed_mps"], img_s, img_b


def lens_blurred(img: np.ndarray, sigma_px: float) -> np.ndarray:
    """An 8-bit frame (H, W, 3) through a Gaussian lens PSF of `sigma_px`, re-quantised to 8 bits."""
    return np.clip(np.round(convolve_image(img.astype(np.float64), gaussian_psf(sigma_px))), 0, 255).astype(np.uint8)


def measure(size: tuple[int, int], exposure_s: float, n_sequences: int, frames: int, seed: int,
            optics_sigma_px: tuple[float, ...] = (), camera: bool = False) -> dict:
    """Per-pair gradient metrics, mean absolute difference, changed-pixel fraction, lens-blurred references."""
    out = {"speed": [], "g_sharp": [], "g_blur": [], "mad": [], "changed": []}
    out.update({("g_lens", s): [] for s in optics_sigma_px})
    for speed, a, b in paired_frames(size, exposure_s, n_sequences, frames, seed, camera):
        for s in optics_sigma_px:
            out[("g_lens", s)].append(gradient_blur_metric(lens_blurred(a, s)))
        diff = np.abs(to_gray_255(a) - to_gray_255(b))
        out["speed"].append(speed)
        out["g_sharp"].append(gradient_blur_metric(a))
        out["g_blur"].append(gradient_blur_metric(b))
        out["mad"].append(float(diff.mean()))
        out["changed"].append(float((diff > CHANGED_GREY).mean()))
    return {k: np.asarray(v) for k, v in out.items()}


def summarise(m: dict, lo: float, hi: float) -> dict:
    """Ratio of mean gradient metrics sharp/blurred, mean difference and changed fraction for lo <= speed < hi."""
    sel = (m["speed"] >= lo) & (m["speed"] < hi)
    if not sel.any():
        return {"n": 0, "ratio": float("nan"), "mad": float("nan"), "changed": float("nan")}
    return {"n": int(sel.sum()), "ratio": float(m["g_sharp"][sel].mean() / m["g_blur"][sel].mean()),
            "mad": float(m["mad"][sel].mean()), "changed": float(m["changed"][sel].mean())}


def _print_table(m: dict) -> None:
    """Rows of the gradient ratio, mean difference and changed pixels, overall and per speed bin."""
    print(f"  {'speed m/s':>10} {'n':>4} {'grad sharp/blurred':>19} {'mean |diff| grey':>17} {'pixels > 3 grey':>16}")
    for lo, hi in ((0.0, 99.0),) + SPEED_BINS_MPS:
        r = summarise(m, lo, hi)
        name = "all" if hi == 99.0 else f"{lo:.0f}-{hi:.0f}"
        print(f"  {name:>10} {r['n']:4d} {r['ratio']:19.3f} {r['mad']:17.2f} {r['changed']:16.1%}")


def main(argv=None) -> int:
    """Print the blur-visibility table at the quickstart's scale and at 128x128, with the targets."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sequences", type=int, default=40)
    ap.add_argument("--frames", type=int, default=2)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--optics-sigma", default="0.5,1.0",
                    help="comma list of Gaussian lens PSF sigmas (px) for the metric's reference rows ('' for none)")
    ap.add_argument("--camera", action="store_true", help="measure each setting through the KITTI-like camera too")
    ap.add_argument("--settings", default="64:0.036,128:0.012",
                    help="comma list of SIZE:exposure_s, SIZE being N (square) or WxH (default: the quickstart's "
                         "scale, and 128 px at 12 ms; KITTI's frame is 1242x375:0.012)")
    a = ap.parse_args(argv)
    try:
        sigmas = tuple(float(v) for v in a.optics_sigma.split(",") if v.strip())
        if any(not 0 < v <= 10 for v in sigmas):
            raise ValueError
    except ValueError:
        ap.error(f"--optics-sigma: expected a comma list of sigmas in (0, 10] px, got '{a.optics_sigma}'")
    ok = True
    print(f"blur visibility: paired sharp/blurred renders, context_coupling 0, seed {a.seed}, "
          f"{a.sequences} sequences x {a.frames} frames")
    for item in a.settings.split(","):
        dims, exposure = item.split(":")[0].lower(), float(item.split(":")[1])
        size = tuple(int(v) for v in dims.split("x")) if "x" in dims else (int(dims), int(dims))
        m = measure(size, exposure, a.sequences, a.frames, a.seed, sigmas)
        print(f"\n{size[0]}x{size[1]}, exposure {exposure * 1000:.0f} ms")
        _print_table(m)
        if a.camera:
            mc = measure(size, exposure, a.sequences, a.frames, a.seed, camera=True)
            print("  through the KITTI-like camera at the same exposure (sharp twin: a still exposure, same noise)")
            _print_table(mc)
            print(f"  the camera alone, no motion: clean sharp / camera still = "
                  f"{m['g_sharp'].mean() / mc['g_sharp'].mean():.3f}; clean sharp / camera blurred = "
                  f"{m['g_sharp'].mean() / mc['g_blur'].mean():.3f}")
        for sg in sigmas:
            print(f"  optics reference, no motion: sharp / (sharp through a Gaussian lens PSF, sigma {sg:.1f} px) "
                  f"= {m['g_sharp'].mean() / m[('g_lens', sg)].mean():.3f}")
        overall, fast = summarise(m, 0.0, 99.0), summarise(m, 15.0, 30.0)
        met_r, met_c = overall["ratio"] >= RATIO_TARGET, fast["changed"] >= CHANGED_TARGET
        ok &= met_r and met_c
        print(f"  target gradient ratio >= {RATIO_TARGET}: {overall['ratio']:.3f} {'met' if met_r else 'MISSED'}; "
              f"target >= {CHANGED_TARGET:.0%} pixels changed at 15-30 m/s: {fast['changed']:.1%} "
              f"{'met' if met_c else 'MISSED'}")
    print("\nall targets met" if ok else "\nsome targets missed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
