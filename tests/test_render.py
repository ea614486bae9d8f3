"""Tests of the renderer: ground truth consistency, blur physics, determinism, presets, bad input."""

import hashlib
import json

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from data_tools.metrics import gradient_blur_metric
from data_tools.poses import velocities_from_extrinsics
from data_tools.presets import PRESETS, preset_config
from data_tools.render import LABEL_COLUMNS, render_dataset, render_frame, sequence_context
from velnet.cli import main

SMALL = {"width": 64, "height": 64}


def _extrinsics(df):
    """(N, 3, 4) extrinsics from a labels frame."""
    return df[[f"e{r}{c}" for r in range(3) for c in range(4)]].to_numpy().reshape(-1, 3, 4)


def test_speed_from_extrinsics_matches_labels(tmp_path):
    cfg = preset_config("blurred", {**SMALL, "n_sequences": 3, "frames_per_sequence": 12, "speed_variation": 0.0})
    render_dataset(cfg, tmp_path / "d", progress=False)
    df = pd.read_csv(tmp_path / "d" / "labels.csv")
    for _, seq in df.groupby("sequence"):
        seq = seq.sort_values("frame")
        speed = np.linalg.norm(velocities_from_extrinsics(_extrinsics(seq), 1 / cfg.frame_rate_hz), axis=1)
        np.testing.assert_allclose(speed, seq.speed_mps.to_numpy(), rtol=0.01)
        # The camera-frame velocity has the labelled speed.
        v = seq[["vx_mps", "vy_mps", "vz_mps"]].to_numpy()
        np.testing.assert_allclose(np.linalg.norm(v, axis=1), seq.speed_mps, rtol=1e-6)


def _frame(preset, **over):
    """Render frame 3 of sequence 0 for a preset with overrides; returns (image, labels)."""
    cfg = preset_config(preset, {**SMALL, "n_sequences": 1, "frames_per_sequence": 4, "seed": 3,
                                 "scene_classes": ("residential",), **over})
    return render_frame(cfg, sequence_context(cfg, 0), 3)


def test_blur_grows_with_speed_times_exposure():
    blur = {}
    for v in (4.0, 8.0, 16.0):
        for e in (0.005, 0.01):
            _, row = _frame("blurred", global_speed_mps=(v, v), context_coupling=0.0, speed_variation=0.0,
                            exposure_s=e)
            blur[v * e] = row["blur_px_max"]
    keys = sorted(blur)
    values = [blur[k] for k in keys]
    assert all(a <= b + 1e-9 for a, b in zip(values, values[1:])), blur
    # Blur is proportional to the distance travelled during the exposure.
    assert blur[0.16] / blur[0.04] == pytest.approx(4.0, rel=0.15)


def test_sharp_has_higher_gradient_metric_than_blurred():
    # The metric reads the strongest edges, which at low resolution are mostly near lane-marking edges
    # that run along the flow, so the margin is a few percent, not the study's 13 % at 1242 px.
    # Same scenes and poses, sharp vs 30 ms exposure. One frame may come out a little higher (the metric
    # is the median of 9 pixels, and a blurred edge can land better on the pixel grid); the set may not.
    ratios = []
    for cls, v in (("rural", 20.0), ("residential", 12.0)):
        over = dict(width=96, height=96, n_sequences=4, frames_per_sequence=4, scene_classes=(cls,),
                    global_speed_mps=(v, v), context_coupling=0.0, exposure_s=0.03)
        cs, cb = preset_config("sharp", {**over, "exposure_s": 0.0}), preset_config("blurred", over)
        for s in range(4):
            a, _ = render_frame(cs, sequence_context(cs, s), 2)
            b, row = render_frame(cb, sequence_context(cb, s), 2)
            assert row["blur_px_max"] > 5
            ratios.append(gradient_blur_metric(a) / gradient_blur_metric(b))
    assert min(ratios) > 0.98 and np.mean(ratios) > 1.01 and np.median(ratios) > 1.01, ratios


def test_blur_is_radial_and_depth_dependent():
    over = dict(global_speed_mps=(15.0, 15.0), context_coupling=0.0, exposure_s=0.03, width=96, height=96,
                speed_variation=0.0, lateral_sway_m=0.0, pitch_deg=0.0)
    sharp, _ = _frame("sharp", **{**over, "exposure_s": 0.0})
    blurred, _ = _frame("blurred", **over)
    diff = np.abs(sharp.astype(float) - blurred.astype(float)).mean(axis=2)
    centre = diff[36:60, 36:60].mean()
    border = np.concatenate([diff[:, :12].ravel(), diff[:, -12:].ravel(), diff[-12:, :].ravel()]).mean()
    # Under forward motion the focus of expansion (centre, far away) stays sharp; the near periphery smears.
    assert border > 2 * centre


def test_zero_speed_identical_to_sharp():
    over = dict(global_speed_mps=(0.0, 0.0), context_coupling=0.0)
    sharp, _ = _frame("sharp", **over)
    blurred, row = _frame("blurred", **over)
    assert row["speed_mps"] == 0.0 and row["n_subframes"] == 1
    np.testing.assert_array_equal(sharp, blurred)


def _pair_difference(v_mps, exposure_s, **over):
    """Mean absolute grey difference between a sharp frame and its blurred twin (same scene, pose, noise)."""
    over = dict(global_speed_mps=(v_mps, v_mps), context_coupling=0.0, speed_variation=0.0, **over)
    sharp, _ = _frame("sharp", **over)
    blurred, row = _frame("blurred", exposure_s=exposure_s, **over)
    return float(np.abs(sharp.astype(float) - blurred.astype(float)).mean()), row


def test_paired_difference_grows_with_speed_times_exposure():
    travel = [(2.0, 0.01), (8.0, 0.01), (16.0, 0.02), (25.0, 0.036)]  # 0.02 .. 0.9 m during the exposure
    diffs = [_pair_difference(v, e)[0] for v, e in travel]
    assert all(a < b for a, b in zip(diffs, diffs[1:])), diffs
    # At highway speed and the quickstart's exposure the blur is plainly visible, not sub-grey-level.
    assert diffs[-1] > 3.0, diffs


def _near_ground_hf_energy(**over):
    """Std of the Laplacian of the bottom eight rows (the nearest road) of a noise-free sharp frame."""
    img, _ = _frame("sharp", read_noise=0.0, shot_noise=0.0, pitch_deg=10.0, width=96, height=96, **over)
    grey = img.astype(float).mean(axis=2)[-8:, 24:72]
    lap = grey[1:-1, 1:-1] * 4 - grey[:-2, 1:-1] - grey[2:, 1:-1] - grey[1:-1, :-2] - grey[1:-1, 2:]
    return float(lap.std())


def test_near_ground_texture_detail_survives_in_sharp_frames():
    at_footprint = _near_ground_hf_energy()
    prefiltered = _near_ground_hf_energy(texture_lod_bias=1.0)  # textures filtered at twice the footprint
    assert at_footprint > 1.5 * prefiltered, (at_footprint, prefiltered)
    assert at_footprint > 8.0, at_footprint


@pytest.mark.parametrize("preset, over", [("blurred", {}), ("kitti_camera", {"light_spread": 3.0})])
def test_determinism_across_workers_and_manifest(tmp_path, preset, over):
    """Byte-identical datasets on 1 and 2 workers, also through the camera (photon noise, Bayer, auto exposure)."""
    cfg = preset_config(preset, {"width": 32, "height": 32, "n_sequences": 3, "frames_per_sequence": 6, **over})
    render_dataset(cfg, tmp_path / "a", workers=1, progress=False)
    render_dataset(cfg, tmp_path / "b", workers=2, progress=False)
    ma = json.loads((tmp_path / "a" / "manifest.json").read_text())
    mb = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert ma["files"] == mb["files"] and len(ma["files"]) == 19
    for name, sha in ma["files"].items():
        assert hashlib.sha256((tmp_path / "b" / name).read_bytes()).hexdigest() == sha


def test_labels_columns_and_sequence_splits(tiny_dataset):
    df = pd.read_csv(tiny_dataset / "labels.csv")
    assert list(df.columns) == LABEL_COLUMNS
    assert len(df) == 48 and df.image.map(lambda p: (tiny_dataset / p).is_file()).all()
    assert (df.groupby("sequence").split.nunique() == 1).all()
    assert set(df.split) == {"train", "val", "test"}
    assert np.isfinite(df[["speed_mps", "blur_px_max", "median_depth_m"]].to_numpy()).all()
    img = Image.open(tiny_dataset / df.image[0])
    assert img.size == (48, 48) and img.mode == "RGB"


@pytest.mark.parametrize("preset", list(PRESETS))
def test_every_preset_renders(preset):
    img, row = _frame(preset, scene_classes=preset_config(preset).scene_classes)
    assert img.shape == (64, 64, 3) and img.dtype == np.uint8 and img.std() > 5
    assert set(row) | {"split"} == set(LABEL_COLUMNS)
    if preset == "blur_probe":
        assert row["blur_kind"] in ("motion", "gaussian", "none")
    if preset == "drone":
        assert row["speed_mps"] <= 2.0 + 1e-9


def test_context_coupling():
    def speeds(coupling):
        cfg = preset_config("blurred", {**SMALL, "n_sequences": 40, "context_coupling": coupling,
                                        "scene_classes": ("highway", "campus")})
        out = {"highway": [], "campus": []}
        for s in range(40):
            ctx = sequence_context(cfg, s)
            out[ctx.scene_class].append(np.linalg.norm(ctx.trajectory.velocity(1.0)))
        return {k: np.mean(v) for k, v in out.items()}
    coupled, uncoupled = speeds(1.0), speeds(0.0)
    assert coupled["highway"] > 15 > 6 > coupled["campus"]
    assert abs(uncoupled["highway"] - uncoupled["campus"]) < 8


def test_resume_of_partial_render(tmp_path):
    cfg = preset_config("sharp", {"width": 32, "height": 32, "n_sequences": 2, "frames_per_sequence": 5})
    render_dataset(cfg, tmp_path / "full", progress=False)
    # Simulate an interrupted render: a partial folder holding some finished frames.
    import shutil
    partial = tmp_path / "cut.partial"
    render_dataset(cfg, tmp_path / "cut", progress=False)
    shutil.move(tmp_path / "cut", partial)
    (partial / "rows").mkdir()
    from data_tools.dataset import PARTIAL_MARKER

    (partial / PARTIAL_MARKER).write_text("{}")  # what velnet's own partial folder carries
    (partial / "config.json").write_text(json.dumps(__import__("data_tools.presets", fromlist=["x"])
                                                    .render_config_dict(cfg)))
    for p in list((partial / "images").glob("0001_*.png")):
        p.unlink()
    (partial / "labels.csv").unlink()
    (partial / "manifest.json").unlink()
    df = pd.read_csv(tmp_path / "full" / "labels.csv")
    for _, r in df[df.sequence == 0].iterrows():
        row = {k: (None if pd.isna(v) else v) for k, v in r.items() if k != "split"}
        row = {k: ("" if v is None else (v.item() if hasattr(v, "item") else v)) for k, v in row.items()}
        (partial / "rows" / f"0000_{int(r.frame):04d}.json").write_text(json.dumps(row))
    # Frames are not fsynced one by one: a power cut can leave a short image behind its record.
    short = partial / "images" / "0000_0002.png"
    short.write_bytes(short.read_bytes()[:-20])
    from data_tools.render import _frames_done

    assert "0000_0002" not in _frames_done(partial) and "0000_0001" in _frames_done(partial)
    render_dataset(cfg, tmp_path / "cut", progress=False)
    assert not partial.exists()
    a = json.loads((tmp_path / "full" / "manifest.json").read_text())["files"]
    b = json.loads((tmp_path / "cut" / "manifest.json").read_text())["files"]
    assert {k: v for k, v in a.items() if k != "labels.csv"} == {k: v for k, v in b.items() if k != "labels.csv"}


@pytest.mark.parametrize("argv, needle", [
    (["render", "nope"], "unknown preset"),
    (["render", "blurred", "--size", "0x0"], "width"),
    (["render", "blurred", "--size", "20000x20000"], "larger than"),
    (["render", "blurred", "--size", "abc"], "WxH"),
    (["render", "blurred", "--n-sequences", "-2"], "n_sequences"),
    (["render", "blurred", "--frames-per-sequence", "0"], "frames_per_sequence"),
    (["render", "blurred", "--set", "bogus_key=1"], "bogus_key"),
    (["render", "blurred", "--set", "exposure_s=fast"], "exposure_s"),
    (["render", "blurred", "--workers", "0"], "workers"),
])
def test_bad_render_input(tmp_path, capsys, argv, needle):
    out = tmp_path / "out"
    rc = main(argv + ["--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and needle in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not out.exists() and not (tmp_path / "out.partial").exists()


def test_non_empty_or_unwritable_out(tmp_path, capsys):
    out = tmp_path / "full"
    out.mkdir()
    (out / "keep.txt").write_text("user data")
    assert main(["render", "sharp", "--out", str(out), "--quiet"]) == 2
    assert "not an empty folder" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "user data" and len(list(out.iterdir())) == 1
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        import os
        if os.access(locked, os.W_OK):  # root ignores permission bits
            pytest.skip("running as a user who can write anywhere")
        assert main(["render", "sharp", "--out", str(locked / "d"), "--quiet"]) == 2
    finally:
        locked.chmod(0o700)


def test_render_cli_writes_dataset(tmp_path, capsys):
    out = tmp_path / "ok"
    rc = main(["render", "sharp", "--out", str(out), "--n-sequences", "3", "--frames-per-sequence", "2",
               "--size", "40x32", "--seed", "5", "--quiet"])
    assert rc == 0
    text = capsys.readouterr().out
    assert str(out) in text and "6 frames in 3 sequences" in text
    m = json.loads((out / "manifest.json").read_text())
    assert m["seed"] == 5 and m["size"] == [40, 32] and m["config"]["exposure_s"] == 0.0


def test_no_static_cue_to_speed_without_coupling():
    # The validity control (sharp, coupling 0) needs poses whose distribution does not depend on speed:
    # lateral offset and heading in a frame must not correlate with the speed.
    cfg = preset_config("sharp", {**SMALL, "n_sequences": 150, "frames_per_sequence": 5, "context_coupling": 0.0,
                                  "scene_classes": ("residential",)})
    speed, offset, heading = [], [], []
    for s in range(cfg.n_sequences):
        ctx = sequence_context(cfg, s)
        t = 1.0 + 0.2
        speed.append(np.linalg.norm(ctx.trajectory.velocity(t)))
        offset.append(abs(ctx.trajectory.pose(t)[1][0] - ctx.scene.lane_x_m))
        heading.append(abs(ctx.trajectory._interp(ctx.trajectory.yaw_rad, t)))
    for cue in (offset, heading):
        assert abs(np.corrcoef(speed, cue)[0, 1]) < 0.2


def test_output_lock_waits_and_survives_a_killed_holder(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    from data_tools.config import ConfigError
    from data_tools.files import output_lock

    out = tmp_path / "d"
    holder = ("import sys, time; from pathlib import Path; from data_tools.files import output_lock\n"
              "with output_lock(Path(sys.argv[1]), progress=False):\n    print('held', flush=True); time.sleep(60)\n")
    p = subprocess.Popen([sys.executable, "-c", holder, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        with pytest.raises(ConfigError, match=r"being written by velnet pid \d+"):
            with output_lock(out, wait=False):
                pass
        # A holder killed outright leaves no stale lock: the kernel releases it with the process.
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=10)
        t0 = time.time()
        with output_lock(out, wait=True, progress=False):
            assert time.time() - t0 < 5
    finally:
        p.kill()


def test_a_finished_dataset_is_reused_by_a_waiting_study_writer(tmp_path):
    cfg = preset_config("blurred", {"width": 32, "height": 32, "n_sequences": 3, "frames_per_sequence": 1})
    m1 = render_dataset(cfg, tmp_path / "d", progress=False)
    assert render_dataset(cfg, tmp_path / "d", progress=False, reuse_complete=True) == m1


def test_sample_count_alone_leaves_nothing_in_the_image():
    # freeze_exposure casts the samples a frame's motion needs (here 14-44) without the motion: every
    # pixel is sampled at the same positions with the same texture footprint as in the sharp twin, so
    # the images are equal; only the blur itself may tell a fast frame from a slow one.
    over = dict(width=64, height=64, n_sequences=3, frames_per_sequence=1, seed=11, context_coupling=0.0,
                exposure_s=0.036, global_speed_mps=(12.0, 30.0))
    cs = preset_config("sharp", {**over, "exposure_s": 0.0})
    cf = preset_config("blurred", {**over, "freeze_exposure": True})
    cb = preset_config("blurred", over)
    for s in range(3):
        a, _ = render_frame(cs, sequence_context(cs, s), 0)
        f, row = render_frame(cf, sequence_context(cf, s), 0)
        b, _ = render_frame(cb, sequence_context(cb, s), 0)
        assert row["n_subframes"] > 8
        np.testing.assert_array_equal(f, a)
        assert np.abs(b.astype(int) - a).mean() > 1.0  # the same frame with its motion does change


def test_render_under_torchrun_is_byte_identical(tmp_path):
    """Two torchrun ranks share the sequences of one render; the folder equals a one-process render's."""
    import os
    import subprocess
    import sys

    args = ["render", "blurred", "--n-sequences", "5", "--frames-per-sequence", "2", "--size", "24x24", "--seed", "4",
            "--quiet"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    one = subprocess.run([sys.executable, "-m", "velnet.cli", *args, "--out", str(tmp_path / "one")], env=env,
                         capture_output=True, text=True, timeout=300)
    two = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--master_port=29533",
                          "-m", "velnet.cli", *args, "--out", str(tmp_path / "two")], env=env, capture_output=True,
                         text=True, timeout=300)
    assert one.returncode == 0 and two.returncode == 0, two.stderr[-2000:]
    files = sorted(p.relative_to(tmp_path / "one") for p in (tmp_path / "one").rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "two") for p in (tmp_path / "two").rglob("*") if p.is_file())
    assert all((tmp_path / "one" / f).read_bytes() == (tmp_path / "two" / f).read_bytes() for f in files)
    assert two.stdout.count("dataset written to") == 1 and not (tmp_path / "two.partial").exists()


def test_test_seed_redraws_the_test_split_only(tmp_path):
    """test_seed gives the test sequences new worlds; train and val frames and every split stay byte-identical."""
    import pandas as pd

    over = {"n_sequences": 7, "frames_per_sequence": 2, "width": 24, "height": 24, "seed": 4}
    a = render_dataset(preset_config("blurred", over), tmp_path / "a", progress=False)
    render_dataset(preset_config("blurred", {**over, "test_seed": 99}), tmp_path / "b", progress=False)
    same = render_dataset(preset_config("blurred", {**over, "test_seed": 4}), tmp_path / "c", progress=False)
    la, lb = (pd.read_csv(tmp_path / d / "labels.csv", keep_default_na=False) for d in ("a", "b"))
    assert list(la.split) == list(lb.split) and (la.split == "test").any()
    for (_, ra), (_, rb) in zip(la.iterrows(), lb.iterrows()):
        img_a, img_b = (tmp_path / "a" / ra.image).read_bytes(), (tmp_path / "b" / rb.image).read_bytes()
        if ra.split == "test":
            assert img_a != img_b and ra.speed_mps != rb.speed_mps
        else:
            assert img_a == img_b and ra.to_dict() == rb.to_dict()
    # test_seed equal to the seed is no change at all (and None leaves manifests as before the key existed)
    assert same["files"] == a["files"] and "test_seed" not in a["config"]


def test_blur_speed_scale_one_is_the_render_and_zero_the_sharp_twin(tmp_path):
    """The blur swap's identities: scale 1 renders the ordinary frames, scale 0 the sharp twin's pixels."""
    import pandas as pd

    over = {"n_sequences": 3, "frames_per_sequence": 2, "width": 32, "height": 32, "seed": 8, "context_coupling": 0.0}
    runs = {"blurred": ("blurred", {}), "scale1": ("blurred", {"blur_speed_scale": 1.0}),
            "scale0": ("blurred", {"blur_speed_scale": 0.0}), "sharp": ("sharp", {}),
            "swap": ("blurred", {"blur_speed_swap": True})}
    labels = {}
    for name, (preset, extra) in runs.items():
        render_dataset(preset_config(preset, {**over, **extra}), tmp_path / name, progress=False)
        labels[name] = pd.read_csv(tmp_path / name / "labels.csv")

    def images(name):
        return [(tmp_path / name / p).read_bytes() for p in labels[name].image]

    assert images("scale1") == images("blurred") and images("scale0") == images("sharp")
    assert images("blurred") != images("sharp")
    b, z, w = labels["blurred"], labels["scale0"], labels["swap"]
    np.testing.assert_allclose(b.blur_speed_mps, b.speed_mps)
    assert (z.blur_speed_mps == 0).all() and (z.blur_px_max == 0).all() and (z.exposure_s == b.exposure_s).all()
    # The swap moves the camera at a drawn speed during the exposure; pose, scene and labels keep their own.
    np.testing.assert_allclose(w.speed_mps, b.speed_mps)
    lo, hi = preset_config("blurred", over).global_speed_mps
    assert w.blur_speed_mps.between(lo, hi).all() and not np.allclose(w.blur_speed_mps, w.speed_mps)
    np.testing.assert_allclose(w.blur_px_max / b.blur_px_max, w.blur_speed_mps / w.speed_mps, rtol=0.05)


def test_numba_kernels_give_the_reference_hits_and_pixels_bit_for_bit(tmp_path):
    """The compiled slab test and shading equal their numpy references: the same hits, the same PNG bytes."""
    from data_tools import kernels, raycast
    from data_tools.camera import Camera
    from data_tools.render import sequence_context

    assert kernels.compiled("slab_boxes") is not None  # numba is a dependency: the compiled loops are what renders use
    cfg = preset_config("blurred", {"width": 48, "height": 40, "n_sequences": 6, "frames_per_sequence": 1})
    cam = Camera.from_render_config(cfg)
    hits_any = 0
    try:
        for seq in range(6):
            ctx = sequence_context(cfg, seq)
            R, p = ctx.trajectory.pose(1.0 + 0.1 * seq)
            dirs = np.stack([cam.ray_dirs((0.3 * k - 0.4, 0.2 - 0.25 * k)) for k in range(3)])
            poses = (np.stack([R] * 3), np.stack([p + [0.0, 0.0, 0.2 * k] for k in range(3)]))
            out = []
            for reference in (True, False):
                raycast.REFERENCE = reference
                out.append(raycast.cast_stack(ctx.scene, cam, dirs, *poses, cfg.far_m))
            a, b = out
            assert np.array_equal(a.t_m, b.t_m) and np.array_equal(a.obj, b.obj) and np.array_equal(a.axis, b.axis)
            hits_any += int((a.obj >= 0).sum())
        # Whole renders of every kind of scene and light: outdoor day and dusk, indoor, the drone's arena, one scene.
        for preset, extra in (("blurred", {}), ("sharp", {}), ("dusk", {}), ("drone", {}), ("constrained", {}),
                              ("places", {"n_sequences": 12})):
            over = {"n_sequences": 5, "frames_per_sequence": 2, "width": 40, "height": 32, "seed": 3, **extra}
            files = []
            for reference in (True, False):
                raycast.REFERENCE = reference
                out_dir = tmp_path / f"{preset}_{reference}"
                render_dataset(preset_config(preset, over), out_dir, progress=False)
                files.append([p.read_bytes() for p in sorted((out_dir / "images").iterdir())])
            assert files[0] == files[1], preset
    finally:
        raycast.REFERENCE = False
    assert hits_any > 1000  # the scenes' boxes were hit, so the comparison tested the slab code


def test_drone_attitude_from_speed_off_keeps_tilts_but_not_their_tie_to_speed():
    """drone_c0's tilt: the same distribution as the drone's, no longer tracking the flight's speed."""
    from data_tools.trajectory import drone_trajectory

    peaks, tilt_on, tilt_off = [], [], []
    for k in range(300):
        on = drone_trajectory(np.random.default_rng([k, 1]), 4.0, (0.0, 2.0))
        off = drone_trajectory(np.random.default_rng([k, 1]), 4.0, (0.0, 2.0), attitude_from_speed=False)
        # The flight itself (positions, velocities) is drawn exactly as before; only the tilt changes.
        np.testing.assert_array_equal(on.position_m, off.position_m)
        peaks.append(np.linalg.norm(on.velocity_mps, axis=1).max())
        tilt_on.append(np.abs(on.pitch_rad).max())
        tilt_off.append(np.abs(off.pitch_rad).max())
    assert np.corrcoef(peaks, tilt_on)[0, 1] > 0.6
    assert abs(np.corrcoef(peaks, tilt_off)[0, 1]) < 0.15  # 300 flights: chance |r| < ~0.12
    assert 0.7 < np.mean(tilt_off) / np.mean(tilt_on) < 1.4


def test_angular_velocity_labels_are_the_camera_frame_rates_of_the_trajectory():
    # A car at constant pitch turns about the world's vertical axis (world y, down as the camera's): in the
    # camera frame (x right, y down, z forward, pitched down) that is yaw_rate * cos(pitch) about y and
    # yaw_rate * sin(pitch) about z.
    cfg = preset_config("blurred", {**SMALL, "n_sequences": 3, "frames_per_sequence": 4, "seed": 2})
    pitch = np.radians(cfg.pitch_deg)
    turned = 0
    for s in range(3):
        _, row = render_frame(cfg, sequence_context(cfg, s), 2)
        assert row["wx_dps"] == pytest.approx(0.0, abs=1e-6)
        assert row["wy_dps"] == pytest.approx(row["yaw_rate_dps"] * np.cos(pitch), rel=1e-3, abs=1e-6)
        assert row["wz_dps"] == pytest.approx(row["yaw_rate_dps"] * np.sin(pitch), rel=1e-3, abs=1e-6)
        turned += abs(row["yaw_rate_dps"]) > 0.1
    assert turned >= 1  # the check above saw a turn, not only straight driving
    # The drone tilts and turns about every axis: the rates integrate to the attitude change over 2 ms.
    cfg = preset_config("drone", {**SMALL, "n_sequences": 2, "frames_per_sequence": 4, "seed": 2})
    for s in range(2):
        ctx = sequence_context(cfg, s)
        t, dt = 1.0, 0.002
        w = ctx.trajectory.angular_velocity_cam(t)
        (R0, _), (R1, _) = ctx.trajectory.pose(t - dt / 2), ctx.trajectory.pose(t + dt / 2)
        d = R0.T @ R1  # the rotation over dt in the camera frame: I + skew(w) dt to first order
        step = np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]]) / (2 * dt)
        assert np.linalg.norm(w) > np.radians(1.0)
        np.testing.assert_allclose(step, w, rtol=0.02, atol=np.radians(0.05))
        _, row = render_frame(cfg, ctx, 1)
        assert all(np.isfinite(row[k]) for k in ("wx_dps", "wy_dps", "wz_dps"))


def _pure_yaw(traj, t_s, rate_rps):
    """A camera standing at traj's pose at t_s, turning about the vertical at rate_rps (rad/s)."""
    from data_tools.trajectory import GRID_DT_S, Trajectory

    t = traj.t_s
    i, n = int(round((t_s - t[0]) / GRID_DT_S)), len(traj.t_s)
    return Trajectory(t, np.repeat(traj.position_m[i:i + 1], n, 0), np.zeros((n, 3)),
                      traj.yaw_rad[i] + rate_rps * (t - t_s), np.full(n, traj.pitch_rad[i]),
                      np.full(n, traj.roll_rad[i]), np.full(n, rate_rps))


def _row_shifts(a, b, max_shift=10):
    """Per-row horizontal shift s (px) with a[r, u] ~ b[r, u + s]: SSD over the central columns, subpixel."""
    H, W = a.shape
    cols = np.arange(W // 4, 3 * W // 4)
    out = []
    for r in range(H):
        ssd = np.array([((a[r, cols] - b[r, cols + s]) ** 2).sum() for s in range(-max_shift, max_shift + 1)])
        k = int(np.argmin(ssd))
        den = ssd[k - 1] - 2 * ssd[k] + ssd[k + 1] if 0 < k < len(ssd) - 1 else 0.0
        out.append(k - max_shift + (0.5 * (ssd[k - 1] - ssd[k + 1]) / den if den > 0 else 0.0))
    return np.array(out)


def test_rolling_shutter_rows_are_global_frames_at_their_own_times():
    """Row r of a rolling-shutter frame is row r of a global frame at its row time; zero speed changes nothing."""
    from data_tools.camera import Camera
    from data_tools.exposure import T0_S
    from data_tools.frame_model import ray_dirs, render_linear, row_times_s

    base = {"width": 48, "height": 40, "n_sequences": 2, "frames_per_sequence": 3, "seed": 5, "context_coupling": 0.0}
    still = {**base, "global_speed_mps": (0.0, 0.0), "speed_variation": 0.0}
    g = preset_config("blurred", still)
    r = preset_config("blurred", {**still, "readout_s": 0.03})
    a, row_a = render_frame(g, sequence_context(g, 0), 1)
    b, row_b = render_frame(r, sequence_context(r, 0), 1)
    assert np.array_equal(a, b) and row_b["readout_s"] == 0.03 and "readout_s" not in row_a
    cfg = preset_config("sharp", {**base, "readout_s": 0.05})
    ctx, cam = sequence_context(cfg, 0), Camera.from_render_config(cfg)
    dirs, t = ray_dirs(cam, (0.5, 0.5)), T0_S + 1 / cfg.frame_rate_hz
    rolling, _ = render_linear(ctx, cfg, cam, dirs, t, 0.0, None, cfg.readout_s)
    rows = row_times_s(cam.height_px, cfg.readout_s)
    for k in (0, 7, 19, cam.height_px - 1):
        frame, _ = render_linear(ctx, cfg, cam, dirs, t + rows[k], 0.0)
        assert np.array_equal(frame[k], rolling[k]), k
    glob, _ = render_linear(ctx, cfg, cam, dirs, t, 0.0)
    assert np.abs(glob - rolling).max() > 0.05  # the camera moves 12 m/s: the rows do differ
    assert rows[0] < 0 < rows[-1] and rows[-1] - rows[0] == pytest.approx(0.05 * (1 - 1 / cam.height_px))


def test_rolling_shutter_shears_a_pure_yaw_by_f_omega_readout_per_row():
    """A camera turning at 3 rad/s: each row is shifted by f x rate x its row time (slope f w readout / H px per row)."""
    from dataclasses import replace

    from data_tools.camera import Camera
    from data_tools.exposure import T0_S
    from data_tools.frame_model import ray_dirs, render_linear

    cfg = preset_config("sharp", {"width": 128, "height": 96, "n_sequences": 1, "frames_per_sequence": 2, "seed": 4,
                                  "scene_classes": ("city",), "readout_s": 0.03})
    t, rate = T0_S + 1 / cfg.frame_rate_hz, 3.0
    ctx = sequence_context(cfg, 0)
    ctx = replace(ctx, trajectory=_pure_yaw(ctx.trajectory, t, rate))
    cam = Camera.from_render_config(cfg)
    dirs = ray_dirs(cam, (0.5, 0.5))
    glob, _ = render_linear(ctx, cfg, cam, dirs, t, 0.0)
    rolling, _ = render_linear(ctx, cfg, cam, dirs, t, 0.0, None, cfg.readout_s)
    shifts = _row_shifts(rolling.mean(axis=2), glob.mean(axis=2))
    slope = np.polyfit(np.arange(cam.height_px), shifts, 1)[0]
    expected = cam.focal_px * rate * cfg.readout_s / cam.height_px  # 0.072 px per row here
    assert slope == pytest.approx(expected, rel=0.10)
    # the opposite turn shears the other way: the shutter writes the sign of the motion into the frame
    ctx = replace(ctx, trajectory=_pure_yaw(ctx.trajectory, t, -rate))
    rolling, _ = render_linear(ctx, cfg, cam, dirs, t, 0.0, None, cfg.readout_s)
    assert np.polyfit(np.arange(cam.height_px), _row_shifts(rolling.mean(axis=2), glob.mean(axis=2)), 1)[0] \
        == pytest.approx(-expected, rel=0.10)


def test_reverse_fraction_travels_the_same_path_backwards():
    """A reversed sequence: same scene and path, velocity and rotation rates negated; other sequences unchanged."""
    base = {"width": 32, "height": 32, "n_sequences": 8, "frames_per_sequence": 2, "seed": 2, "context_coupling": 0.0}
    fwd = preset_config("blurred", base)
    mix = preset_config("blurred", {**base, "reverse_fraction": 0.5})
    flags = []
    for seq in range(8):
        a, b = sequence_context(fwd, seq), sequence_context(mix, seq)
        flags.append(b.trajectory_reversed)
        t = b.trajectory.t_s
        T = t[0] + t[-1]
        if b.trajectory_reversed:
            for tq in (3.0, 4.5):
                np.testing.assert_allclose(b.trajectory.pose(tq)[1], a.trajectory.pose(T - tq)[1], atol=1e-9)
                np.testing.assert_allclose(b.trajectory.velocity(tq), -a.trajectory.velocity(T - tq), atol=1e-9)
            _, row = render_frame(mix, b, 1)
            assert row["reversed"] == 1 and row["vz_mps"] < 0  # the camera faces forward, travelling backwards
        else:
            assert np.array_equal(a.trajectory.position_m, b.trajectory.position_m)
            assert render_frame(mix, b, 1)[0].tobytes() == render_frame(fwd, a, 1)[0].tobytes()
    assert 0 < sum(flags) < 8


def test_the_study_scales_the_readout_with_the_exposure():
    from velnet.experiment_config import load_experiment
    from velnet.study import registry

    s = load_experiment("experiments/exp8_ego_motion.toml").study
    domains, _ = registry.domains_and_models(("exp8",))
    assert registry.render_config(domains["ego_car_rs"], s).readout_s == pytest.approx(0.03 * s.exposure_scale)
    assert registry.render_config(domains["ego_car"], s).readout_s == 0.0


def test_optional_label_columns_are_written_where_their_keys_are_set(tmp_path):
    import pandas as pd

    base = {"width": 24, "height": 24, "n_sequences": 3, "frames_per_sequence": 2}
    render_dataset(preset_config("blurred", {**base, "readout_s": 0.02, "reverse_fraction": 0.5}), tmp_path / "a",
                   workers=1, progress=False)
    render_dataset(preset_config("kitti_camera", {**base, "light_spread": 2.0}), tmp_path / "b", workers=1,
                   progress=False)
    render_dataset(preset_config("blurred", base), tmp_path / "c", workers=1, progress=False)
    a, b, c = (pd.read_csv(tmp_path / d / "labels.csv") for d in "abc")
    assert (a.readout_s == 0.02).all() and set(a.reversed) <= {0, 1} and "light_per_s" not in a
    assert b.light_per_s.between(400 / 2, 400 * 2).all() and b.light_per_s.nunique() == 3  # one light a sequence
    assert not {"readout_s", "reversed", "light_per_s"} & set(c.columns)
