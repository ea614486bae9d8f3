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
