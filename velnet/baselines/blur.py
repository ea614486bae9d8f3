"""Classical linear-motion blur estimation from one image, with no learning.

A uniform linear blur of length L px multiplies the spectrum by a sinc whose zeros
repeat every N/L along the blur direction, so the log spectrum ripples and its
inverse transform, the cepstrum, has a pair of negative peaks at +-L along the
blur direction. We window the image (Hann) against edge effects, take the 2-D
cepstrum of the log power spectrum, and search it along every direction for the
deepest trough: its direction is the blur angle, its radius the length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from data_tools.metrics import to_gray_255

from . import check_image_size


@dataclass
class BlurEstimate:
    """Estimated PSF: angle (deg, CCW from the x-axis, period 180), length (px), confidence (trough z-score)."""

    angle_deg: float
    length_px: float
    confidence: float


def cepstrum(gray: np.ndarray) -> np.ndarray:
    """Centred real cepstrum (H, W) of a Hann-windowed grey image: ifft2(log |fft2|)."""
    g = gray - gray.mean()
    h, w = g.shape
    win = np.outer(np.hanning(h), np.hanning(w))
    spec = np.abs(np.fft.fft2(g * win))
    logs = np.log(spec + 1e-3 * spec.mean() + 1e-12)
    return np.fft.fftshift(np.real(np.fft.ifft2(logs)))


def estimate_linear_blur(image: np.ndarray, min_length_px: float = 3.0, max_length_px: float | None = None,
                         angle_step_deg: float = 0.5) -> BlurEstimate:
    """Angle and length of a uniform linear motion blur in an (H, W[, C]) image."""
    gray = to_gray_255(image)
    h, w = gray.shape
    check_image_size(w, h, "blur estimation")
    if not np.isfinite(gray).all() or gray.std() < 0.5:
        raise ValueError("no blur can be estimated: the image is flat (no texture for a spectrum to read)")
    n = min(h, w)
    # Square crop keeps the cepstrum's radial scale the same in every direction.
    y0, x0 = (h - n) // 2, (w - n) // 2
    c = cepstrum(gray[y0:y0 + n, x0:x0 + n])
    c = ndimage.gaussian_filter(c, 0.6)
    cy = cx = n // 2
    rmax = max_length_px or n / 3
    radii = np.arange(min_length_px, rmax, 0.25)
    angles = np.arange(0, 180, angle_step_deg)
    a = np.radians(angles)[:, None]
    xs = cx + radii[None, :] * np.cos(a)
    ys = cy - radii[None, :] * np.sin(a)  # rows grow downwards; angles are counter-clockwise
    vals = ndimage.map_coordinates(c, [ys.ravel(), xs.ravel()], order=1, mode="nearest").reshape(xs.shape)
    # Compare each radius with the typical cepstrum level at that radius (the image's own content).
    ring_mean = vals.mean(axis=0, keepdims=True)
    ring_std = vals.std(axis=0, keepdims=True) + 1e-12
    z = (vals - ring_mean) / ring_std
    i, j_deep = np.unravel_index(np.argmin(z), z.shape)
    # Troughs repeat at L, 2L, 3L...: along the found direction take the first one nearly as deep as the deepest.
    prof = z[i]
    minima = [k for k in range(1, len(prof) - 1) if prof[k] <= prof[k - 1] and prof[k] <= prof[k + 1]]
    strong = [k for k in minima if prof[k] <= 0.6 * prof[j_deep]]
    j = strong[0] if strong else j_deep
    r = radii[j]
    if 0 < j < len(radii) - 1:
        # Sub-sample refinement with a parabola through the trough.
        y1, y2, y3 = vals[i, j - 1], vals[i, j], vals[i, j + 1]
        den = y1 - 2 * y2 + y3
        if den > 1e-12:
            r += 0.25 * float(np.clip(0.5 * (y1 - y3) / den, -1, 1))
    return BlurEstimate(angle_deg=float(angles[i]), length_px=float(r), confidence=float(-prof[j]))


def physics_speed_mps(length_px, depth_m: float, focal_px: float, exposure_s):
    """speed = blur length x depth / (focal length x exposure), NaN without exposure; scalars or arrays (N,)."""
    length, exposure = np.asarray(length_px, np.float64), np.asarray(exposure_s, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.where(exposure > 0, length * depth_m / (focal_px * exposure), np.nan)
    return float(v) if v.ndim == 0 else v


def fit_depth_constant(lengths_px: np.ndarray, speeds_mps: np.ndarray, focal_px: float,
                       exposure_s: np.ndarray) -> float:
    """The study's assumption (features at one average distance) as a constant fitted on training frames.

    depth = speed * focal * exposure / length, taken as the median over frames with a usable estimate.
    """
    L = np.asarray(lengths_px, float)
    d = np.asarray(speeds_mps, float) * focal_px * np.asarray(exposure_s, float) / np.where(L > 0, L, np.nan)
    d = d[np.isfinite(d) & (d > 0)]
    return float(np.median(d)) if len(d) else float("nan")
