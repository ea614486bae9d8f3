"""The camera after the lens opening: optics MTF, colour filter array, sensor electrons, auto exposure, tone, JPEG.

The ray caster gives linear scene radiance averaged over the exposure. A real camera then blurs it by
its lens and pixel aperture, samples one colour per pixel through a Bayer filter, turns the light it
collected during the exposure into electrons (Poisson shot noise, Gaussian read noise, a full well that
clips), amplifies and digitises them, demosaics, applies a tone curve and may compress. Every part is a
render key that is off in the clean presets, so their frames stay byte for byte what they were.

Levels: `signal` is linear light scaled so that 1.0 is the sensor's white at gain 1 (the full well with
the photon sensor); the display image is the tone curve of it, in [0, 1].
"""

from __future__ import annotations

import io

import numpy as np
from scipy import ndimage

CFAS = ("none", "bayer_rggb")
DEMOSAICS = ("bilinear", "edge_aware")
SENSORS = ("simple", "photon")
TONES = ("gamma", "srgb")
# The radiance-to-signal factor of the renderer's sensor: the shaded scene's mean sits near mid-grey.
SIGNAL_SCALE = 1.6


def lens_mtf(signal: np.ndarray, sigma_px: float) -> np.ndarray:
    """Linear light (H, W[, C]) blurred by a Gaussian lens-and-pixel PSF of sigma_px pixels (0: unchanged)."""
    if sigma_px <= 0:
        return signal
    sig = (sigma_px, sigma_px) + (0.0,) * (signal.ndim - 2)
    return ndimage.gaussian_filter(signal, sig, mode="reflect", truncate=4.0)


def mosaic_rggb(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) -> (H, W): the one colour each pixel of an RGGB Bayer sensor sees (R at row 0, column 0)."""
    raw = rgb[..., 1].copy()
    raw[0::2, 0::2] = rgb[0::2, 0::2, 0]
    raw[1::2, 1::2] = rgb[1::2, 1::2, 2]
    return raw


def demosaic_rggb(raw: np.ndarray, method: str = "bilinear") -> np.ndarray:
    """(H, W) RGGB mosaic in [0, 1] -> (H, W, 3) by OpenCV (bilinear, or its edge-aware variant), on 16 bits."""
    import cv2

    dn = np.clip(np.round(np.asarray(raw, np.float64) * 65535.0), 0, 65535).astype(np.uint16)
    # OpenCV names Bayer layouts by the second row's pattern: its "BG" code reads an RGGB sensor.
    code = cv2.COLOR_BayerBG2RGB_EA if method == "edge_aware" else cv2.COLOR_BayerBG2RGB
    return cv2.cvtColor(dn, code).astype(np.float64) / 65535.0


def simple_sensor(signal: np.ndarray, gain: float, read_noise: float, shot_noise: float,
                  rng: np.random.Generator) -> np.ndarray:
    """The clean presets' sensor: noise in signal units that does not depend on the exposure, clipped to [0, 1]."""
    sigma = gain * np.sqrt(read_noise ** 2 + shot_noise * signal / gain)
    return np.clip(signal + sigma * rng.standard_normal(signal.shape), 0, 1)


def photon_sensor(signal_per_s: np.ndarray, exposure_s: float, gain: float, full_well_e: float, read_noise_e: float,
                  adc_bits: int, rng: np.random.Generator) -> np.ndarray:
    """Light collected over an exposure -> digitised linear signal in [0, 1].

    signal_per_s: the signal (1 = full well) the light would give in one second. Electrons are Poisson with
    mean signal_per_s x exposure_s x full_well_e, plus Gaussian read noise (electrons), clipped at the full
    well; the analog gain multiplies them before an adc_bits converter whose top code is the full well at
    gain 1. A shorter exposure at the same light collects fewer electrons, so after gain it is noisier.
    """
    mean_e = np.clip(signal_per_s, 0, None) * (exposure_s * full_well_e)
    electrons = rng.poisson(mean_e).astype(np.float64) + read_noise_e * rng.standard_normal(mean_e.shape)
    electrons = np.clip(electrons, 0, full_well_e)
    levels = 2 ** adc_bits - 1
    return np.clip(np.round(electrons * gain / full_well_e * levels), 0, levels) / levels


def auto_exposure(mean_signal_per_s: float, target: float, exposure_min_s: float, exposure_max_s: float,
                  max_gain: float) -> tuple[float, float]:
    """(exposure_s, gain) that bring a scene of mean_signal_per_s to the target mean level, exposure first.

    As a camera's auto exposure: the longest exposure in range that does not overshoot the target, then
    analog gain (1..max_gain) for what the exposure could not give. A dark scene ends at the longest
    exposure and more gain (noisier); a bright one at a shorter exposure and gain 1.
    """
    need = target / max(mean_signal_per_s, 1e-12)  # exposure x gain
    exposure = min(max(need, exposure_min_s), exposure_max_s)
    return exposure, min(max(need / exposure, 1.0), max_gain)


def tone_curve(linear: np.ndarray, tone: str = "gamma") -> np.ndarray:
    """Linear [0, 1] -> display [0, 1]: a 1/2.2 power (the clean presets) or the sRGB curve."""
    if tone == "srgb":
        x = np.clip(linear, 0, 1)
        return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return linear ** (1 / 2.2)


def jpeg_roundtrip(image: np.ndarray, quality: int) -> np.ndarray:
    """uint8 (H, W, 3) -> the same image JPEG-compressed at `quality` (1-95) and decoded (Pillow, 4:2:0)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="JPEG", quality=int(quality), subsampling=2, optimize=False)
    buf.seek(0)
    with Image.open(buf) as im:
        return np.asarray(im.convert("RGB"))


def edge_width_px(profile: np.ndarray) -> float:
    """10-90 % rise distance (px) of a monotone edge profile, by linear interpolation between samples."""
    p = np.asarray(profile, float)
    lo, hi = p.min(), p.max()
    x = np.arange(len(p), dtype=float)
    q = (p - lo) / max(hi - lo, 1e-12)
    if q[0] > q[-1]:
        q = q[::-1]
    return float(np.interp(0.9, q, x) - np.interp(0.1, q, x))


# A Gaussian edge's 10-90 % width is 2 x 1.2816 sigma (the normal quantiles at 0.1 and 0.9).
GAUSS_EDGE_WIDTH_PER_SIGMA = 2 * 1.2815515655446004
