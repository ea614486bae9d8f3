"""data_tools.ground_grid: the ground-grid model's likelihood on constructed grids, and its bound in `velnet bound`."""

import math

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from data_tools.ground_grid import GroundGridProfile, column_taper, grid_bound_mps
from velnet.cli import main


def test_the_ground_grid_reader_reads_a_box_blur_along_the_travel_and_none_on_a_sharp_grid():
    """The debiased likelihood on a constructed grid: a power-law texture (slope 2) blurred along
    the travel by a box of V T metres reads V within 10 %, and the same texture unblurred reads the search's floor
    (no interior maximum); a bright line along the travel is tapered out and the blurred grid still reads V."""
    import numpy as np


    rng = np.random.default_rng(0)
    n, spacing, exposure, speed = 128, 0.03, 0.036, 8.0
    fz, fx = np.meshgrid(np.fft.fftfreq(n, spacing), np.fft.fftfreq(n, spacing), indexing="ij")
    fabs = np.maximum(np.hypot(fz, fx), 1.0 / (n * spacing))
    spec = np.fft.fft2(rng.standard_normal((n, n))) / fabs
    box = np.sinc(speed * exposure * fz)
    rows, cols = 48, 64
    footprint = np.full(rows, 1e-3)  # no image low-pass to speak of
    sample = np.full((rows, cols), 1e-3)
    white = np.ones((rows, cols))  # white noise's periodogram, up to its level
    read = {}
    for name, gain in (("blurred", box), ("sharp", 1.0)):
        tex = np.fft.ifft2(spec * gain).real
        grid = 40 * tex[:rows, :cols] / tex.std() + rng.standard_normal((rows, cols))
        profile = GroundGridProfile(grid, footprint, footprint, sample, white, spacing, exposure)
        read[name] = profile.read(max_mps=16.0, steps=9)
        if name == "blurred":
            lined = grid.copy()
            lined[:, 50:53] += 400.0  # a lane marking: constant along the travel, far brighter than the ground
            wx = column_taper(lined)
            assert wx[47:56].max() == 0 and wx[20] > 0.9
            read["lined"] = GroundGridProfile(lined, footprint, footprint, sample, white, spacing, exposure,
                                              wx=wx).read(max_mps=16.0, steps=9)
            again = profile.read(max_mps=16.0, steps=9)  # deterministic
            assert again.speed_mps == read[name].speed_mps and np.array_equal(again.nuisance, read[name].nuisance)
    for name in ("blurred", "lined"):
        r = read[name]
        assert abs(r.speed_mps - speed) <= 0.1 * speed and not r.at_top and not r.at_floor, read
    assert read["sharp"].speed_mps == 1.0 and read["sharp"].at_floor  # no blur: the floor, with no interior maximum


def test_velnet_bound_blind_gives_the_ground_grid_models_bound_at_the_true_speed(tmp_path):
    """`velnet bound --blind` on a 128 px blur-alone render (design seed, 36 ms): crb_grid_mps is the ground-grid
    model's bound at the frame's true blur speed (grid_bound_mps on its image file), a few per cent of the speed, at
    least the known-scene bound, and within a factor 1.5 of the reader's own bound at its read; a frame with no
    exposure has none, and an image under 64 px high is refused."""
    from data_tools.camera import Camera
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset
    from velnet.baselines.ground_grid_blur import ground_grid_blur_speed
    from velnet.data import dataset_render_config

    over = {"width": 128, "height": 128, "n_sequences": 1, "frames_per_sequence": 1, "context_coupling": 0.0,
            "seed": 5, "split_fractions": (0.0, 0.0, 1.0), "exposure_s": 0.036}
    render_dataset(preset_config("blurred", over), tmp_path / "r", progress=False)
    out = tmp_path / "b.csv"
    assert main(["bound", str(tmp_path / "r"), "--out", str(out), "--blind", "--quiet"]) == 0
    row = pd.read_csv(out).iloc[0]
    assert 0.005 < row.crb_grid_rel < 0.3 and row.crb_grid_mps >= row.crb_mps, row
    assert row.crb_grid_rel == pytest.approx(row.crb_grid_mps / row.blur_speed_mps, rel=1e-4)  # the CSV's digits
    rgb = np.asarray(Image.open(tmp_path / "r" / row.image).convert("RGB"))
    cam = Camera.from_render_config(dataset_render_config(tmp_path / "r")).with_exposure(row.exposure_s)
    assert grid_bound_mps(rgb, cam, "gamma", row.blur_speed_mps) == pytest.approx(row.crb_grid_mps, rel=1e-4)
    read = ground_grid_blur_speed(rgb, cam)
    assert 1 / 1.5 < read.crb_mps / row.crb_grid_mps < 1.5, (read, row.crb_grid_mps)
    assert math.isinf(grid_bound_mps(rgb, cam.with_exposure(0.0), "gamma", row.blur_speed_mps))
    with pytest.raises(ValueError, match="64 px high"):
        grid_bound_mps(rgb[:60], cam, "gamma", row.blur_speed_mps)
