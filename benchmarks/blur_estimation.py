"""Accuracy of the classical blur estimator on real photographs blurred with linear_motion_psf.

    python -m benchmarks.blur_estimation

Grid: lengths 5-55 px, angles 0-165 deg, four scikit-image photographs, light noise.
Prints angle MAE (deg) and length error (px and relative), overall and per length.
"""

from __future__ import annotations

import sys

import numpy as np
from skimage import data

from data_tools.psf import convolve_image, linear_motion_psf
from velnet.baselines.blur import estimate_linear_blur
from velnet.probes import angle_error_deg

PHOTOS = ("camera", "astronaut", "coffee", "chelsea")
LENGTHS = (5, 10, 15, 25, 35, 45, 55)
ANGLES = tuple(range(0, 180, 15))


def evaluate_grid(photos=PHOTOS, lengths=LENGTHS, angles=ANGLES, noise=1.0, seed=0):
    """Rows (photo, length, angle, est_angle, est_length) over the grid."""
    rows = []
    rng = np.random.default_rng(seed)
    for name in photos:
        img = getattr(data, name)().astype(np.float64)
        for L in lengths:
            for a in angles:
                b = convolve_image(img, linear_motion_psf(L, a))
                b = np.clip(b + rng.normal(0, noise, b.shape), 0, 255)
                e = estimate_linear_blur(b)
                rows.append((name, L, a, e.angle_deg, e.length_px))
    return rows


def evaluate_blur_probe(n_frames: int = 120, size: int = 128, seed: int = 0):
    """Rows (length, angle, est_angle, est_length) on `blur_probe` renders that got a motion PSF."""
    from data_tools.presets import preset_config
    from data_tools.render import render_frame, sequence_context

    cfg = preset_config("blur_probe", {"width": size, "height": size, "n_sequences": max(1, n_frames // 10),
                                       "frames_per_sequence": 10, "seed": seed})
    rows = []
    for s in range(cfg.n_sequences):
        ctx = sequence_context(cfg, s)
        for f in range(cfg.frames_per_sequence):
            img, lab = render_frame(cfg, ctx, f)
            if lab["blur_kind"] != "motion":
                continue
            e = estimate_linear_blur(img)
            rows.append((lab["psf_length_px"], lab["psf_angle_deg"], e.angle_deg, e.length_px))
    return rows


def main(argv=None) -> int:
    """Print the accuracy tables: real photographs, then blur_probe renders."""
    probe = evaluate_blur_probe()
    L = np.array([r[0] for r in probe], float)
    aerr = angle_error_deg(np.array([r[2] for r in probe]), np.array([r[1] for r in probe], float))
    lerr = np.abs(np.array([r[3] for r in probe]) - L)
    print(f"blur_probe renders (128x128, motion PSFs {sorted(set(L.astype(int).tolist()))} px): {len(probe)} frames")
    print(f"all:        angle MAE {aerr.mean():6.2f} deg   length MAE {lerr.mean():6.2f} px   "
          f"median relative length error {np.median(lerr / L) * 100:5.1f} %")
    for length in sorted(set(L.tolist())):
        m = L == length
        print(f"L = {length:4.1f} px: angle MAE {aerr[m].mean():6.2f} deg   length MAE {lerr[m].mean():6.2f} px  (n {m.sum()})")
    rows = evaluate_grid()
    L = np.array([r[1] for r in rows], float)
    A = np.array([r[2] for r in rows], float)
    ea = np.array([r[3] for r in rows])
    el = np.array([r[4] for r in rows])
    aerr = angle_error_deg(ea, A)
    lerr = np.abs(el - L)
    print(f"{len(rows)} blurred photographs ({', '.join(PHOTOS)}), lengths {LENGTHS[0]}-{LENGTHS[-1]} px")
    print(f"all:        angle MAE {aerr.mean():6.2f} deg   length MAE {lerr.mean():6.2f} px   "
          f"median relative length error {np.median(lerr / L) * 100:5.1f} %")
    for length in LENGTHS:
        m = L == length
        print(f"L = {length:2d} px:  angle MAE {aerr[m].mean():6.2f} deg   length MAE {lerr[m].mean():6.2f} px   "
              f"mean relative {np.mean(lerr[m] / length) * 100:6.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())
