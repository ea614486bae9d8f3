"""Tests of the linear-motion and Gaussian PSFs (the study's eq. 2)."""

import math

import numpy as np
import pytest
from skimage import data

from data_tools.psf import convolve_image, gaussian_psf, linear_motion_psf


def _moments(k):
    """Centroid (x, y_row) and the principal-axis angle (deg, CCW from x, rows down) of a kernel."""
    ys, xs = np.mgrid[: k.shape[0], : k.shape[1]]
    cx, cy = (k * xs).sum(), (k * ys).sum()
    dx, dy = xs - cx, -(ys - cy)  # dy up
    cxx, cyy, cxy = (k * dx * dx).sum(), (k * dy * dy).sum(), (k * dx * dy).sum()
    angle = 0.5 * math.degrees(math.atan2(2 * cxy, cxx - cyy)) % 180
    evals = np.linalg.eigvalsh(np.array([[cxx, cxy], [cxy, cyy]]))
    return cx, cy, angle, evals


@pytest.mark.parametrize("length", [2.0, 5.0, 9.5, 17.0, 30.0, 55.0])
@pytest.mark.parametrize("angle", [0.0, 10.0, 33.0, 45.0, 90.0, 127.0, 179.0])
def test_motion_psf_normalised_centred_oriented(length, angle):
    k = linear_motion_psf(length, angle)
    assert k.shape[0] == k.shape[1] and k.shape[0] % 2 == 1
    assert k.min() >= 0
    assert k.sum() == pytest.approx(1.0, abs=1e-12)
    c = k.shape[0] // 2
    cx, cy, a, evals = _moments(k)
    assert cx == pytest.approx(c, abs=1e-9) and cy == pytest.approx(c, abs=1e-9)
    diff = min(abs(a - angle % 180), 180 - abs(a - angle % 180))
    # A 2-px kernel is barely longer than it is wide; its axis is only roughly defined.
    assert diff < (1.0 if length >= 5 else 6.0), (a, angle)
    # Extent: the support along the axis spans `length` pixels (plus the anti-aliasing footprint).
    ys, xs = np.nonzero(k > 1e-9)
    t = (xs - c) * math.cos(math.radians(angle)) - (ys - c) * math.sin(math.radians(angle))
    assert length - 1 <= t.max() - t.min() + 1 <= length + 3
    # The mass is spread evenly: its along-axis variance is that of L equally weighted taps.
    expected_var = (length ** 2 - 1) / 12
    assert evals[1] == pytest.approx(expected_var, rel=0.12, abs=0.3)


def test_horizontal_integer_length_matches_fspecial():
    k = linear_motion_psf(9, 0)
    c = k.shape[0] // 2
    np.testing.assert_allclose(k[c, c - 4: c + 5], np.full(9, 1 / 9), atol=1e-12)
    assert k.sum() - k[c].sum() < 1e-12


def test_length_one_is_identity():
    img = data.camera().astype(np.float64)
    for angle in (0.0, 37.0, 90.0):
        k = linear_motion_psf(1.0, angle)
        np.testing.assert_allclose(convolve_image(img, k), img)
    np.testing.assert_allclose(convolve_image(img, gaussian_psf(0.0)), img)


def test_motion_blur_does_not_shift_image():
    img = data.camera().astype(np.float64)
    blurred = convolve_image(img, linear_motion_psf(15, 30))
    # Cross-correlation peak at zero offset: no translation.
    f = np.fft.fft2(img - img.mean())
    g = np.fft.fft2(blurred - blurred.mean())
    xc = np.real(np.fft.ifft2(f * np.conj(g)))
    peak = np.unravel_index(np.argmax(xc), xc.shape)
    assert peak == (0, 0)


def test_gaussian_psf():
    k = gaussian_psf(2.0)
    assert k.shape == (13, 13) and k.sum() == pytest.approx(1.0)
    _, _, _, evals = _moments(k)
    assert np.sqrt(evals) == pytest.approx([2.0, 2.0], rel=0.02)


def test_bad_psf_arguments():
    with pytest.raises(ValueError):
        linear_motion_psf(-1, 0)
    with pytest.raises(ValueError):
        linear_motion_psf(float("nan"), 0)
    with pytest.raises(ValueError):
        gaussian_psf(-0.5)
