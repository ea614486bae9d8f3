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


def main(argv=None) -> int:
    """Print the accuracy table."""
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
