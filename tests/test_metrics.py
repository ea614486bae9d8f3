"""Tests of the gradient blur metric."""

import numpy as np
from skimage import data

from data_tools.metrics import gradient_blur_metric
from data_tools.psf import convolve_image, linear_motion_psf


def test_metric_falls_with_blur_on_a_photo():
    img = data.astronaut().astype(np.float64)
    values = [gradient_blur_metric(convolve_image(img, linear_motion_psf(L, 20)).clip(0, 255).astype(np.uint8))
              for L in (1, 5, 15, 35)]
    assert all(a > b for a, b in zip(values, values[1:])), values


def test_metric_scale_and_formats():
    img = data.camera()
    m8 = gradient_blur_metric(img)
    mf = gradient_blur_metric(img.astype(np.float64) / 255.0)
    assert abs(m8 - mf) < 1e-6 * m8
    assert gradient_blur_metric(np.zeros((32, 32), np.uint8)) == 0.0
