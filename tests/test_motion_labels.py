"""Tests of the dense labels (data_tools.motion_labels) and of the motions that blur by rotation."""

import numpy as np
import pytest

from data_tools.camera import Camera
from data_tools.exposure import T0_S, render_frame, sequence_context
from data_tools.motion_labels import CHANNELS, motion_labels, read_motion_labels
from data_tools.presets import PRESETS, preset_config, render_config_dict
from data_tools.render import render_dataset
from velnet.data import load_motion_labels, read_labels
from velnet.errors import VelnetError


def _labelled(preset, seq=0, frame=1, **over):
    """(config, context, image, row, labels (3, H, W) float32) of one frame at 64 px."""
    cfg = preset_config(preset, {"width": 64, "height": 64, "n_sequences": 4, "frames_per_sequence": 3,
                                 "motion_labels": True, **over})
    ctx = sequence_context(cfg, seq)
    img, row = render_frame(cfg, ctx, frame)
    return cfg, ctx, img, row, motion_labels(cfg, ctx, frame).astype(np.float32)


def _rates(row):
    """Camera-frame (v (3,) m/s, w (3,) rad/s) of a label row."""
    return (np.array([row["vx_mps"], row["vy_mps"], row["vz_mps"]]),
            np.radians([row["wx_dps"], row["wy_dps"], row["wz_dps"]]))


def test_ground_field_is_the_motion_field_equation_times_the_exposure():
    cfg, _, _, row, lab = _labelled("blurred", scene_classes=("residential",), exposure_s=0.012)
    cam = Camera.from_render_config(cfg)
    v, u = np.meshgrid(np.arange(64) + 0.5, np.arange(64) + 0.5)[::-1]
    z_ground = cam.ground_depth_m(u, v)
    ground = np.isfinite(lab[2]) & np.isfinite(z_ground)
    ground[ground] = np.abs(lab[2] - z_ground)[ground] < 0.05 * lab[2][ground]
    assert ground.sum() > 300  # the lower half of the frame is road
    du, dv = cam.motion_field_px_per_s(u, v, lab[2], *_rates(row))
    assert np.abs(lab[0] - du * row["exposure_s"])[ground].max() < 0.05
    assert np.abs(lab[1] - dv * row["exposure_s"])[ground].max() < 0.05
    assert np.abs(lab[1])[ground].max() > 0.5  # a field worth checking


def test_a_tracked_ground_point_moves_by_the_label():
    """The point hit through a pixel, intersected with the ground by hand and projected by K [R | T] at the
    exposure's ends, is displaced as the label says (a path apart from the label's own projection)."""
    from data_tools.poses import extrinsic_from_pose

    cfg, ctx, _, row, lab = _labelled("blurred", scene_classes=("rural",))
    cam = Camera.from_render_config(cfg)
    K, t_s, e = cam.matrix(), T0_S + 1 / cfg.frame_rate_hz, row["exposure_s"]
    R, p = ctx.trajectory.pose(t_s)
    checked = 0
    for r, c in ((60, 10), (58, 32), (50, 50), (62, 40)):
        d = R @ np.linalg.solve(K, [c + 0.5, r + 0.5, 1.0])
        # The ground is the world plane y = 0 (the camera stands at y = height).
        X = p + (-p[1] / d[1]) * d
        uv = []
        for t in (t_s - e / 2, t_s + e / 2):
            x = K @ (extrinsic_from_pose(*ctx.trajectory.pose(t)) @ np.append(X, 1.0))[:3]
            uv.append(x[:2] / x[2])
        np.testing.assert_allclose(uv[1] - uv[0], lab[:2, r, c], atol=0.1)
        checked += abs(uv[1][1] - uv[0][1]) > 0.3
    assert checked >= 2


def test_rotation_only_handheld_blur_is_the_rotational_field():
    """With motion_parts = rotation the field is the rotational motion field, whatever the depth."""
    cfg, _, _, row, lab = _labelled("handheld", motion_parts="rotation", seq=1)
    cam = Camera.from_render_config(cfg)
    v_mps, w = _rates(row)
    assert np.abs(v_mps).max() < 1e-9 and row["speed_mps"] < 1e-9
    v, u = np.meshgrid(np.arange(64) + 0.5, np.arange(64) + 0.5)[::-1]
    du, dv = cam.motion_field_px_per_s(u, v, np.full((64, 64), 1e12), np.zeros(3), w)
    err = np.hypot(lab[0] - du * row["exposure_s"], lab[1] - dv * row["exposure_s"])
    # The rates change over the exposure: a few per cent of a field of a pixel or more.
    assert np.median(err) < 0.05 * np.median(np.hypot(lab[0], lab[1]))
    assert np.median(np.hypot(lab[0], lab[1])) > 0.5


def test_translation_only_has_no_rotation():
    _, _, _, row, _ = _labelled("handheld", motion_parts="translation")
    assert max(abs(row["wx_dps"]), abs(row["wy_dps"]), abs(row["wz_dps"])) < 1e-6 and row["speed_mps"] > 0.3


@pytest.mark.parametrize("preset", ["handheld", "drone_agile"])
def test_shaky_presets_rotate_at_about_one_radian_per_second(preset):
    cfg = preset_config(preset, {"width": 16, "height": 16, "n_sequences": 12, "frames_per_sequence": 10})
    w = np.array([sequence_context(cfg, s).trajectory.angular_velocity_cam(T0_S + k * 0.1)
                  for s in range(12) for k in range(10)])
    rms = np.sqrt((w ** 2).mean(axis=0))
    assert np.all((rms > 0.6) & (rms < 1.5)), rms
    assert np.abs(w).max() < 5.0


def test_turning_car_yaws_up_to_thirty_degrees_a_second_and_stays_on_the_road():
    cfg = preset_config("car_turning", {"width": 16, "height": 16, "n_sequences": 12, "frames_per_sequence": 20})
    peak = []
    for s in range(12):
        ctx = sequence_context(cfg, s)
        tr = ctx.trajectory
        assert np.ptp(tr.position_m[:, 0]) < 3.2  # within +-1.5 m of the lane (and the speed's slack)
        peak.append(np.degrees(np.abs(tr.yaw_rate_rps).max()))
    assert max(peak) <= 30.0 + 1e-6 and max(peak) > 20.0


def test_dataset_with_motion_labels_writes_and_loads_them(tmp_path):
    cfg = preset_config("handheld", {"width": 64, "height": 64, "n_sequences": 3, "frames_per_sequence": 2,
                                     "motion_labels": True})
    manifest = render_dataset(cfg, tmp_path / "d", progress=False)
    files = sorted((tmp_path / "d" / "motion").glob("*.npy"))
    assert len(files) == 6 and all(f"motion/{f.name}" in manifest["files"] for f in files)
    assert max(f.stat().st_size for f in files) <= 30_000
    df = read_labels(tmp_path / "d")
    lab = load_motion_labels(tmp_path / "d", df)
    assert lab.shape == (6, len(CHANNELS), 64, 64)
    ctx = sequence_context(cfg, int(df.sequence[0]))
    np.testing.assert_array_equal(lab[0].numpy(), motion_labels(cfg, ctx, int(df.frame[0])).astype(np.float32))
    # A short label file fails in one line, naming the file.
    files[0].write_bytes(files[0].read_bytes()[:100])
    with pytest.raises(VelnetError, match="motion label"):
        load_motion_labels(tmp_path / "d", df)
    with pytest.raises(Exception, match="motion"):
        read_motion_labels(tmp_path / "nothing.npy")


def test_a_dataset_without_motion_labels_is_refused(tiny_dataset):
    with pytest.raises(VelnetError, match="no dense motion labels"):
        load_motion_labels(tiny_dataset, read_labels(tiny_dataset))


def test_new_keys_at_their_defaults_leave_every_old_preset_config_as_it_was():
    for name in PRESETS:
        d = render_config_dict(preset_config(name))
        for key in ("shake_rms_rps", "yaw_rate_max_dps", "motion_parts", "motion_labels"):
            assert key not in d


def test_a_sharp_frame_has_a_zero_field_and_its_depth():
    _, _, _, row, lab = _labelled("sharp")
    assert row["exposure_s"] == 0 and np.all(lab[:2] == 0) and np.isfinite(lab[2]).mean() > 0.3
