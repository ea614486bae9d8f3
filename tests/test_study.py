"""A tiny end-to-end `velnet run` of every experiment: CSVs, caching, byte-identical reports."""

import hashlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from velnet.cli import main

COLUMNS = {
    "exp1/metrics.csv": ["model", "test_domain", "mae_mps", "rmse_mps", "r2", "n"],
    "exp2/blur_probe.csv": ["features", "target", "regressor", "mae", "mae_lo", "mae_hi", "r2", "n"],
    "exp3/context.csv": ["model", "scene_class", "mean_pred_mps", "std_pred_mps", "true_mean_mps", "n"],
    "exp4/cross_domain.csv": ["train_domain", "test_domain", "mae_mps", "mae_frac_range", "study_mae_mps"],
    "exp4/gradient_metric.csv": ["domain", "gradient_metric"],
    "exp5/constrained.csv": ["model", "train_domain", "test_domain", "mae_mps", "rmse_mps", "r2", "r2_lo", "r2_hi",
                             "r2_seed_sd", "baseline_mae_mps", "mae_over_baseline", "ratio_lo", "ratio_hi", "n_seeds",
                             "n"],
    "exp6/blur_strength.csv": ["domain", "exposure_ms", "median_blur_px_max", "mae_mps", "baseline_mae_mps",
                               "mae_over_baseline", "ratio_lo", "ratio_hi", "ratio_seed_sd", "n_seeds", "n",
                               "n_sequences"],
    "exp6_size/training_size.csv": ["train_scale", "n_train_sequences", "model", "mae_mps", "baseline_mae_mps",
                                    "mae_over_baseline", "ratio_lo", "ratio_hi", "ratio_seed_sd", "mae_minus_1x_mps",
                                    "diff_lo", "diff_hi", "n_seeds", "n", "n_test_sequences"],
    "exp9/table1_gradient.csv": ["motion_blur", "camera", "test_set", "what", "gradient_metric", "clean_over_cell", "lo", "hi",
                                 "study_vkitti_over_kitti", "n", "n_sequences"],
    "exp9/camera_2x2.csv": ["motion_blur", "camera", "gradient_metric", "clean_over_cell", "lo", "hi", "test_set", "n",
                            "n_sequences"],
    "exp9_exposure/exposure_input.csv": ["model", "exposure_input", "test_set", "mae_mps", "baseline_mae_mps",
                                         "mae_over_baseline", "ratio_lo", "ratio_hi", "ratio_seed_sd", "r2", "n_seeds",
                                         "n", "n_test_sequences"],
    "exp9_exposure/signed_error_by_exposure.csv": ["model", "exposure_input", "tercile", "exposure_ms_lo",
                                                   "exposure_ms_hi", "signed_error_mps", "lo", "hi", "n",
                                                   "n_sequences"],
    "exp8/ego_motion.csv": ["domain", "shutter", "target", "rmse", "zero_velocity_rmse", "mean_rmse", "lo", "hi",
                            "over_zero_velocity", "ratio_lo", "ratio_hi", "mae", "n_seeds", "n", "n_test_sequences",
                            "test_set"],
    "exp8/sign.csv": ["domain", "shutter", "sign_accuracy", "lo", "hi", "n", "min_blur_px", "n_test_sequences",
                      "n_seeds", "test_set", "method"],
    "exp8/baselines.csv": ["method", "domain", "shutter", "target", "rmse", "zero_velocity_rmse", "mean_rmse", "lo",
                           "hi", "over_zero_velocity", "ratio_lo", "ratio_hi", "mae", "n_seeds", "n",
                           "n_test_sequences", "coverage", "test_set"],
    "exp9/table2_camera.csv": ["model", "home", "test_set", "what", "mae_mps", "mae_lo", "mae_hi", "over_in_domain",
                               "lo", "hi", "study_mae_mps", "mean_exposure_ms", "median_blur_px_max", "n_seeds", "n",
                               "n_test_sequences"],
    "exp7/blur_swap.csv": ["model", "context_coupling", "blur_slope", "blur_lo", "blur_hi", "scene_slope", "scene_lo",
                           "scene_hi", "n_test_sequences", "n_seeds"],
    "exp11/per_domain.csv": ["domain", "n_frames", "n_sequences", "median_blur_px_max", "rms_crb_rel",
                             "rms_crb_blind_rel", "rms_crb_grid_rel", "blind_over_known_bound", "cnn_over_crb",
                             "cnn_lo", "cnn_hi", "cnn_n",
                             "single_image_ground_blur_over_crb", "single_image_ground_blur_lo",
                             "single_image_ground_blur_hi", "single_image_ground_blur_n",
                             "single_image_blind_ml_over_crb", "single_image_blind_ml_lo", "single_image_blind_ml_hi",
                             "single_image_blind_ml_n", "oracle_ml_over_crb", "oracle_ml_lo", "oracle_ml_hi",
                             "oracle_ml_n", "cnn_over_blind", "cnn_blind_lo", "cnn_blind_hi",
                             "single_image_ground_blur_over_blind", "single_image_ground_blur_blind_lo",
                             "single_image_ground_blur_blind_hi", "single_image_blind_ml_over_blind",
                             "single_image_blind_ml_blind_lo", "single_image_blind_ml_blind_hi",
                             "single_image_blind_ml_over_grid", "single_image_blind_ml_grid_lo",
                             "single_image_blind_ml_grid_hi", "crb_share_of_cnn_mse", "texture_share_of_cnn_gap"],
    "exp11/blind_reader.csv": ["domain", "n_sequences", "n_min_blur", "n_read", "measured", "measured_lo",
                               "measured_hi", "rel_rms", "rel_rms_lo", "rel_rms_hi", "median_abs_rel",
                               "rms_over_own_crb", "mae_mps", "mean_mae_mps", "mae_over_mean", "mae_over_mean_lo",
                               "mae_over_mean_hi"],
    "exp10/ego_motion.csv": ["method", "domain", "shutter", "target", "rmse", "zero_velocity_rmse", "mean_rmse", "lo",
                             "hi", "over_zero_velocity", "ratio_lo", "ratio_hi", "over_prior", "prior_lo",
                             "prior_hi", "mae", "n_seeds", "n", "n_test_sequences", "test_set", "size_px"],
    "exp10/posterior_fit.csv": ["test_set", "seed_index", "sign_temperature", "log10_scale_vx_mps",
                                "log10_scale_vy_mps", "log10_scale_vz_mps", "log10_scale_wx_dps", "log10_scale_wy_dps",
                                "log10_scale_wz_dps"],
    "controls.csv": ["control", "measure", "value", "lo", "hi", "target", "met", "judged", "n_test_sequences",
                     "n_seeds"],
}


def _argv(root):
    """`velnet run` on the quickstart config shrunk to seconds, every set of every experiment in it."""
    sets = ["study.name=tiny", "study.width=32", "study.height=32", "study.n_sequences=4",
            "study.frames_per_sequence=6", "study.probe_frames=30", "study.blur_probe_frames=60", "study.workers=1",
            "train.epochs=1", "study.seeds=2", "study.ladder_seeds=1",
            'study.experiments=["exp1", "exp2", "exp3", "exp4", "exp5", "exp6", "exp6_size", "exp7", "exp8", '
            '"exp9", "exp9_exposure", "exp10", "exp11"]', "study.bound_draws=10", "study.bound_oracle_frames=2",
            "model.width=0.0625", "train.batch_size=6", "study.skip_domains=[]", f'study.data_dir="{root}/data"',
            f'study.runs_dir="{root}/runs"', f'study.reports_dir="{root}/reports"']
    return ["run", "experiments/quickstart.toml", "--quiet"] + sum([["--set", s] for s in sets], [])


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Run the tiny study once; returns its root."""
    root = tmp_path_factory.mktemp("study")
    assert main(_argv(root)) == 0
    # Later runs rewrite timings.json; keep the first run's, which trained everything.
    (root / "first_timings.json").write_bytes((root / "runs" / "tiny" / "timings.json").read_bytes())
    return root


def test_every_csv_has_columns_and_finite_values(study):
    for rel, cols in COLUMNS.items():
        df = pd.read_csv(study / "reports" / rel)
        assert list(df.columns) == cols, rel
        assert len(df) > 0
        # Intervals need two test sequences; the tiny study has one in some domains (tests/test_stats.py covers them).
        # exp8: an axis the tiny renders do not move has no ratio, a set without 3 px of blur no sign share.
        # controls: `met` is empty where a control is not judged (the tiny study: 2 seeds, a few sequences).
        # exp11: at 32 px the ground-blur physics measures no frame, and a frame without 2 px of blur has no oracle;
        # its blind bound needs a ground patch of 16 px below the horizon, which 32 px frames may not have.
        # exp10: over_prior is a learned method's; the oracle, VO and bound rows have none; a rolling shutter's
        # model has no sign to temper.
        # exp11's blind reader reads frames of 128 px or more, and the ground-grid bound is taken on them: at 32 px
        # the reader's counts alone are numbers.
        cols = [c for c in cols if rel != "exp11/blind_reader.csv" or c.startswith("n_")]
        num = df[[c for c in cols if c not in ("study_mae_mps", "ratio_seed_sd", "r2_seed_sd", "lo", "hi",
                                                "over_zero_velocity", "sign_accuracy", "met",
                                                "single_image_ground_blur_over_crb", "oracle_ml_over_crb",
                                                "crb_share_of_cnn_mse", "single_image_blind_ml_over_crb",
                                                "single_image_ground_blur_over_blind", "single_image_blind_ml_over_blind",
                                                "rms_crb_blind_rel", "blind_over_known_bound", "cnn_over_blind",
                                                "rms_crb_grid_rel", "single_image_blind_ml_over_grid",
                                                "texture_share_of_cnn_gap", "over_prior", "sign_temperature")
                  and not c.endswith(("_lo", "_hi"))]].select_dtypes("number")
        assert np.isfinite(num.to_numpy(dtype=float)).all(), rel
    controls = pd.read_csv(study / "reports" / "controls.csv")
    assert not controls.judged.any() and controls.met.isna().all()  # a smoke-scale study judges nothing
    c22 = pd.read_csv(study / "reports" / "exp9" / "camera_2x2.csv")
    assert c22.motion_blur.dtype == bool and c22.camera.dtype == bool
    assert set(zip(c22.motion_blur, c22.camera)) == {(False, False), (True, False), (False, True), (True, True)}
    for exp in ("exp1", "exp2", "exp3", "exp4", "exp5", "exp6", "exp6_size", "exp7", "exp8", "exp9", "exp9_exposure",
                "exp10", "exp11"):
        text = (study / "reports" / exp / "README.md").read_text()
        assert "git revision" in text and "| " in text
        # where it was made, without the matmul figure that moves between runs on one host
        assert "Made on " in text and "bf16 in hardware: " in text and "torch " in text and "GFLOP/s" not in text
    top = (study / "reports" / "README.md").read_text()
    assert "Made on " in top and "GFLOP/s" in top
    assert "[exp4](exp4/README.md)" in top and "[exp6](exp6/README.md)" in top
    # The controls table names every control with its target and whether it was met.
    assert "## Controls" in top and "positive: constrained" in top and "(drone_c0)" in top
    assert "negative: no blur, no context (sharp_c0)" in top
    assert "positive: blur alone through the KITTI-like camera (kitti_camera_c0)" in top
    assert "positive: the exposure input under auto exposure (camera_ae_c0)" in top
    assert "oracle ML reaches the bound" in top and "positive: the oracle's true field and depth" in top
    assert (study / "reports" / "exp1" / "predictions.png").stat().st_size > 1000


def test_controls_are_judged_only_at_the_powered_scale(tmp_path):
    from velnet.controls import NO_SKILL_RATIO, control_row
    from velnet.study import report

    def table(n_seq, n_seeds, out):
        """The controls table of a study whose every control rests on n_seq test sequences and n_seeds seeds."""
        rows = [control_row("positive: blur alone (blurred_c0)", "MAE / mean baseline", 0.34, 0.30, 0.38, "<=", 0.5,
                            n_seq, n_seeds),
                control_row("positive: drone", "MAE / mean baseline", 0.97, 0.93, 1.01, "<=", 0.7, n_seq, n_seeds),
                control_row("negative: sharp_c0", "MAE / mean baseline", 0.89, 0.82, 0.97, ">=", NO_SKILL_RATIO, n_seq,
                            n_seeds)]
        out.mkdir()
        text = "\n".join(report._controls(pd.DataFrame([{"experiment": "exp4", **r} for r in rows]), out))
        return pd.read_csv(out / "controls.csv", keep_default_na=False), text

    smoke, smoke_text = table(54, 1, tmp_path / "smoke")
    assert (smoke.judged == False).all() and (smoke.met == "").all()  # noqa: E712 (a column of bools)
    assert smoke_text.count("not judged: smoke scale (54 sequences, 1 seed)") == 3 and "**no**" not in smoke_text
    assert "resamples test sequences only" in smoke_text
    powered, powered_text = table(200, 5, tmp_path / "powered")
    assert (powered.judged == True).all() and list(powered.met) == [True, False, False]  # noqa: E712
    assert "not judged" not in powered_text and powered_text.count("**no**") == 2
    assert "(test sequences and training seeds resampled together)" in powered_text
    few_seeds, _ = table(200, 2, tmp_path / "two_seeds")
    assert not few_seeds.judged.any()


def test_second_run_builds_nothing(study, capsys):
    assert main(_argv(study)) == 0
    assert "built this time: rendered 0, trained 0, features 0" in capsys.readouterr().out


def test_reports_regenerate_byte_identically(study):
    def digest():
        return {p.relative_to(study / "reports").as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in sorted((study / "reports").rglob("*")) if p.is_file()}
    before = digest()
    import shutil
    shutil.rmtree(study / "reports")
    assert main(["report", "tiny", "--runs-dir", str(study / "runs"), "--reports-dir", str(study / "reports")]) == 0
    assert digest() == before


def test_report_of_unknown_study(tmp_path, capsys):
    assert main(["report", "nothing", "--runs-dir", str(tmp_path)]) == 2
    assert "no results" in capsys.readouterr().err


def test_dataset_path_in_place_of_a_render(tmp_path, tiny_dataset):
    import json

    argv = _argv(tmp_path)
    argv += ["--set", f'study.datasets=["blurred={tiny_dataset}"]', "--set", 'study.experiments=["exp1"]',
             "--set", "study.name=real"]
    assert main(argv) == 0
    res = json.loads((tmp_path / "runs" / "real" / "results" / "exp1.json").read_text())
    assert res["meta"]["datasets"]["blurred"] == str(tiny_dataset)
    assert main(argv[:-2] + ["--set", 'study.datasets=["mars=/x"]', "--set", "study.name=bad"]) == 2


def test_models_trained_side_by_side_first(study):
    import json

    # quickstart.toml sets study.train_jobs = 2: every model the experiments list is trained up front,
    # in two worker processes, before any experiment runs (none is trained lazily afterwards).
    timings = json.loads((study / "first_timings.json").read_text())
    stages = timings["stages_s"]
    # 44 tags; the tiny study's study.seeds = 2 trains the controls', exp7's, exp8's, exp9's, exp9_exposure's and
    # exp10's 31 seeded tags twice (exp6's ladder-only rungs and exp6_size's sizes once: study.ladder_seeds = 1, which
    # exp11 reads too, adding no model of its own): 75 runs.
    stage = "train (2 jobs, 75 models)"
    assert stage in stages, sorted(stages)
    assert not any(k.startswith("train velocity") or k.startswith("train othertask") for k in stages)
    # The two training processes' CPU-seconds are counted in the stage that started them. The parent only waits
    # on the pool (its own CPU there is a few per cent of the wall time), so half the wall time proves it even on
    # a host busy with other work, where two one-thread jobs get less than two cores.
    assert timings["stages_cpu_s"][stage] > 0.5 * stages[stage]
    assert timings["host"]["matmul_fp32_gflops_start"] > 0 and 0 <= timings["host"]["steal_share"] < 1
    assert timings["total_cpu_s"] == pytest.approx(sum(timings["stages_cpu_s"].values()))


def test_an_experiment_must_list_the_models_it_reads(study, tmp_path):
    from velnet.experiment_config import load_experiment
    from velnet.study.context import Context

    argv = _argv(study)
    sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
    cfg = load_experiment("experiments/quickstart.toml",
                          [s for s in sets if not s.startswith("study.runs_dir")] + [f'study.runs_dir="{tmp_path}"'])
    st = Context(cfg, progress=False)
    st.running = "exp5"
    with pytest.raises(RuntimeError, match="USES_MODELS"):
        st.model("velocity_blurred")


def test_a_study_of_one_experiment_renders_only_its_domains(tmp_path, capsys):
    """exp5 alone renders the domains of the models it reads, not every domain (calibration rows ask no renders)."""
    from velnet.experiments import exp5_constrained, uses_models
    from velnet.study import registry

    _, models = registry.domains_and_models(("exp5",))
    needed = {models[t][0] for t in uses_models(exp5_constrained)}
    assert main(_argv(tmp_path) + ["--set", 'study.experiments=["exp5"]', "--set", "study.name=only5"]) == 0
    built = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("built this time"))
    assert f"rendered {len(needed)}," in built, built
    assert len([p for p in (tmp_path / "data").iterdir() if p.is_dir()]) == len(needed)


def test_a_study_leaves_out_the_sets_it_skips(tmp_path, capsys):
    """study.skip_domains: exp8 on one of its six sets renders that set, trains its one model, reports its rows."""
    from velnet.experiments import exp8_ego_motion

    keep = "ego_car_sharp"
    skip = "[" + ", ".join(f'"{d}"' for d in exp8_ego_motion.SETS if d != keep) + "]"
    assert main(_argv(tmp_path) + ["--set", 'study.experiments=["exp8"]', "--set", "study.name=skip8",
                                   "--set", f"study.skip_domains={skip}"]) == 0
    built = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("built this time"))
    assert "rendered 1, trained 2," in built, built  # its two seeds (study.seeds = 2)
    reports = next(p for p in tmp_path.rglob("ego_motion.csv") if "exp8" in str(p))
    assert set(pd.read_csv(reports).test_set) == {keep}
    assert main(_argv(tmp_path) + ["--set", 'study.experiments=["exp8"]', "--set", "study.name=skip8b",
                                   "--set", 'study.skip_domains=["nope"]']) == 2
    assert "study.skip_domains: unknown domain 'nope'" in capsys.readouterr().err


def test_stage_cpu_seconds_are_exclusive_and_count_children():
    import subprocess
    import sys
    import time

    from velnet.study.timing import StageTimer

    def spin(seconds):
        end = time.process_time() + seconds
        while time.process_time() < end:
            pass

    timer = StageTimer()
    with timer("outer"):
        spin(0.3)
        with timer("inner"):
            spin(0.6)
        with timer("child"):
            subprocess.run([sys.executable, "-c", "import time\nend = time.process_time() + 0.5\n"
                            "while time.process_time() < end: pass"], check=True)
    cpu = timer.cpu_seconds
    assert 0.25 <= cpu["outer"] <= 0.5 and 0.55 <= cpu["inner"] <= 0.8 and cpu["child"] >= 0.45, cpu


def test_study_test_seed_reaches_every_domain_render():
    from velnet.experiment_config import load_experiment
    from velnet.experiments.exp7_blur_swap import SWAP_SEED
    from velnet.study import registry

    cfg = load_experiment("experiments/quickstart.toml", ["study.test_seed=7"])
    domains, _ = registry.domains_and_models(cfg.study.experiments)
    # exp7's swap sets are test sets alone, drawn from exp7's own seed: no training world reappears in them.
    swap = {d for d in domains if d.startswith("swap_")}
    assert len(swap) == 3
    assert {registry.render_config(domains[d], cfg.study).test_seed for d in domains if d not in swap} == {7}
    for d in swap:
        rc = registry.render_config(domains[d], cfg.study)
        assert rc.seed == rc.test_seed == SWAP_SEED and rc.split_fractions == (0.0, 0.0, 1.0) and rc.blur_speed_swap
    plain = load_experiment("experiments/quickstart.toml", [])
    assert {registry.render_config(domains[d], plain.study).test_seed for d in domains if d not in swap} == {None}


def test_seeds_reach_controls_and_ladder():
    from velnet.experiment_config import load_experiment
    from velnet.study import registry

    s = load_experiment("experiments/study.toml", []).study
    exps = registry.experiment_names(s)
    assert registry.seeds_of("velocity_constrained", exps, s) == 5  # a control
    assert registry.seeds_of("velocity_blurred_c0", exps, s) == 5  # a control and a ladder end: the larger
    assert registry.seeds_of("velocity_blurred_c0_x250", exps, s) == 3  # ladder only
    assert registry.seeds_of("othertask_depth", exps, s) == 1
    rc = registry.render_config(registry.domains_and_models(exps)[0]["blurred"], s)
    from data_tools.render import assign_splits
    parts = list(assign_splits(rc).values())
    assert (parts.count("test"), parts.count("val"), parts.count("train")) == (200, 60, 340)
    # exp6's training-size rung: 0.5x and 2x the training sequences, validation and test as large as validation.
    for d, n_train in (("blurred_c0_n050", 170), ("blurred_c0_n200", 680)):
        parts = list(assign_splits(registry.render_config(registry.domains_and_models(exps)[0][d], s)).values())
        assert (parts.count("test"), parts.count("val"), parts.count("train")) == (60, 60, n_train)
    assert registry.seeds_of("velocity_blurred_c0_n200", exps, s) == 3


def test_exp8_sign_rows_and_controls():
    from velnet.controls import judged
    from velnet.experiments import exp8_ego_motion as e8

    rng = np.random.default_rng(0)
    seqs = np.repeat(np.arange(40), 3)
    speed = rng.uniform(2, 20, len(seqs))
    blur = np.full(len(seqs), 5.0)
    backwards = np.repeat(rng.integers(0, 2, 40), 3).astype(bool)
    v = np.zeros((len(seqs), 6))
    v[:, 2] = np.where(backwards, -speed, speed)
    # A vector prediction of the right sign, one of the wrong sign, and a sign head that is right 3 times in 4.
    assert e8._travel_right(v, v[None]).all() and not e8._travel_right(v, -v[None]).any()
    said_backwards = np.where(rng.uniform(size=(1, len(seqs))) < 0.75, backwards, ~backwards)
    head = said_backwards == backwards[None]
    rows = e8._sign_rows("ego_car", head, speed, blur, seqs, 0, e8.SIGN_METHOD)
    assert [r["min_blur_px"] for r in rows] == [0.0, e8.SIGN_BLUR_PX] and rows[0]["method"] == e8.SIGN_METHOD
    assert rows[0]["sign_accuracy"] == pytest.approx(head.mean()) and rows[0]["lo"] < 0.75 < rows[0]["hi"]
    slow = e8._sign_row("ego_car", head, np.zeros(len(seqs)), blur, seqs, 0)
    assert slow["n"] == 0 and np.isnan(slow["sign_accuracy"])
    rolling = [{**r, "shutter": "rolling", "test_set": "ego_car_rs"} for r in rows]
    names = {c["control"]: c for c in e8._controls([], rows + rolling)}
    # The global shutter's sign head is the negative control (at chance), the rolling one's the >= 90 % target.
    neg = names["negative: sign of travel, global shutter (driving, sign head)"]
    assert neg["target"] == f"<= {e8.SIGN_CHANCE_HI:g}" and not judged(neg["lo"], neg["hi"], "<=", e8.SIGN_CHANCE_HI)
    assert not neg["judged"] and neg["met"] is None  # 40 test sequences: too few to give a verdict
    assert f"target: sign of travel, rolling shutter, blur >= {e8.SIGN_BLUR_PX:g} px (driving, sign head)" in names


def test_the_kitti_bound_joins_the_top_readme_where_it_was_generated(tmp_path):
    from velnet.study import report

    assert report._kitti_bound(tmp_path) == []
    (tmp_path / "kitti_bound").mkdir()
    (tmp_path / "kitti_bound" / "README.md").write_text("# The bound at KITTI\n\n| a |\n|---|\n| 1 |\n\nPer frame: table.csv.\n")
    lines = report._kitti_bound(tmp_path)
    assert lines[0] == "## The bound at KITTI" and "| 1 |" in lines and any("(kitti_bound/table.csv)" in x for x in lines)


def test_a_run_from_empty_twice_reproduces_its_reports(tmp_path):
    """Two runs from empty folders on one host write the same report bytes; only the sitting's matmul figure,
    a measurement each run takes of the machine (the reports name it), may differ."""
    import re
    import shutil

    argv = _argv(tmp_path) + ["--set", 'study.experiments=["exp5"]', "--set", "study.name=twice"]

    def reports():
        out = {}
        for p in sorted((tmp_path / "reports").rglob("*")):
            if p.is_file():
                data = p.read_bytes()
                if p.suffix == ".md":
                    data = re.sub(rb"matmul \d+ GFLOP/s", b"matmul N GFLOP/s", data)
                out[p.relative_to(tmp_path / "reports").as_posix()] = hashlib.sha256(data).hexdigest()
        return out

    assert main(argv) == 0
    first = reports()
    for d in ("data", "runs", "reports"):
        shutil.rmtree(tmp_path / d)
    assert main(argv) == 0
    assert {"README.md", "controls.csv", "exp5/README.md", "exp5/constrained.csv"} <= set(first) and reports() == first


def test_exp12s_law_recovers_a_known_floor_and_exponent():
    """fit_law on constructed predictions whose RMSE / CRB follows c + a N^-alpha exactly (one seed, no noise)."""
    from velnet.experiments.exp12_scaling import fit_law

    rng = np.random.default_rng(0)
    n_frames, crb = 400, 0.1
    speeds = rng.uniform(1, 30, n_frames)
    sign = rng.choice([-1.0, 1.0], n_frames)
    points = []
    for n in (170, 340, 680, 1360, 2720):
        ratio = 2.5 + 40.0 * n ** -0.6
        points.append({"variant": "plain", "n_train_sequences": n, "width": 0.25,
                       "cnn_mps": [list(speeds + sign * ratio * crb)]})
    res = {"frames": [{"speed_mps": float(v), "crb_mps": crb, "sequence": k} for k, v in enumerate(speeds)],
           "points": points, "size_px": 128}
    law = fit_law(res, n_boot=20)
    assert law["c"] == pytest.approx(2.5, abs=0.1) and law["alpha"] == pytest.approx(0.6, abs=0.05)
    assert law["n_at_2x"] == np.inf  # a floor above 2 never reaches 2x
    for p in points:  # a floor below 2: the scale at which the fit reaches 2x
        p["cnn_mps"] = [list(speeds + sign * (1.0 + 40.0 * p["n_train_sequences"] ** -0.6) * crb)]
    law = fit_law(res, n_boot=20)
    assert law["n_at_2x"] == pytest.approx(40.0 ** (1 / 0.6), rel=0.1)


def test_exp11s_two_yardsticks_on_constructed_frames():
    """Errors exactly 3x the known-scene bound, whose blind bound is 2x it: the CNN is 1.5x the blind bound and the
    texture's price is (2^2 - 1) / (3^2 - 1) of its gap; frames from before the blind columns leave them empty."""
    from velnet.experiments.exp11_bound import _tables, texture_share

    rng = np.random.default_rng(0)
    speeds = rng.uniform(2, 30, 60)
    crb = 0.02 * speeds
    sign = rng.choice([-1.0, 1.0], 60)
    frames = [{"domain": "d", "sequence": k, "speed_mps": float(v), "blur_px_max": 10.0, "crb_mps": float(c),
               "crb_blind_mps": float(2 * c), "cnn_mps": [float(v + s * 3 * c)], "physics_mps": float(v + s * 6 * c),
               "blind_ml_mps": float("nan"), "ml_rmse_mps": float(c), "efficiency": 1.0}
              for k, (v, c, s) in enumerate(zip(speeds, crb, sign))]
    row = _tables({"frames": frames})[0].iloc[0]
    assert row.cnn_over_crb == pytest.approx(3.0) and row.blind_over_known_bound == pytest.approx(2.0)
    assert row.cnn_over_blind == pytest.approx(1.5) and row.single_image_ground_blur_over_blind == pytest.approx(3.0)
    assert row.texture_share_of_cnn_gap == pytest.approx(3.0 / 8.0)
    assert row.single_image_blind_ml_n == 0 and np.isnan(row.single_image_blind_ml_over_blind)
    assert np.isnan(texture_share(0.9, 2.0))  # under the known bound: no gap to share
    from velnet.experiments.exp11_bound import _frames, _worse_than_the_mean

    assert _worse_than_the_mean(_frames({"frames": frames})) == []  # every reader here beats the mean speed
    for f, v in zip(frames, speeds):
        f["blind_ml_mps"] = float(60.0 - v)  # a reader that answers the opposite of the truth
    worse = _worse_than_the_mean(_frames({"frames": frames}))
    assert len(worse) == 1 and "single_image_blind_ml on d" in worse[0] and "60 frames" in worse[0]
    old = [{k: v for k, v in f.items() if k not in ("crb_blind_mps", "blind_ml_mps")} for f in frames]
    row = _tables({"frames": old})[0].iloc[0]
    assert row.cnn_over_crb == pytest.approx(3.0) and np.isnan(row.cnn_over_blind)
    assert np.isnan(row.rms_crb_grid_rel) and np.isnan(row.single_image_blind_ml_over_grid)  # no grid bound then
    # The ground-grid reader 6x the known bound, its own model's bound 4x it: 1.5x its model's bound.
    for f, v, c, s in zip(frames, speeds, crb, sign):
        f.update(blind_ml_mps=float(v + s * 6 * c), crb_grid_mps=float(4 * c))
    row = _tables({"frames": frames})[0].iloc[0]
    assert row.single_image_blind_ml_over_grid == pytest.approx(1.5) and row.rms_crb_grid_rel == pytest.approx(0.08)


def test_exp11s_blind_reader_is_judged_as_a_study_baseline_on_every_sequence():
    """Reads 2 % off with a bound of 2 %, 10 of 200 frames unread: measured 0.95, relative RMS 0.02, its own bound's
    ratio 1, far under half the mean's MAE: three judged controls met on blurred_c0, none on another domain; a run
    from before the reader has none."""
    from velnet.experiments.exp11_bound import blind_reader_table, controls

    rng = np.random.default_rng(1)
    speeds = rng.uniform(5, 30, 200)
    noise = rng.standard_normal(200)
    reads = []
    for domain in ("blurred_c0", "blurred_c0_x250"):
        for k, v in enumerate(speeds):
            est = v * (1 + 0.02 * noise[k]) if k >= 10 else float("nan")
            reads.append({"domain": domain, "sequence": k, "speed_mps": float(v), "blur_px_max": float(1.8 * v),
                          "blind_ml_mps": float(est), "blind_crb_mps": float(0.02 * v)})
    res = {"frames": [], "blind_reads": reads, "train_mean_mps": {"blurred_c0": 18.0, "blurred_c0_x250": 18.0}}
    t = blind_reader_table(res).set_index("domain")
    r = t.loc["blurred_c0"]
    assert r.n_sequences == 200 and r.n_read == 190 and r.measured == pytest.approx(0.95)
    assert r.measured_lo < 0.95 < r.measured_hi and r.rel_rms == pytest.approx(0.02, rel=0.15)
    assert r.rms_over_own_crb == pytest.approx(1.0, rel=0.15) and r.mae_over_mean_hi < 0.1
    c = [row for row in controls(res) if "blind ML" in row["control"]]
    assert len(c) == 3 and all(row["judged"] and row["met"] for row in c)
    assert all("blurred_c0," in row["control"] for row in c)
    assert blind_reader_table({"frames": []}).empty and controls({"frames": []}) == []


def test_exp10s_bound_row_is_the_rms_bound_over_zero_velocity():
    """The bound row per axis: RMS(crb) / RMS(y) on the frames whose bound is finite, an interval around it."""
    from velnet.experiments.exp10_motion_field import bound_rows

    rng = np.random.default_rng(0)
    y = rng.normal(0, 2.0, (40, 6))
    crb = np.abs(y) * 0.0 + np.linspace(0.1, 0.6, 6)  # each axis one bound on every frame
    crb[0, 5] = np.inf  # a frame that holds nothing on wz: left out of that axis
    rows = bound_rows("handheld", "global", "mf_handheld", y, crb, np.zeros(6), np.arange(40) // 2, 0)
    assert [r["method"] for r in rows] == ["bound"] * 6 and [r["n"] for r in rows] == [40] * 5 + [39]
    for k, r in enumerate(rows):
        keep = np.isfinite(crb[:, k])
        expect = crb[keep, k][0] / np.sqrt((y[keep, k] ** 2).mean())
        assert r["over_zero_velocity"] == pytest.approx(expect) and r["ratio_lo"] <= expect <= r["ratio_hi"]
        assert r["rmse"] == pytest.approx(crb[keep, k][0]) and r["n_test_sequences"] == 20


def test_exp10s_sign_rows_of_the_bound_and_the_oracle():
    """The bound's sign row is the mean ideal accuracy of the frames of >= SIGN_BLUR_PX; the oracle's six-vector is
    turned to travel forwards, so its rotation keeps the sign the frame gives it relative to that travel."""
    from velnet.experiments.exp10_motion_field import SIGN_BLUR_PX, forward_travel, sign_share

    ideal = np.r_[np.full(10, 1.0), np.full(10, 0.5), [0.9]]
    blur = np.r_[np.full(20, 5.0), [SIGN_BLUR_PX - 1]]  # the last frame too faint to count
    row = sign_share("bound", "mf_handheld", ideal[None], blur, np.arange(21) // 2, 0, 0)
    assert row["sign_accuracy"] == pytest.approx(0.75) and row["lo"] < 0.75 < row["hi"]
    assert (row["method"], row["n"], row["n_test_sequences"], row["n_seeds"]) == ("bound", 20, 10, 0)
    pred = np.array([[0.1, 0.0, -1.2, 0.3, -0.2, 0.1], [0.1, 0.0, 1.2, 0.3, -0.2, 0.1]])
    np.testing.assert_array_equal(forward_travel(pred), [-pred[0], pred[1]])


def test_exp10s_controls_judge_every_learned_axis_against_zero_velocity_and_every_interval_coverage():
    from velnet.experiments.exp10_motion_field import controls

    axis = {"domain": "handheld", "shutter": "global", "test_set": "mf_handheld", "target": "vx_mps",
            "over_zero_velocity": 1.02, "ratio_lo": 0.98, "ratio_hi": 1.07, "n_test_sequences": 200, "n_seeds": 3}
    cov = {"test_set": "mf_handheld", "target": "wx_dps", "coverage": 0.9, "coverage_lo": 0.86,
           "coverage_hi": 0.94, "n_test_sequences": 200, "n_seeds": 3}
    still = {**axis, "method": "motion_field", "shutter": "still", "test_set": "mf_handheld_still",
             "target": "vz_mps", "over_zero_velocity": 0.26, "ratio_lo": 0.25, "ratio_hi": 0.27, "over_prior": 1.0,
             "prior_lo": 0.97, "prior_hi": 1.03}
    res = {"axes": [{**axis, "method": m} for m in ("motion_field", "direct", "oracle")] + [still],
           "coverage": [cov], "vs_direct": [], "sign": []}
    rows = {r["control"]: r for r in controls(res)}
    never = [c for c in rows if "never worse" in c]
    assert never == ["target: motion_field never worse than zero velocity (mf_handheld, vx_mps)",
                     "target: direct never worse than zero velocity (mf_handheld, vx_mps)"]  # not the still twin's
    assert all(rows[c]["target"] == "<= 1.05" and rows[c]["hi"] == 1.07 for c in never)
    # The still twin answers the prior's mean: judged against the prior's RMSE, not zero velocity's (a walker's
    # forward speed makes "not moving" a poor answer a frame that holds nothing rightly beats).
    twin = rows["negative: the still twin no better than the prior (mf_handheld_still, vz_mps)"]
    assert (twin["value"], twin["lo"], twin["target"]) == (1.0, 0.97, ">= 0.9")
    covered = [r for c, r in rows.items() if "intervals cover" in c]
    assert [r["target"] for r in covered] == [">= 0.85", "<= 0.95"]


def test_exp10_names_the_answers_worse_than_no_answer_and_scores_the_prior_and_the_rotations_sign():
    from velnet.experiments.exp10_motion_field import _over_prior, _sign_row, _worse_than_no_answer

    rng = np.random.default_rng(0)
    y = np.column_stack([rng.normal(1.3, 0.2, 60), rng.normal(0.0, 30.0, 60)])
    mean, seqs = np.array([1.3, 0.0]), np.arange(60) // 3
    prior = np.broadcast_to(mean, (2, 60, 2))
    rows = _over_prior(y, prior, mean, seqs, 0)
    assert [r["over_prior"] for r in rows] == pytest.approx([1.0, 1.0])  # the prior's own answer: 1 on each axis
    assert all(r["prior_lo"] <= 1.0 <= r["prior_hi"] for r in rows)
    axes = pd.DataFrame([{"method": "two_frame_vo", "test_set": "mf_drone_agile", "target": "vz_mps",
                          "over_zero_velocity": 19.4, "ratio_lo": 15.0, "ratio_hi": 24.0},
                         {"method": "motion_field", "test_set": "mf_drone_agile", "target": "vz_mps",
                          "over_zero_velocity": 1.02, "ratio_lo": 0.98, "ratio_hi": 1.07},
                         {"method": "bound", "test_set": "mf_drone_agile", "target": "vz_mps",
                          "over_zero_velocity": 2.0, "ratio_lo": 1.5, "ratio_hi": 2.5}])
    lines = _worse_than_no_answer(axes)
    assert len(lines) == 2 and "two_frame_vo on mf_drone_agile: vz_mps 19.4" in lines[0] and lines[1] == ""
    assert _worse_than_no_answer(axes.iloc[1:2]) == []
    # The sign row reads the rotation: a forward speed of the right sign does not make a wrong turn right.
    y6 = np.tile([0.0, 0.0, 25.0, 0.0, 2.0, 0.0], (30, 1))  # a car at 25 m/s turning at 2 deg/s
    wrong_turn = np.tile([0.0, 0.0, 25.0, 0.0, -2.0, 0.0], (1, 30, 1))  # in raw units the dot product is > 0
    row = _sign_row("motion_field", "mf_handheld_rs", y6, wrong_turn, np.full(30, 5.0), np.arange(30) // 3, 0)
    assert row["sign_accuracy"] == 0.0 and row["n"] == 30


def test_a_models_train_overrides_scale_the_studys_epochs():
    from pathlib import Path

    from velnet.experiment_config import load_experiment
    from velnet.study.registry import train_config

    cfg = load_experiment(str(Path(__file__).resolve().parents[1] / "experiments" / "exp12_scaling.toml"))
    assert train_config(cfg, "speed_mps", "d", 0, {"train.epochs_scale": 8 ** -0.5}).train.epochs == 6
    assert train_config(cfg, "speed_mps", "d", 0, {"train.epochs_scale": 2.0}).train.epochs == 32
    assert train_config(cfg, "speed_mps", "d", 1, {"dilation": 4}).model.dilation == 4


def _cited(reports: Path, src) -> float:
    """The number a finding's source names, read from its table here (not through velnet.study.findings)."""
    df = pd.read_csv(reports / src.table)
    for k, v in src.row:
        df = df[np.isclose(pd.to_numeric(df[k]), float(v))] if isinstance(v, (int, float)) else df[df[k].astype(str) == str(v)]
    assert len(df) == 1, (src, len(df))
    return float(df[src.column].iloc[0])


def test_the_findings_quote_their_tables(study):
    from velnet.study.findings import findings, fmt

    reports = study / "reports"
    top = (reports / "README.md").read_text()
    assert top.index("## What the study found") < top.index("## Headline numbers")
    assert "smoke-scale run: these sentences show the section working" in top
    found, absent = findings(reports)
    titles = [f.title for f in found]
    for name in ("exp7", "exp6", "exp9", "exp9_exposure", "exp11", "exp10", "exp1"):
        assert any(f"({name})" in t for t in titles), (name, titles)
    assert absent == ["scaling"]  # the tiny study runs no exp12
    for f in found:
        assert f.text in top and f"]({f.link})" in top
        assert (reports / f.link).is_file()
        assert f.numbers, f.title
        for text, src in f.numbers:
            assert text in f.text
            assert text == fmt(_cited(reports, src), src.digits), (f.title, src)


def _write(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(path, index=False)


def test_a_finding_says_what_its_intervals_allow(tmp_path):
    from velnet.study.findings import findings

    row = dict(n_test_sequences=200, n_seeds=5)
    _write(tmp_path / "exp7" / "blur_swap.csv", [
        dict(model="a", context_coupling=0, blur_slope=0.8, blur_lo=0.75, blur_hi=0.85, scene_slope=0.0,
             scene_lo=-0.05, scene_hi=0.05, **row),
        dict(model="b", context_coupling=1, blur_slope=0.4, blur_lo=0.3, blur_hi=0.5, scene_slope=0.45,
             scene_lo=0.35, scene_hi=0.55, **row)])
    (f,), _ = findings(tmp_path)
    assert "reads both the scene and the blur" in f.text and "(coupling 0), it reads the blur" in f.text
    assert "Its control is not in the reports." in f.text
    _write(tmp_path / "exp7" / "blur_swap.csv", [
        dict(model="a", context_coupling=0, blur_slope=0.8, blur_lo=0.75, blur_hi=0.85, scene_slope=0.0,
             scene_lo=-0.05, scene_hi=0.05, **row),
        dict(model="b", context_coupling=1, blur_slope=0.04, blur_lo=0.02, blur_hi=0.07, scene_slope=0.92,
             scene_lo=0.88, scene_hi=0.95, **row)])
    _write(tmp_path / "controls.csv", [dict(control="negative: no blur, no context (sharp_c0)",
                                           measure="MAE / mean baseline", value=0.95, lo=0.85, hi=1.02,
                                           target=">= 0.9", met=False, judged=True, **row)])
    (f,), _ = findings(tmp_path)
    assert "reads the scene, not the blur" in f.text
    assert "0.95 (0.85 to 1.02), target >= 0.9) is missed." in f.text


def test_a_result_from_a_dirty_tree_names_its_changes():
    from velnet.study.revision import revision_text

    assert revision_text({"git_revision": "abc1234"}) == "`abc1234`"
    text = revision_text({"git_revision": "abc1234+dirty", "git_changes": ["velnet/train.py", "README.md"]})
    assert text == "`abc1234+dirty`, uncommitted changes to `velnet/train.py`, `README.md`"
    assert revision_text({"git_revision": "abc1234+dirty"}).endswith("files not recorded")


def test_a_report_folder_names_the_code_changed_since_it(study, tmp_path):
    import subprocess

    from velnet.study.staleness import ROOT, age_cell, code_files, folder_age

    files = code_files("velnet.experiments.exp1_velocity")
    assert "velnet/experiments/exp1_velocity.py" in files and "velnet/baselines/ground_vo.py" in files
    assert "velnet/model.py" in code_files("velnet.study.runner")  # the machinery that trains for every experiment

    def git(*args):
        return subprocess.run(["git", *args], capture_output=True, text=True, cwd=ROOT).stdout.strip()

    head, first = git("rev-parse", "--short", "HEAD"), git("rev-list", "--max-parents=0", "HEAD")[:7]
    if not head or not first or head == first:
        pytest.skip("no git history to compare against")
    for name, rev in (("new", head), ("old", first)):
        (tmp_path / name / "exp1").mkdir(parents=True)
        (tmp_path / name / "exp1" / "README.md").write_text(
            f"Generated by `velnet report` from `runs/s/results/exp1.json` (git revision `{rev}`, 64x64 px).")
    assert age_cell(folder_age(tmp_path / "new")) == "current: no code it reads changed since"
    old = folder_age(tmp_path / "old")
    assert old.revision == first and old.experiments == ("exp1",) and old.changed
    assert {f for f, _ in old.changed} <= set(files) | set(code_files("velnet.study.runner"))
    assert age_cell(old).startswith("**code changed since**: `")
    # The tiny study's own folders were made at this revision: the top README lists them as current.
    top = (study / "reports" / "README.md").read_text()
    assert "## Report folders and the code they read" in top
    assert "| [exp1](exp1/README.md) | `" in top and "current: no code it reads changed since" in top


def test_models_left_at_the_training_mean_are_named(study):
    import json

    def at_mean(p):
        s = json.loads(p.read_text())
        base = (s.get("baseline_mean") or {}).get("mae_mps")
        return isinstance(s.get("mae_mps"), float) and isinstance(base, float) and s["mae_mps"] / base >= 0.97

    expected = sorted(p.parent.name for p in (study / "runs" / "tiny" / "models").glob("*/summary.json") if at_mean(p))
    assert expected  # one epoch at width 0.0625 leaves some models at the mean
    top = (study / "reports" / "README.md").read_text()
    section = top.split("## Models at the training mean")[1].split("\n## ")[0]
    named = sorted(line.split(" | ")[0].lstrip("| ") for line in section.splitlines()
                   if line.startswith("| ") and not line.startswith("| model"))
    assert named == expected


def test_report_ages_rewrites_only_the_folder_table(study, capsys):
    readme = study / "reports" / "README.md"
    before = readme.read_text()
    head = before.split("## Report folders and the code they read")[0]
    readme.write_text(head + "## Report folders and the code they read\n\nold table\n")
    assert main(["report", "--ages", "--reports-dir", str(study / "reports")]) == 0
    after = readme.read_text()
    assert after.startswith(head) and "old table" not in after and after.rstrip() == before.rstrip()
    assert main(["report", "tiny", "--ages"]) == 2 and "takes no study names" in capsys.readouterr().err
    assert main(["report", "--ages", "--reports-dir", str(study / "nothing")]) == 2
    assert "no reports README" in capsys.readouterr().err


def test_scatter_figure_blanks_an_axis_the_set_does_not_move(tmp_path, monkeypatch):
    """An axis whose truth is held at zero is left blank and says so; a moving one shares its range on both axes."""
    from velnet.experiments import common

    figs = []
    monkeypatch.setattr(common, "savefig", lambda fig, path: figs.append(fig))
    rng = np.random.default_rng(0)
    y = rng.normal(size=(50, 2))
    y[:, 0] = 1e-17 * rng.normal(size=50)  # rounding noise, not motion
    pred = y.copy()
    pred[:, 1] = 1e-16 * rng.normal(size=50)  # a prediction held at the prior
    common.scatter_figure({"scatter": {"set": {"true": y.tolist(), "pred": pred.tolist()}}}, tmp_path, "s.png",
                          ["vx_mps", "wz_dps"])
    still, moving = figs[0].axes[:2]
    assert [t.get_text() for t in still.texts] == ["does not move"] and not still.collections
    assert not moving.texts and moving.collections
    assert moving.get_xlim() == moving.get_ylim() and moving.get_ylim()[1] - moving.get_ylim()[0] > 1


def test_exp10s_posterior_fit_rows_give_each_seeds_temperature_and_axis_scales():
    from types import SimpleNamespace

    import torch

    from velnet.experiments.exp10_posterior import posterior_fit_rows

    def model(t: float, signed: bool):
        return SimpleNamespace(posterior=None, posterior_solve=torch.tensor(1), sign_in_frame=signed,
                               sign_temperature=torch.tensor(t),
                               axis_var_scale=torch.tensor([1e10, 1e10, 10.0, 1.0, 0.1, 100.0]))

    models = {0: model(0.0, False), 1: model(3.16, False)}
    study = SimpleNamespace(n_seeds=lambda tag: 2, model=lambda tag, k: models[k])
    rows = posterior_fit_rows(study, "mf_handheld")
    assert [r["sign_temperature"] for r in rows] == pytest.approx([0.0, 3.16])
    assert rows[1]["log10_scale_vx_mps"] == pytest.approx(10.0) and rows[1]["log10_scale_wy_dps"] == pytest.approx(-1)
    models[0] = models[1] = model(0.0, True)  # a rolling shutter's signed model has no sign to temper
    assert np.isnan(posterior_fit_rows(study, "mf_handheld_rs")[0]["sign_temperature"])
    models[0].posterior_solve = torch.tensor(0)  # a least-squares model: no posterior, no rows
    assert posterior_fit_rows(study, "mf_handheld") == []


def test_exp10s_posterior_fit_table_shows_a_small_temperature_as_it_is(tmp_path):
    from velnet.experiments.exp10_posterior import EGO, posterior_fit_lines

    scales = {f"log10_scale_{a}": 10.0 for a in EGO}
    res = {"posterior_fit": [{"test_set": "mf_handheld", "seed_index": 0, "sign_temperature": 10 ** -3.5, **scales},
                             {"test_set": "mf_handheld_rs", "seed_index": 0, "sign_temperature": float("nan"),
                              **scales}]}
    table = posterior_fit_lines(res, tmp_path)[-1]
    assert "| mf_handheld | 0 | 0.000316 |" in table and "| mf_handheld_rs | 0 | – |" in table
    assert pd.read_csv(tmp_path / "posterior_fit.csv").sign_temperature.iloc[0] == pytest.approx(10 ** -3.5)
    assert posterior_fit_lines({}, tmp_path) == []
