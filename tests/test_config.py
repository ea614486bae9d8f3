"""Tests of the typed config loader: unknown keys, wrong types, overrides."""

import pytest

from data_tools.config import ConfigError, apply_overrides, from_dict, parse_value
from data_tools.presets import RenderConfig, preset_config


def test_defaults_and_partial_dict():
    cfg = from_dict(RenderConfig, {"width": 64, "global_speed_mps": [1, 2]})
    assert cfg.width == 64 and cfg.height == 128 and cfg.global_speed_mps == (1.0, 2.0)


@pytest.mark.parametrize("data, key", [
    ({"widht": 64}, "widht"),
    ({"width": "64"}, "width"),
    ({"width": 6.5}, "width"),
    ({"frame_avg": 1}, "frame_avg"),
    ({"global_speed_mps": [1, 2, 3]}, "global_speed_mps"),
    ({"scene_classes": ["mars"]}, "scene_classes"),
    ({"context_coupling": 1.5}, "context_coupling"),
])
def test_rejections_name_the_key(data, key):
    with pytest.raises(ConfigError, match=key):
        from_dict(RenderConfig, data)


def test_overrides():
    d = apply_overrides({"train": {"lr": 0.1}}, ["train.lr=3e-4", "train.name=abc", "model.width=0.5"])
    assert d == {"train": {"lr": 3e-4, "name": "abc"}, "model": {"width": 0.5}}
    assert parse_value("[1, 2]") == [1, 2] and parse_value("true") is True
    with pytest.raises(ConfigError):
        apply_overrides({}, ["novalue"])
    # a list whose names lack quotes is not read as one long name
    with pytest.raises(ConfigError, match="data.target.*quote"):
        apply_overrides({}, ["data.target=[vx_mps,vz_mps]"])
    assert apply_overrides({}, ['data.target=["vx_mps", "vz_mps"]']) == {"data": {"target": ["vx_mps", "vz_mps"]}}
    assert preset_config("dusk").illumination == "dusk"


def test_data_target_is_a_name_or_a_list_of_distinct_names():
    from velnet.config import load_config

    assert load_config(None, ['data.target=["vx_mps", "wy_dps"]']).data.targets == ("vx_mps", "wy_dps")
    assert load_config(None, []).data.targets == ("speed_mps",)
    for bad in ('data.target=["vx_mps", "vx_mps"]', "data.target=[]", "data.target=[1, 2]"):
        with pytest.raises(ConfigError, match="data.target"):
            load_config(None, [bad])


@pytest.mark.parametrize("override, key", [
    ("study.seeds=0", "study.seeds"),
    ("study.ladder_seeds=-1", "study.ladder_seeds"),
    ("study.split_fractions=[0.5, 0.5]", "study.split_fractions"),
    ("study.split_fractions=[0.5, 0.5, 0.5]", "split_fractions"),
])
def test_study_power_keys_are_checked(override, key):
    from velnet.experiment_config import load_experiment
    from velnet.study import registry

    with pytest.raises(ConfigError, match=key):
        cfg = load_experiment("experiments/study.toml", [override])
        domains, _ = registry.domains_and_models(registry.experiment_names(cfg.study))
        registry.render_config(domains["blurred"], cfg.study)  # the shares are the renderer's to check


def test_adamw_impl_is_checked_and_left_out_of_old_runs_keys():
    from data_tools.config import to_dict
    from velnet.config import TrainConfig, train_dict

    with pytest.raises(ConfigError, match="train.adamw_impl"):
        TrainConfig(adamw_impl="fast").validate()
    old = to_dict(TrainConfig(adamw_impl="for-loop"))
    for later in ("adamw_impl", "init_from", "velocity_weight", "velocity_solve", "sign_contrast_weight"):  # added later
        old.pop(later)
    assert train_dict(TrainConfig(adamw_impl="for-loop")) == old  # a run made before the key keeps its folder
    assert train_dict(TrainConfig())["adamw_impl"] == "fused"
    assert train_dict(TrainConfig(velocity_weight=1.0, velocity_solve="posterior"))["velocity_solve"] == "posterior"
