"""Tests of the blind (texture-unknown) model of a blurred ground (data_tools.whittle), its bound (`velnet bound
--blind`) and its maximum-likelihood reader (velnet.baselines.whittle_blur)."""

import math

import numpy as np
import pandas as pd
import pytest

from data_tools.camera import Camera
from data_tools.presets import preset_config
from data_tools.render import render_dataset
from data_tools.whittle import Profile, fisher_matrix, frequencies, ground_patches, profiled_information, spectrum
from velnet.baselines.whittle_blur import speed_from_profile
from velnet.cli import main


def _one_d(n=512):
    """The bins f != 0 of a 1-D signal of n samples as the module's arrays: |f| (n,), f.u (1, 1, n), mask."""
    f = np.fft.fftfreq(n)
    return np.abs(f), f[None, None, :], np.abs(f) > 0


@pytest.mark.parametrize("length_px", [3.3, 11.7])
def test_the_fisher_matrix_of_a_1d_box_blur_of_a_power_law_texture_has_its_closed_form(length_px):
    """Noise-free, d log lambda / dV = (2 pi x cot(pi x) - 2) / V at x = L f; the slope and amplitude derivatives are
    -log|f| and 1, so the profiled information is half the residual sum of squares of the first on the other two."""
    v = 5.0
    fabs, proj, mask = _one_d()
    g = np.array([[length_px / v]])  # px a m/s
    fm = fisher_matrix(v, 1.8, np.array([2.0]), np.array([1e-18]), fabs, proj, g, mask)
    x = length_px * np.fft.fftfreq(512)[mask]
    d_v = (2 * np.pi * x / np.tan(np.pi * x) - 2) / v
    assert fm[0, 0] == pytest.approx(0.5 * np.sum(d_v ** 2), rel=1e-6)
    design = np.stack([np.ones_like(x), -np.log(np.abs(np.fft.fftfreq(512)[mask]))], axis=1)
    resid = d_v - design @ np.linalg.lstsq(design, d_v, rcond=None)[0]
    assert profiled_information(fm) == pytest.approx(0.5 * np.sum(resid ** 2), rel=1e-6)
    assert profiled_information(fm) < fm[0, 0]  # not knowing the texture costs information


def test_more_noise_less_information_and_no_blur_none():
    """The information falls as the noise rises, and a frame that does not move says nothing of its speed."""
    cam = Camera.from_fov(64, 64, 80.0, exposure_s=0.036)
    pt = ground_patches(cam)
    assert len(pt) >= 2 and pt.u.shape == (len(pt), 16, 2) and (pt.px_per_mps > 0).all()
    fabs, proj, mask = frequencies(pt.size_px, pt.u)
    la = np.full(len(pt), math.log(3e3))
    info = [profiled_information(fisher_matrix(10.0, 2.0, la, np.full(len(pt), s2), fabs, proj, pt.px_per_mps, mask))
            for s2 in (1.0, 10.0, 100.0)]
    assert info[0] > info[1] > info[2] > 0
    assert ground_patches(Camera.from_fov(64, 64, 80.0, pitch_deg=-60.0)).__len__() == 0  # looking up: no ground


def test_the_blind_reader_reaches_the_bound_in_its_own_model():
    """Periodograms drawn from the Whittle model itself (exponential, f and -f one value): the ML reader's RMSE over
    20 frames is within 0.6-1.6 of the blind bound (it also fits the noise, which the bound is given)."""
    cam = Camera.from_fov(64, 64, 80.0, exposure_s=0.036)
    pt = ground_patches(cam)
    fabs, proj, mask = frequencies(pt.size_px, pt.u)
    v, beta, la, nv = 12.0, 2.0, np.full(len(pt), math.log(3e3)), np.full(len(pt), 4.0)
    lam = spectrum(v, beta, la, nv, fabs, proj, pt.px_per_mps)
    crb = 1 / math.sqrt(profiled_information(fisher_matrix(v, beta, la, nv, fabs, proj, pt.px_per_mps, mask)))
    n = pt.size_px
    neg = (-np.arange(n)) % n
    idx = np.arange(n * n).reshape(n, n)
    canon = idx <= idx[neg][:, neg]
    rng = np.random.default_rng(3)
    est = []
    for _ in range(20):
        e = rng.exponential(size=lam.shape)
        est.append(speed_from_profile(Profile(lam * np.where(canon, e, e[:, neg][:, :, neg]), pt)).speed_mps)
    assert all(s is not None for s in est)
    assert 0.6 < math.sqrt(np.mean((np.array(est) - v) ** 2)) / crb < 1.6


def test_a_frame_of_flat_grey_has_no_clear_maximum():
    cam = Camera.from_fov(64, 64, 80.0, exposure_s=0.036)
    pt = ground_patches(cam)
    rng = np.random.default_rng(0)
    white = 128 + 3 * rng.standard_normal((64, 64))  # noise alone: no texture to blur
    from data_tools.whittle import periodograms

    r = speed_from_profile(Profile(periodograms(white, pt), pt))
    assert r.speed_mps is None and "no clear maximum" in r.reason


@pytest.fixture(scope="module")
def blind_set(tmp_path_factory):
    """A 3-sequence x 1-frame blurred dataset at 48 px, coupling 0, 36 ms."""
    root = tmp_path_factory.mktemp("blind") / "d"
    cfg = preset_config("blurred", {"width": 48, "height": 48, "n_sequences": 3, "frames_per_sequence": 1,
                                    "context_coupling": 0.0, "exposure_s": 0.036, "split_fractions": (0.0, 0.0, 1.0)})
    render_dataset(cfg, root, progress=False)
    return root


def test_the_blind_bound_is_at_least_the_known_scene_bound_on_every_frame(blind_set, tmp_path):
    out = tmp_path / "b.csv"
    assert main(["bound", str(blind_set), "--out", str(out), "--blind", "--quiet"]) == 0
    t = pd.read_csv(out)
    assert {"crb_blind_mps", "crb_blind_rel"} <= set(t) and len(t) == 3
    assert t.crb_blind_mps.notna().all() and (t.crb_blind_mps >= t.crb_mps).all()
    assert np.allclose(t.crb_blind_rel, t.crb_blind_mps / t.blur_speed_mps)
    assert t.crb_grid_mps.isna().all()  # 48 px: under the ground-grid model's design height, an empty cell
