"""The benchmarks' argument handling (their measurements are run by hand: README, Benchmarks)."""

import numpy as np
import pytest

from benchmarks.blur_needed import main as blur_needed_main
from benchmarks.blur_needed import parse_variant
from benchmarks.blur_visibility import lens_blurred
from benchmarks.blur_visibility import main as blur_visibility_main


def test_parse_variant_splits_name_and_overrides():
    assert parse_variant("x2:study.exposure_scale=6.0;study.width=128") == (
        "x2", ["study.exposure_scale=6.0", "study.width=128"])
    assert parse_variant("as_is:") == ("as_is", [])
    with pytest.raises(ValueError, match="NAME"):
        parse_variant(":study.width=128")


def test_bad_arguments_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        blur_needed_main(["--variant", ":study.width=1"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        blur_visibility_main(["--optics-sigma", "0"])
    assert e.value.code == 2
    assert "--optics-sigma" in capsys.readouterr().err


def test_lens_blur_lowers_the_gradient_metric():
    """The optics reference is a real blur: it lowers the study's metric on a frame with edges."""
    import numpy as np

    from data_tools.metrics import gradient_blur_metric

    img = np.zeros((32, 32, 3), np.uint8)
    img[:, 16:] = 200
    out = lens_blurred(img, 1.0)
    assert out.dtype == np.uint8 and out.shape == img.shape
    assert gradient_blur_metric(out) < 0.8 * gradient_blur_metric(img)


def test_study_cost_counts_frames_and_sums_stages(tmp_path):
    import json

    from benchmarks.study_cost import measured_stages, split_counts
    from velnet.experiment_config import load_experiment
    from velnet.study import registry

    s = load_experiment("experiments/study.toml", []).study
    domains, _ = registry.domains_and_models(registry.experiment_names(s))
    assert split_counts(registry.render_config(domains["blurred"], s)) == {"train": 1020, "val": 180, "test": 600}
    assert split_counts(registry.render_config(domains["swap_c0"], s)) == {"train": 0, "val": 0, "test": 600}
    p = tmp_path / "timings.json"
    p.write_text(json.dumps({"stages_cpu_s": {"render blurred": 10.0, "render sharp": 5.0, "train (2 jobs, 3 models)": 30.0,
                                              "baselines (flow, blur physics)": 4.0, "exp4 (probes, metrics)": 1.0}}))
    assert measured_stages(p) == {"render": 15.0, "train": 30.0, "baselines": 4.0, "other": 1.0}


def test_render_against_a_folder_that_is_not_a_checkout_is_one_line(tmp_path, capsys):
    """`benchmarks.render --against` refuses a folder without velnet's renderer before timing anything."""
    from benchmarks import render

    assert render.main(["--against", str(tmp_path), "--sizes", "32", "--frames", "2", "--repeats", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not a velnet checkout" in err


def test_gpu_benchmark_runs_its_code_on_the_cpu(capsys):
    """benchmarks.gpu's timing code, run on the CPU at a tiny scale (on a GPU machine it runs on CUDA)."""
    from benchmarks.gpu import main as gpu_main

    assert gpu_main(["--device", "cpu", "--size", "32", "--width", "0.0625", "--batch", "2", "--steps", "1",
                     "--frames", "1"]) == 0
    out = capsys.readouterr().out
    assert "training:" in out and "inference:" in out and "frames/s" in out


def test_model_build_reference_is_the_same_model():
    """benchmarks.model_build times two recipes of one model: the same layers, shapes and names."""
    from benchmarks.model_build import reference_build
    from velnet.config import ModelConfig
    from velnet.model import build_model

    ours = {k: tuple(v.shape) for k, v in build_model(ModelConfig(width=0.0625)).vgg.state_dict().items()}
    assert ours == {k: tuple(v.shape) for k, v in reference_build(ModelConfig(width=0.0625)).state_dict().items()}


def test_blind_bound_benchmark_runs_and_prints_its_table(capsys):
    """benchmarks.blind_bound at a tiny scale: both bounds, both readers and the model-blur check on 2 frames."""
    from benchmarks.blind_bound import main as blind_main

    assert blind_main(["--frames", "2", "--size", "48"]) == 0
    out = capsys.readouterr().out
    assert "2 frames at 48 px" in out and "blind >= known on 2 of 2" in out and "CPU-s: both bounds" in out


def test_grid_fit_benchmark_prints_both_band_tables(capsys):
    """benchmarks.grid_fit on one frame: a ratio in every band of both tables, the anisotropy's row; bad input
    exits 2."""
    import numpy as np

    from benchmarks.grid_fit import BANDS_PER_M, bottom_anisotropy
    from benchmarks.grid_fit import main as grid_fit_main

    assert grid_fit_main(["--frames", "1"]) == 0
    out = capsys.readouterr().out
    for table in ("blurred, fitted at the true speed (1 frames)", "sharp twins, fitted at no blur (1 frames)"):
        rows = out.split(table)[1].splitlines()[2:2 + len(BANDS_PER_M) - 1]
        cells = [r.split()[-(len(BANDS_PER_M) - 1):] for r in rows]
        assert len(rows) == len(BANDS_PER_M) - 1 and all(r.lstrip().startswith("fz") for r in rows), rows
        assert all(float(v) > 0 for r in cells[1:] for v in r), rows  # bands with bins: a ratio each
    assert "bottom-row anisotropy" in out
    # Noise smoothed along the rows (structure along the columns) reads far above 1; smoothed along the columns, far
    # below; white noise about 1.
    from scipy.ndimage import gaussian_filter1d

    white = np.random.default_rng(0).standard_normal((64, 64))
    assert bottom_anisotropy(gaussian_filter1d(white, 6, axis=1)) > 20
    assert bottom_anisotropy(gaussian_filter1d(white, 6, axis=0)) < 0.05
    assert 0.5 < bottom_anisotropy(white) < 2
    with pytest.raises(SystemExit) as e:
        grid_fit_main(["--frames", "0"])
    assert e.value.code == 2


def test_ego_val_scores_a_perfect_a_zero_and_a_flipped_answer():
    """The ratio is 0 for the truth and 1 for zero velocity; the sign counts only the moving frames."""
    import numpy as np

    from benchmarks.ego_val import scores

    y = np.array([[1.0, -2.0], [0.5, 3.0], [-1.0, 1.0]])
    moving = np.array([True, True, False])
    ratio, sign = scores(y, y, moving)
    assert np.allclose(ratio, 0) and sign == 1.0
    ratio, _ = scores(np.zeros_like(y), y, moving)
    assert np.allclose(ratio, 1)
    flipped = y.copy()
    flipped[0] *= -1
    assert scores(flipped, y, moving)[1] == 0.5


def test_ego_sign_counts_the_rotations_sign_alone_on_the_moving_frames():
    """A flipped translation leaves the rotation's sign right; a flipped rotation does not; still frames are out."""
    import numpy as np

    from benchmarks.ego_sign import rotation_sign

    y = np.array([[1.0, 0, 0, 5.0, -1.0, 0], [0, 1.0, 0, 0, 2.0, 0], [0, 0, 1.0, 1.0, 0, 0]])
    pred = y.copy()
    pred[0, :3] *= -1  # translation flipped: the rotation still points the true way
    pred[1, 3:] *= -1  # rotation flipped
    pred[2] *= -1  # a wrong frame that is not moving
    assert rotation_sign(pred, y, np.array([True, True, False])) == 0.5
    assert np.isnan(rotation_sign(pred, y, np.zeros(3, bool)))


def _tiny_exp10(tmp_path, name: str):
    """A tiny exp10 study config (its hand-held set only) for the ego benchmarks."""
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(f"""[study]
name = "{name}"
experiments = ["exp10"]
skip_domains = ["mf_handheld_rs", "mf_car_turning", "mf_drone_agile", "mf_handheld_still"]
width = 32
height = 32
n_sequences = 8
frames_per_sequence = 2
seeds = 1
workers = 1
data_dir = "{tmp_path / 'data'}"
runs_dir = "{tmp_path / 'runs'}"
[model]
width = 0.125
[train]
epochs = 1
batch_size = 4
threads = 1
precision = "fp32"
""")
    return cfg


def test_decoder_benchmark_trains_the_studys_network_with_the_unet_and_scores_validation(tmp_path, capsys):
    from benchmarks.decoder import main as decoder_main

    cfg = _tiny_exp10(tmp_path, "dec_tiny")
    assert decoder_main([str(cfg), "--decoder", "unet"]) == 0
    out = capsys.readouterr().out
    assert "decoder unet" in out and "dense stride 2" in out
    rows = [line.split() for line in out.splitlines() if line.strip().split(" ")[0] in ("aligned", "own", "frame")]
    assert [r[0] for r in rows] == ["aligned", "own", "frame"]
    ratios = [float(r[i]) for r in rows for i in range(2, 13, 2)]
    assert all(np.isfinite(ratios)) and min(ratios) >= 0  # RMSE over zero velocity, per axis
    runs = list((tmp_path / "runs" / "dec_tiny" / "models").glob("mfnet_handheld_unet_s0-*/best.pt"))
    assert len(runs) == 1  # keyed apart from the study's own network
    assert decoder_main([str(cfg), "--decoder", "pyramid"]) == 0
    assert "dense stride 4" in capsys.readouterr().out
    # The same network with its field and depth swapped for the truth: through its own solve the true pair reads
    # the rotation near the oracle, whatever the network has learnt in one epoch.
    from benchmarks.field_swap import main as swap_main

    ck = next((tmp_path / "runs" / "dec_tiny" / "models").glob("mfnet_handheld_pyramid_s0-*/best.pt"))
    data = next((tmp_path / "data").glob("handheld-*"))
    assert swap_main([str(ck), "--data", str(data), "--noise-px", "1"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert any(x.startswith("mean of 1  true field + 1 px ") for x in out)
    assert any("field error" in x and "slope" in x for x in out)
    rotation = {}
    for v in ("network", "true depth", "true field", "both"):
        head = f"mean of 1  {v} "
        (line,) = [x for x in out if x.startswith(head) and x[len(head):].lstrip()[:1].isdigit()]
        rotation[v] = [float(r) for r in line[len(head):].split()[3:6]]  # wx, wy, wz
    assert max(rotation["both"]) < 0.3 and max(rotation["both"]) < min(rotation["network"])
    assert decoder_main([str(cfg), "--compare", "--seeds", "1"]) == 0
    out = capsys.readouterr().out
    axes = [line for line in out.splitlines() if "unet/pyramid MSE" in line]
    assert len(axes) == 6 and all("pyramid " in a and "unet " in a for a in axes)
    assert "pyramid: six-vector sign" in out and "unet: six-vector sign" in out
    # A setting's networks against the same decoder's without it.
    assert decoder_main([str(cfg), "--decoder", "pyramid", "--set", "train.sign_contrast_weight=1"]) == 0
    capsys.readouterr()
    assert decoder_main([str(cfg), "--compare", "--seeds", "1", "--with", "train.sign_contrast_weight=1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("with: train.sign_contrast_weight=1")
    assert len([line for line in out.splitlines() if "with/pyramid MSE" in line]) == 6


def test_end_to_end_benchmark_fine_tunes_the_first_stage_and_pairs_each_weight_with_the_control(tmp_path, capsys):
    import json

    import pandas as pd

    from benchmarks.end_to_end import main as e2e_main

    cfg = _tiny_exp10(tmp_path, "e2e_tiny")
    for w in ("2", "0"):
        assert e2e_main([str(cfg), "--velocity-weight", w, "--epochs", "1"]) == 0
    assert e2e_main([str(cfg), "--velocity-weight", "2", "--through", "posterior", "--epochs", "1"]) == 0
    out = capsys.readouterr().out
    assert "second stage, velocity weight 0 on the frame's" in out and out.count("aligned") == 6  # both stages' rows
    models = tmp_path / "runs" / "e2e_tiny" / "models"
    first = list(models.glob("mfnet_handheld_pyramid_s0-*/best.pt"))
    stages = {w: list(models.glob(f"mfnet_handheld_e2e_w{w}_s0-*")) for w in ("2", "0")}
    assert len(first) == 1 and all(len(v) == 1 for v in stages.values())  # the first stage trained once
    assert "val_solve_loss" in pd.read_csv(stages["2"][0] / "metrics.csv")  # the weighted run chose by it
    assert "val_solve_loss" not in pd.read_csv(stages["0"][0] / "metrics.csv")
    assert json.loads((stages["2"][0] / "config.json").read_text())["train"]["init_from"] == str(first[0])
    assert json.loads(next(models.glob("mfnet_handheld_e2e_w2_posterior_s0-*/config.json")).read_text())[
        "train"]["velocity_solve"] == "posterior"
    assert e2e_main([str(cfg), "--compare", "--weights", "0,2,2/posterior", "--epochs", "1"]) == 0
    out = capsys.readouterr().out
    axes = [line for line in out.splitlines() if "w2/w0 MSE" in line]
    assert len(axes) == 6 and all("stage1/w0 MSE" in a and "w2_posterior/w0 MSE" in a for a in axes)
    with pytest.raises(SystemExit, match="needs 0"):
        e2e_main([str(cfg), "--compare", "--weights", "2", "--epochs", "1"])


def test_motion_blur_signal_pairs_each_frame_with_its_still_twin():
    from benchmarks.motion_blur import signal

    hand, drone = (signal(p, 3, 64, 3.0) for p in ("handheld", "drone_agile"))
    for r in (hand, drone):
        assert r["diff"] > 0.5 and 0.05 < r["removed"] < 1  # the blur is in the pixels, and it removes gradient
        assert r["field90"] >= r["field"] > 0 and r["depth"] > 0 and 0 <= r["sky"] <= 1
    assert drone["sky"] == 0 and hand["sky"] > 0  # the drone looks down on its ground; the walker sees sky


def test_ego_sign_prints_the_oracles_sign_without_a_checkpoint(tmp_path, capsys):
    """With no checkpoint the benchmark gives exp10's oracle line alone: the true lines' sign, a share in [0, 1]."""
    from benchmarks.ego_sign import main as ego_sign_main
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset

    render_dataset(preset_config("handheld", {"width": 32, "height": 32, "n_sequences": 4, "frames_per_sequence": 2,
                                              "motion_labels": True, "split_fractions": (0.0, 0.0, 1.0)}),
                   tmp_path / "h", progress=False)
    assert ego_sign_main(["--data", str(tmp_path / "h"), "--min-blur-px", "0"]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith("oracle  rotation sign") and "(8 frames, 4 sequences)" in line
    assert 0.0 <= float(line.split()[3]) <= 1.0
