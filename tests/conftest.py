"""Shared fixtures: one tiny rendered dataset per test session."""

from __future__ import annotations

import pytest

from data_tools.presets import preset_config
from data_tools.render import render_dataset


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """A 6-sequence x 8-frame blurred dataset at 48x48 px, rendered once."""
    out = tmp_path_factory.mktemp("data") / "tiny"
    cfg = preset_config("blurred", {"n_sequences": 6, "frames_per_sequence": 8, "width": 48, "height": 48,
                                    "seed": 7})
    render_dataset(cfg, out, workers=1, progress=False)
    return out


TINY_TRAIN = ["train.epochs=2", "train.batch_size=8", "model.width=0.125", "data.image_width=48",
              "data.image_height=48", "train.precision=fp32", "train.channels_last=false", "train.threads=1"]


@pytest.fixture(scope="session")
def tiny_run(tiny_dataset, tmp_path_factory):
    """A 2-epoch width-0.125 run on the tiny dataset; returns its run folder."""
    from velnet.config import load_config
    from velnet.train import train

    out = tmp_path_factory.mktemp("runs")
    cfg = load_config(None, TINY_TRAIN + [f"data.path={str(tiny_dataset)!r}".replace("'", '"'),
                                          f'train.out_dir="{out}"', 'train.name="tiny"'])
    train(cfg, progress=False)
    return out / "tiny"


@pytest.fixture(scope="session")
def exposure_run(tmp_path_factory):
    """A 2-epoch model given the exposure time, on a tiny auto-exposure dataset under each sequence's own light."""
    from velnet.config import load_config
    from velnet.train import train

    data = tmp_path_factory.mktemp("data") / "ae"
    cfg = preset_config("kitti_camera", {"n_sequences": 6, "frames_per_sequence": 4, "width": 48, "height": 48,
                                         "seed": 3, "exposure_min_s": 0.004, "exposure_max_s": 0.036,
                                         "light_per_s": 18.6, "light_spread": 3.0})
    render_dataset(cfg, data, workers=1, progress=False)
    out = tmp_path_factory.mktemp("runs")
    cfg = load_config(None, [*TINY_TRAIN, "train.batch_size=4", "model.exposure_input=true", f'data.path="{data}"',
                             f'train.out_dir="{out}"', 'train.name="ae"'])
    train(cfg, progress=False)
    return out / "ae"
