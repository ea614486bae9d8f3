"""Point spread functions: the study's linear motion PSF (eq. 2) and a Gaussian."""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage


def linear_motion_psf(length_px: float, angle_deg: float) -> np.ndarray:
    """Linear motion PSF (odd square, sums to 1, centred), as MATLAB's fspecial('motion').

    The blur covers `length_px` pixels along the direction `angle_deg`, measured
    counter-clockwise from the image x-axis (image rows grow downwards). Mass is a
    uniform segment between the end pixel centres, (L-1)/L of it, plus 1/(2L) at each
    end, splatted bilinearly: a horizontal integer L gives L taps of 1/L exactly, L <= 1
    gives the identity, and fractional lengths and any angle are anti-aliased.
    """
    if not math.isfinite(length_px) or length_px < 0:
        raise ValueError(f"length_px must be a finite non-negative number, got {length_px}")
    if not math.isfinite(angle_deg):
        raise ValueError(f"angle_deg must be finite, got {angle_deg}")
    half = max(float(length_px) - 1.0, 0.0) / 2.0
    radius = int(math.ceil(half)) + 1
    size = 2 * radius + 1
    kernel = np.zeros((size, size), dtype=np.float64)
    if half == 0.0:
        kernel[radius, radius] = 1.0
        return kernel
    L = float(length_px)
    n = max(2, int(math.ceil(32 * half)))
    # Midpoint samples of the uniform part, symmetric about 0 so the centroid is exact.
    t = (np.arange(n) + 0.5) / n * 2 * half - half
    w = np.full(n, (L - 1.0) / L / n)
    t = np.concatenate([t, [-half, half]])
    w = np.concatenate([w, [0.5 / L, 0.5 / L]])
    a = math.radians(angle_deg)
    x = radius + t * math.cos(a)
    y = radius - t * math.sin(a)
    x0 = np.floor(x).astype(int)
    y0 = np.floor(y).astype(int)
    fx = x - x0
    fy = y - y0
    for dx, dy, ww in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        np.add.at(kernel, (y0 + dy, x0 + dx), w * ww)
    kernel[kernel < 1e-12] = 0.0
    return kernel / kernel.sum()


def gaussian_psf(sigma_px: float) -> np.ndarray:
    """Isotropic Gaussian PSF (odd square of side 2*ceil(3 sigma)+1, sums to 1); sigma 0 is the identity."""
    if not math.isfinite(sigma_px) or sigma_px < 0:
        raise ValueError(f"sigma_px must be a finite non-negative number, got {sigma_px}")
    if sigma_px == 0:
        return np.ones((1, 1))
    r = int(math.ceil(3 * sigma_px))
    x = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-0.5 * (x / sigma_px) ** 2)
    k = np.outer(g, g)
    return k / k.sum()


def convolve_image(image: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Convolve an (H, W) or (H, W, C) float image with a 2-D kernel, reflecting at the borders."""
    img = np.asarray(image, dtype=np.float64)
    k = np.asarray(kernel, dtype=np.float64)
    if img.ndim == 3:
        k = k[:, :, None]
    return ndimage.convolve(img, k, mode="reflect")
