"""Tests of the camera stage: lens MTF, Bayer filter and demosaicing, sensor noise, auto exposure, presets."""

import numpy as np
import pytest

from data_tools.config import ConfigError
from data_tools.exposure import camera_stage, render_frame, sequence_context
from data_tools.imaging import (
    GAUSS_EDGE_WIDTH_PER_SIGMA,
    auto_exposure,
    demosaic_rggb,
    edge_width_px,
    jpeg_roundtrip,
    lens_mtf,
    mosaic_rggb,
    photon_sensor,
    tone_curve,
)
from data_tools.presets import preset_config

SMALL = {"width": 64, "height": 64, "n_sequences": 1, "frames_per_sequence": 4, "seed": 3,
         "scene_classes": ("residential",)}


def _step(n: int = 64) -> np.ndarray:
    """(n, n) linear image: 0.2 left of the middle column boundary, 0.8 right of it."""
    img = np.full((n, n), 0.2)
    img[:, n // 2:] = 0.8
    return img


@pytest.mark.parametrize("sigma", [1.0, 2.0, 4.0])
def test_edge_width_grows_with_lens_sigma_as_the_gaussian_says(sigma):
    width = edge_width_px(lens_mtf(_step(), sigma)[32])
    assert width == pytest.approx(GAUSS_EDGE_WIDTH_PER_SIGMA * sigma, rel=0.04, abs=0.1)
    assert lens_mtf(_step(), 0.0) is not None and edge_width_px(_step()[32]) <= 1.0  # no lens: a one-pixel step


def test_bayer_mosaic_keeps_a_flat_colour_and_a_grey_edge_stays_grey():
    rgb = np.broadcast_to(np.array([0.6, 0.3, 0.1]), (16, 16, 3)).copy()
    raw = mosaic_rggb(rgb)
    assert raw[0, 0] == 0.6 and raw[0, 1] == 0.3 and raw[1, 0] == 0.3 and raw[1, 1] == 0.1  # R G / G B
    for method in ("bilinear", "edge_aware"):
        np.testing.assert_allclose(demosaic_rggb(raw, method)[2:-2, 2:-2], rgb[2:-2, 2:-2], atol=2e-5)
    # A grey edge: bilinear demosaicing interpolates R and B across it, so a hard edge fringes by half its
    # contrast; the lens is the camera's anti-aliasing filter: from sigma 1 px the fringes stay under 10 %
    # of the contrast (0.6), and they shrink as the lens blurs more.
    fringes = []
    for sigma in (0.0, 0.5, 1.0, 1.5):
        grey = np.repeat(lens_mtf(_step(), sigma)[..., None], 3, axis=2)
        out = demosaic_rggb(mosaic_rggb(grey), "bilinear")[2:-2, 2:-2]
        fringes.append(float(np.abs(out - out[..., 1:2]).max()))
    assert fringes[0] == pytest.approx(0.3, abs=0.01) and all(np.diff(fringes) < 0), fringes
    assert fringes[2] <= 0.10 * 0.6, fringes


def test_flat_patch_noise_follows_shot_and_read_noise_at_two_exposures():
    full_well, read_e, bits = 10000.0, 10.0, 12
    level_per_s = np.full((256, 256), 200.0)  # 0.2 of the full well in 1 ms
    variances = {}
    for exposure_s, gain in ((0.001, 1.0), (0.00025, 4.0)):
        out = photon_sensor(level_per_s, exposure_s, gain, full_well, read_e, bits, np.random.default_rng(0))
        mean_e = 200.0 * exposure_s * full_well
        expected = (gain / full_well) ** 2 * (mean_e + read_e ** 2) + (1 / (2 ** bits - 1)) ** 2 / 12
        assert out.mean() == pytest.approx(0.2, rel=0.01)  # the same level after gain
        assert out.var() == pytest.approx(expected, rel=0.05)
        variances[exposure_s] = out.var()
    assert variances[0.00025] > 3.5 * variances[0.001]  # a quarter of the light, four times the gain


def test_auto_exposure_holds_the_mean_level_of_a_dark_and_a_bright_scene():
    rng = np.random.default_rng(1)
    texture = rng.uniform(0.2, 1.8, (128, 128))
    used = {}
    for name, level_per_s in (("dark", 20.0), ("bright", 1000.0)):
        scene = texture * level_per_s  # signal per second, mean level_per_s
        exposure_s, gain = auto_exposure(float(scene.mean()), 0.18, 0.0001, 0.002, 8.0)
        out = photon_sensor(scene, exposure_s, gain, 10000.0, 10.0, 12, np.random.default_rng(2))
        assert out.mean() == pytest.approx(0.18, rel=0.10), name
        used[name] = (exposure_s, gain)
    assert used["dark"][0] == 0.002 and used["dark"][1] > 4.0  # longest exposure, then gain
    assert used["bright"][0] < 0.0002 and used["bright"][1] == 1.0  # a short exposure, no gain


def test_kitti_camera_frames_meter_day_and_dusk_to_the_target_level():
    levels, exposures = {}, {}
    for ill in ("day", "dusk"):
        cfg = preset_config("kitti_camera", {**SMALL, "illumination": ill})
        img, row = render_frame(cfg, sequence_context(cfg, 0), 3)
        display = img.astype(float) / 255.0
        linear = np.where(display <= 0.04045, display / 12.92, ((display + 0.055) / 1.055) ** 2.4)
        levels[ill], exposures[ill] = float(linear.mean()), row["exposure_s"]
        assert cfg.exposure_min_s <= row["exposure_s"] <= cfg.exposure_max_s
    assert exposures["dusk"] > exposures["day"]
    for ill, level in levels.items():
        assert level == pytest.approx(0.18, rel=0.10), (ill, levels)


def test_light_spread_moves_auto_exposure_and_no_other_draw():
    """Each sequence's light is its own draw: exposures spread, the level stays, speeds and poses do not move."""
    base = {**SMALL, "n_sequences": 8, "scene_classes": ("residential", "highway"), "light_per_s": 18.6,
            "exposure_min_s": 0.004, "exposure_max_s": 0.036}
    rows = {}
    for spread in (1.0, 3.0):
        cfg = preset_config("kitti_camera", {**base, "light_spread": spread})
        rows[spread] = []
        for seq in range(8):
            ctx = sequence_context(cfg, seq)
            img, row = render_frame(cfg, ctx, 1)
            display = img.astype(float) / 255.0
            linear = np.where(display <= 0.04045, display / 12.92, ((display + 0.055) / 1.055) ** 2.4)
            rows[spread].append((row, ctx.light_per_s, float(linear.mean())))
    for (a, light_a, _), (b, light_b, level) in zip(rows[1.0], rows[3.0]):
        assert light_a == 18.6 and 18.6 / 3 <= light_b <= 18.6 * 3 and "light_per_s" not in a
        assert b["light_per_s"] == light_b
        for k in ("speed_mps", "vx_mps", "vz_mps", "e03", "e23", "scene_class"):
            assert a[k] == b[k], k
        # auto exposure answers the light: exposure x light is the same where neither end of the range binds
        if 0.004 < b["exposure_s"] < 0.036 and 0.004 < a["exposure_s"] < 0.036:
            assert b["exposure_s"] * light_b == pytest.approx(a["exposure_s"] * light_a, rel=0.15)
            assert level == pytest.approx(0.18, rel=0.10)
    exposures = [r["exposure_s"] for r, _, _ in rows[3.0]]
    assert max(exposures) / min(exposures) > 2.0
    with pytest.raises(ConfigError, match="light_spread"):
        preset_config("blurred", {"light_spread": 2.0})


def test_a_still_exposure_through_the_camera_pairs_with_its_moving_twin():
    still = {"global_speed_mps": (0.0, 0.0), "context_coupling": 0.0}
    a, ra = render_frame(*_ctx("kitti_camera", **still))
    b, rb = render_frame(*_ctx("kitti_camera", blur_speed_scale=0.0, **still))
    assert ra["speed_mps"] == 0.0 and ra["exposure_s"] == rb["exposure_s"] > 0
    np.testing.assert_array_equal(a, b)  # zero speed: the blurred frame is its sharp twin, noise and all
    # At KITTI's 2 ms and 64 px the blur is under a pixel (no sub-frames): hold auto exposure at 12 ms here.
    fast = {"global_speed_mps": (25.0, 25.0), "context_coupling": 0.0, "speed_variation": 0.0,
            "exposure_min_s": 0.012, "exposure_max_s": 0.012}
    moving, rm = render_frame(*_ctx("kitti_camera", **fast))
    frozen, rf = render_frame(*_ctx("kitti_camera", blur_speed_scale=0.0, **fast))
    assert rm["exposure_s"] == rf["exposure_s"] == 0.012 and rf["blur_speed_mps"] == 0.0 and rm["n_subframes"] > 1
    assert np.abs(moving.astype(float) - frozen.astype(float)).mean() > 0.5  # the blur, same noise


def _ctx(preset, **over):
    """(cfg, sequence 0, frame 3) of a preset with overrides, for render_frame."""
    cfg = preset_config(preset, {**SMALL, **over})
    return cfg, sequence_context(cfg, 0), 3


def test_default_camera_keys_are_the_clean_sensor_operation_for_operation():
    cfg = preset_config("dusk", SMALL)
    radiance = np.random.default_rng(4).uniform(0, 1, (16, 16, 3)).astype(np.float32)
    wb = np.array((1.25, 1.0, 0.75))
    signal = np.clip(radiance.astype(np.float64) * 1.6 * cfg.gain * wb, 0, None)
    sigma = cfg.gain * np.sqrt(cfg.read_noise ** 2 + cfg.shot_noise * signal / cfg.gain)
    expected = np.clip(signal + sigma * np.random.default_rng(5).standard_normal(signal.shape), 0, 1) ** (1 / 2.2)
    np.testing.assert_array_equal(camera_stage(radiance, cfg, np.random.default_rng(5)), expected)


def test_tone_curves_and_jpeg():
    x = np.linspace(0, 1, 101)
    srgb = tone_curve(x, "srgb")
    assert srgb[0] == 0 and srgb[-1] == pytest.approx(1.0) and np.all(np.diff(srgb) > 0)
    assert tone_curve(np.array([0.18]), "gamma")[0] == pytest.approx(0.18 ** (1 / 2.2))
    img = (np.random.default_rng(6).uniform(0, 255, (32, 32, 3))).astype(np.uint8)
    a, b = jpeg_roundtrip(img, 50), jpeg_roundtrip(img, 50)
    assert a.shape == img.shape and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)  # deterministic
    assert np.abs(a.astype(int) - img).mean() > 1.0  # and lossy


@pytest.mark.parametrize("over, key", [
    ({"sensor": "photon", "exposure_s": 0.0}, "sensor"),
    ({"cfa": "xtrans"}, "cfa"),
    ({"tone": "log"}, "tone"),
    ({"lens_sigma_px": -1.0}, "lens_sigma_px"),
    ({"jpeg_quality": 120}, "jpeg_quality"),
    ({"exposure_min_s": 0.01, "exposure_max_s": 0.002}, "exposure_max_s"),
])
def test_bad_camera_keys_are_refused_by_name(over, key):
    with pytest.raises(ConfigError, match=key):
        preset_config("blurred", over)
