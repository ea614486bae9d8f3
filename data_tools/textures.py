"""Surface textures: scikit-image's bundled photographs plus procedural noise, with mip levels."""

from __future__ import annotations

import functools

import numpy as np
from scipy import ndimage

TEXTURE_SIZE = 256
MIP_LEVELS = 6
TEXTURE_NAMES = ("brick", "grass", "gravel", "noise", "noise_fine", "asphalt")


def _value_noise(rng: np.random.Generator, size: int, octaves: int, base: int) -> np.ndarray:
    """Tileable fractal value noise (size, size) with zero mean and unit std."""
    out = np.zeros((size, size))
    amp = 1.0
    for o in range(octaves):
        cells = base * 2 ** o
        if cells > size:
            break
        grid = rng.standard_normal((cells, cells))
        zoom = ndimage.zoom(np.tile(grid, (3, 3)), size / cells, order=3, mode="grid-wrap")
        out += amp * zoom[size:2 * size, size:2 * size]
        amp *= 0.55
    return (out - out.mean()) / (out.std() + 1e-9)


def _photo(name: str) -> np.ndarray:
    """A bundled scikit-image photograph as grey float (TEXTURE_SIZE, TEXTURE_SIZE), zero mean unit std."""
    from skimage import data, transform

    img = getattr(data, name)().astype(np.float64)
    if img.ndim == 3:
        img = img[..., :3].mean(axis=2)
    img = transform.resize(img, (TEXTURE_SIZE, TEXTURE_SIZE), anti_aliasing=True)
    return (img - img.mean()) / (img.std() + 1e-9)


@functools.lru_cache(maxsize=1)
def texture_bank() -> np.ndarray:
    """Multiplicative detail maps (MIP_LEVELS, K, S, S) float32 with mean 1; level l is blurred by 2**l texels."""
    rng = np.random.default_rng(1234)
    detail = {
        "brick": 0.45 * _photo("brick"),
        "grass": 0.40 * _photo("grass"),
        "gravel": 0.35 * _photo("gravel"),
        "noise": 0.15 * _value_noise(rng, TEXTURE_SIZE, 6, 4),
        "noise_fine": 0.30 * _value_noise(rng, TEXTURE_SIZE, 5, 16),
        # Asphalt: aggregate (the gravel photograph) at full contrast over fine and patchy wear.
        "asphalt": 0.55 * _photo("gravel") + 0.25 * _value_noise(rng, TEXTURE_SIZE, 4, 32)
        + 0.15 * _value_noise(rng, TEXTURE_SIZE, 3, 4),
    }
    base = np.stack([1.0 + np.clip(detail[n], -2.2, 2.2) * 1.0 for n in TEXTURE_NAMES])
    base = np.clip(base, 0.05, None)
    levels = [base]
    for lvl in range(1, MIP_LEVELS):
        sigma = 0.5 * 2 ** lvl
        levels.append(np.stack([ndimage.gaussian_filter(b, sigma, mode="wrap") for b in base]))
    return np.stack(levels).astype(np.float32)


def texture_index(name: str) -> int:
    """Index of a named texture in the bank."""
    return TEXTURE_NAMES.index(name)
