"""Image blur metrics: the study's gradient metric (Table 1)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage


def to_gray_255(image: np.ndarray) -> np.ndarray:
    """(H, W[, C]) image, uint8 or float in [0, 1] or [0, 255], to float grey in [0, 255]."""
    img = np.asarray(image)
    if img.dtype == np.uint8:
        img = img.astype(np.float64)
    elif img.dtype == np.uint16:
        img = img.astype(np.float64) / 257.0
    else:
        img = img.astype(np.float64)
        if img.size and img.max() <= 1.0:
            img = img * 255.0
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = img[:, :, :3]
        img = img[:, :, :3] @ np.array([0.299, 0.587, 0.114]) if img.shape[2] >= 3 else img[:, :, 0]
    return img


def gradient_magnitude(image: np.ndarray) -> np.ndarray:
    """Sobel gradient magnitude (H, W) of a grey [0, 255] version of the image."""
    g = to_gray_255(image)
    gx = ndimage.sobel(g, axis=1, mode="reflect")
    gy = ndimage.sobel(g, axis=0, mode="reflect")
    return np.hypot(gx, gy)


def gradient_blur_metric(image: np.ndarray, top_fraction: float = 0.001) -> float:
    """Median of the top 0.1 % Sobel gradient magnitudes: lower means blurrier (the study's Table 1)."""
    mag = gradient_magnitude(image).ravel()
    if mag.size == 0:
        raise ValueError("empty image")
    k = max(1, int(round(mag.size * top_fraction)))
    top = np.partition(mag, mag.size - k)[mag.size - k:]
    return float(np.median(top))
