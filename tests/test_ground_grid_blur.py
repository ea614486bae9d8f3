"""velnet.baselines.ground_grid_blur: the ground-grid reader on a render, and its refusals."""

import json

import numpy as np
import pytest
from PIL import Image

from velnet.baselines.ground_grid_blur import ground_grid_blur_speed
from velnet.cli import main


def test_the_reader_reads_a_rendered_frame_and_refuses_what_it_cannot_read(tmp_path, capsys):
    """A blur-alone render of the design seed (128 px, 36 ms) reads within 15 % through the CLI, with its bound;
    an image under 64 px high and --turn are refused in one line; its sharp twin is unmeasured (no blur seen); the same
    frame rendered at 64 px reads within 15 % too, on a grid of half the samples over the same ground."""
    from data_tools.camera import Camera
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset
    from velnet.data import read_labels

    over = {"width": 128, "height": 128, "n_sequences": 1, "frames_per_sequence": 1, "context_coupling": 0.0,
            "seed": 5, "split_fractions": (0.0, 0.0, 1.0), "exposure_s": 0.036}
    render_dataset(preset_config("blurred", over), tmp_path / "r", progress=False)
    row = read_labels(tmp_path / "r").iloc[0]
    image = str(tmp_path / "r" / row["image"])
    assert main(["blur-speed", image, "--exposure-s", "0.036", "--method", "whittle", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["speed_mps"] == pytest.approx(row["blur_speed_mps"], rel=0.15) and 0 < out["crb_mps"] < 2.0
    small = tmp_path / "small.png"
    Image.fromarray(np.full((60, 60, 3), 90, np.uint8)).save(small)
    for argv, words in (([str(small)], "64 px high"), ([image, "--turn"], "straight travel only")):
        assert main(["blur-speed", *argv, "--exposure-s", "0.036", "--method", "whittle"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0] and "Traceback" not in err[0], err
    with pytest.raises(ValueError, match="exposure"):
        ground_grid_blur_speed(np.full((128, 128, 3), 90.0), Camera.from_fov(128, 128))
    # The study's row (velnet.baselines.per_frame.blind_ml_read): the command's read and bound; NaNs, not an error,
    # for a frame it does not read.
    from velnet.baselines.per_frame import blind_ml_read
    from velnet.data import dataset_render_config

    cam = Camera.from_render_config(dataset_render_config(tmp_path / "r")).with_exposure(0.036)
    rgb = np.asarray(Image.open(image).convert("RGB"))
    speed, crb = blind_ml_read(rgb, cam)
    assert speed == pytest.approx(row["blur_speed_mps"], rel=0.15) and 0 < crb < 2.0
    assert np.isnan(blind_ml_read(rgb[:60], cam)).all() and np.isnan(blind_ml_read(rgb, cam.with_exposure(0.0))).all()
    # The sharp twin (the same scene, no blur) has no interior maximum: unmeasured, "no blur seen", not 1 m/s.
    render_dataset(preset_config("sharp", {k: v for k, v in over.items() if k != "exposure_s"}), tmp_path / "s",
                   progress=False)
    sharp = np.asarray(Image.open(tmp_path / "s" / row["image"]).convert("RGB"))
    r = ground_grid_blur_speed(sharp, cam)
    assert r.speed_mps is None and r.crb_mps is None and r.reason.startswith("no blur seen"), r
    assert np.isnan(blind_ml_read(sharp, cam)).all()
    # At 64 px the grid covers the same ground with half the samples (data_tools.ground_grid.grid_size).
    from data_tools.ground_grid import grid_size

    render_dataset(preset_config("blurred", {**over, "width": 64, "height": 64}), tmp_path / "r64", progress=False)
    small_cam = Camera.from_render_config(dataset_render_config(tmp_path / "r64")).with_exposure(0.036)
    assert grid_size(small_cam) == (48, 48) and grid_size(cam) == (96, 96)
    rgb64 = np.asarray(Image.open(tmp_path / "r64" / row["image"]).convert("RGB"))
    speed64, crb64 = blind_ml_read(rgb64, small_cam)
    assert speed64 == pytest.approx(row["blur_speed_mps"], rel=0.15) and crb64 > crb


def test_a_maximum_whose_own_bound_is_wider_than_its_speed_is_no_reading(monkeypatch):
    """A likelihood maximum bounded to more than MAX_OWN_BOUND_REL of its speed says nothing of it (a frame of
    under a pixel of blur read at 64 px): unmeasured, with the reason and the bound; a narrower one is read."""
    import velnet.baselines.ground_grid_blur as g
    from data_tools.camera import Camera

    class Read:
        speed_mps, at_top, at_floor, density, nuisance = 5.0, False, False, 1.0, None

    class Profile:
        crb = 6.0

        def read(self, min_mps, max_mps):
            return Read()

        def crb_mps(self, v, density, nuisance):
            return self.crb

    profile = Profile()
    monkeypatch.setattr(g, "frame_profile", lambda *a, **k: profile)
    cam = Camera.from_fov(128, 128).with_exposure(0.036)
    frame = np.full((128, 128, 3), 90.0)
    wide = g.ground_grid_blur_speed(frame, cam)
    assert wide.speed_mps is None and wide.crb_mps == 6.0 and wide.reason.startswith("no clear maximum"), wide
    profile.crb = g.MAX_OWN_BOUND_REL * 5.0
    assert g.ground_grid_blur_speed(frame, cam).speed_mps == 5.0
