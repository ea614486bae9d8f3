"""Tests of the Cramér–Rao bound (data_tools.bound) and `velnet bound` (velnet.bound)."""

import json

import numpy as np
import pandas as pd
import pytest

from data_tools.bound import FrameModel, fisher_information, frame_bound, oracle_ml
from data_tools.exposure import sequence_context
from data_tools.presets import camera_at_exposure, preset_config
from data_tools.render import render_dataset
from velnet.cli import main


def _box_blurred_sinusoid(x, v, a, b, k, t_s, f_px, z_m, n):
    """a + b sin(k x) averaged over n equal slices of a box of length v t f / Z (the renderer's sampled exposure)."""
    length = v * t_s * f_px / z_m
    offsets = ((np.arange(n) + 0.5) / n - 0.5) * length
    return a + b * np.sin(k * (x[None] + offsets[:, None])).mean(axis=0)


@pytest.mark.parametrize("v", [5.0, 20.0])
def test_fisher_information_of_a_box_blurred_sinusoid_has_its_closed_form(v):
    """I(v) = sum_x (b sin(kx) (t f / Z) d/dL[sin(kL/2) / (kL/2)])^2 / sigma^2: the computed value within 2 %."""
    a, b, k, t_s, f_px, z_m, sigma = 100.0, 40.0, 0.7, 0.02, 38.0, 3.0, 2.0
    x = np.arange(256) + 0.5
    u = k * v * t_s * f_px / z_m / 2
    dsinc_du = (u * np.cos(u) - np.sin(u)) / u ** 2
    dmu_dv = b * np.sin(k * x) * dsinc_du * (k / 2) * (t_s * f_px / z_m)
    exact = float(np.sum(dmu_dv ** 2) / sigma ** 2)
    got = fisher_information(lambda s: _box_blurred_sinusoid(x, s, a, b, k, t_s, f_px, z_m, 2048),
                             np.full(x.shape, sigma ** 2), np.ones(x.shape, bool), v)
    assert exact > 0 and abs(got / exact - 1) < 0.02


def _camera_frame(seq=1, **over):
    """FrameModel of frame 1 of sequence seq: blurred at 64 px, kitti_camera's noise, a 36 ms exposure."""
    cfg = preset_config("blurred", {"width": 64, "height": 64, "n_sequences": 6, "frames_per_sequence": 3,
                                    **camera_at_exposure(0.036), **over})
    return FrameModel(cfg, sequence_context(cfg, seq), 1)


def test_the_oracle_reaches_the_bound_under_the_camera_noise():
    """ML with the scene known, over 100 draws, has an RMSE of 0.8-1.3 bounds on a frame of several px of blur."""
    model = _camera_frame(seq=4)
    b = frame_bound(model)
    assert model.blur_px >= 2 and 0 < b.crb_rel < 0.05
    est = oracle_ml(model, b, 100, np.random.default_rng(0))
    eff = np.sqrt(np.mean((est - b.blur_speed_mps) ** 2)) / b.crb_mps
    assert 0.8 <= eff <= 1.3, eff


def test_more_noise_a_looser_bound_and_no_exposure_none():
    quiet = frame_bound(_camera_frame())
    loud = frame_bound(_camera_frame(read_noise_e=200.0))
    assert loud.crb_mps > 1.5 * quiet.crb_mps
    still = frame_bound(FrameModel(*(lambda c: (c, sequence_context(c, 1), 1))(
        preset_config("sharp", {"width": 32, "height": 32, "n_sequences": 3, "frames_per_sequence": 2}))))
    assert still.crb_mps == np.inf and "no exposure" in still.reason


@pytest.fixture(scope="module")
def blurred_set(tmp_path_factory):
    """A 4-sequence x 2-frame kitti-camera dataset at 32 px (36 ms) with a sharp frame's dataset beside it."""
    root = tmp_path_factory.mktemp("bound")
    cfg = preset_config("blurred", {"width": 32, "height": 32, "n_sequences": 4, "frames_per_sequence": 2,
                                    **camera_at_exposure(0.036), "split_fractions": (0.0, 0.0, 1.0)})
    render_dataset(cfg, root / "d", progress=False)
    render_dataset(preset_config("sharp", {"width": 32, "height": 32, "n_sequences": 3, "frames_per_sequence": 1}),
                   root / "sharp", progress=False)
    return root


def test_bound_command_writes_a_deterministic_table(blurred_set, capsys):
    out1, out2 = blurred_set / "b1.csv", blurred_set / "b2.csv"
    for out, workers in ((out1, "1"), (out2, "2")):  # the same table whatever the worker count
        assert main(["bound", str(blurred_set / "d"), "--out", str(out), "--frames", "3", "--oracle-ml",
                     "--draws", "5", "--workers", workers]) == 0
    assert out1.read_bytes() == out2.read_bytes()
    t = pd.read_csv(out1)
    assert len(t) == 3 and {"crb_mps", "crb_rel", "fisher", "efficiency", "ml_bias_mps", "noise_model"} <= set(t)
    assert (t.crb_mps > 0).all() and "photon" in t.noise_model[0]
    assert "median CRB" in capsys.readouterr().out


def test_a_frame_without_exposure_is_an_empty_cell_with_its_reason(blurred_set):
    out = blurred_set / "sharp.csv"
    assert main(["bound", str(blurred_set / "sharp"), "--out", str(out), "--split", "all"]) == 0
    t = pd.read_csv(out)
    assert t.crb_mps.isna().all() and t.reason.str.contains("no exposure").all()
    assert "inf" not in out.read_text()


def test_bound_refuses_what_it_cannot_bound(blurred_set, tmp_path, capsys):
    cases = [(tmp_path / "nothing", "not a velnet dataset folder")]
    no_manifest = tmp_path / "nm"
    no_manifest.mkdir()
    (no_manifest / "labels.csv").write_text((blurred_set / "d" / "labels.csv").read_text())
    cases.append((no_manifest, "no manifest.json"))
    imported = tmp_path / "imp"
    imported.mkdir()
    (imported / "labels.csv").write_text((blurred_set / "d" / "labels.csv").read_text())
    manifest = json.loads((blurred_set / "d" / "manifest.json").read_text())
    (imported / "manifest.json").write_text(json.dumps({**manifest, "source": "kitti"}))
    cases.append((imported, "imported dataset"))
    for path, needle in cases:
        assert main(["bound", str(path), "--out", str(tmp_path / "o.csv")]) == 2
        err = capsys.readouterr().err
        assert needle in err and len(err.strip().splitlines()) == 1
    assert main(["bound", str(blurred_set / "d"), "--out", str(blurred_set / "d")]) == 2
    assert "folder" in capsys.readouterr().err


def test_the_six_axis_bound_of_a_hand_held_frame():
    """The 6x6 Fisher matrix is symmetric positive definite, and an axis bounded with the other five unknown is no
    tighter than with them known (1 / sqrt(F_kk))."""
    from data_tools.ego_bound import ego_fisher

    cfg = preset_config("handheld", {"width": 32, "height": 32, "n_sequences": 3, "frames_per_sequence": 2})
    info, crb = ego_fisher(FrameModel(cfg, sequence_context(cfg, 0), 1))
    np.testing.assert_allclose(info, info.T, rtol=1e-9, atol=1e-9 * np.abs(info).max())
    assert np.linalg.eigvalsh(info).min() > 0
    known = 1 / np.sqrt(np.diag(info))
    known[3:] = np.degrees(known[3:])
    assert np.all(crb >= known * (1 - 1e-9)) and np.all(np.isfinite(crb))


def _handheld_frame(**over):
    """Frame 1 of sequence 0 of a 32 px hand-held render (its config overridden by over)."""
    cfg = preset_config("handheld", {"width": 32, "height": 32, "n_sequences": 3, "frames_per_sequence": 2, **over})
    return FrameModel(cfg, sequence_context(cfg, 0), 1)


def test_a_global_shutter_frame_without_translation_has_no_rotation_sign():
    """(0, w) and (0, -w) render alike through a global shutter (the exposure path's two ways are one blur), so the
    mirror's distance is nil, the ideal test at chance; the same rotation with the forward walk shows its sign."""
    from data_tools.ego_bound import EgoModel, ideal_sign_accuracy, sign_separation

    model = _handheld_frame()
    theta = EgoModel(model).theta
    assert np.abs(theta[3:]).max() > 0.05  # the frame turns (rad/s)
    d0, mirror = sign_separation(model, theta=np.concatenate([[0.0, 0.0, 0.0], theta[3:]]))
    d, alt = sign_separation(model)
    assert d0 < 1e-3 * d and abs(ideal_sign_accuracy(d0) - 0.5) < 1e-3
    assert d > 1.0 and ideal_sign_accuracy(d) > ideal_sign_accuracy(d0)
    assert float(alt[3:] @ theta[3:]) <= 1e-12 and alt[2] == theta[2]  # reversed, the forward speed held


def test_a_rolling_shutter_shows_the_rotation_sign_without_translation():
    """Through a rolling shutter each row sees the turn at its own time, so (0, w) and (0, -w) differ: the positive
    control of the sign's distance where the global shutter's is nil."""
    from data_tools.ego_bound import EgoModel, sign_separation

    model = _handheld_frame(readout_s=0.03)
    theta = np.concatenate([[0.0, 0.0, 0.0], EgoModel(model).theta[3:]])
    assert sign_separation(model, theta=theta)[0] > 1.0


def test_the_bound_command_gives_the_sign_columns(blurred_set, tmp_path, capsys):
    """--ego --sign adds sign_sep and sign_ideal (a share in [0.5, 1]); --sign alone is refused in one line."""
    out = tmp_path / "s.csv"
    assert main(["bound", str(blurred_set / "d"), "--out", str(out), "--frames", "1", "--ego", "--sign",
                 "--quiet"]) == 0
    t = pd.read_csv(out)
    assert {"sign_sep", "sign_ideal"} <= set(t.columns)
    assert ((t.sign_ideal >= 0.5) & (t.sign_ideal <= 1.0)).all() and (t.sign_sep >= 0).all()
    capsys.readouterr()
    assert main(["bound", str(blurred_set / "d"), "--out", str(tmp_path / "t.csv"), "--sign"]) == 2
    err = capsys.readouterr().err
    assert "--sign needs --ego" in err and len(err.strip().splitlines()) == 1
