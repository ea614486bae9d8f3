"""velnet.study.plan and .progress: the work counted from a config, its projection and the run's bar."""

from pathlib import Path

import pytest

from data_tools.config import ConfigError
from velnet.config import ModelConfig
from velnet.experiment_config import load_experiment
from velnet.study import plan

ROOT = Path(__file__).resolve().parents[1]


def test_forward_gflop_is_vgg16s_arithmetic():
    # torchvision's VGG16 at 224 px: 15.47 G multiply-adds.
    assert plan.forward_gflop(ModelConfig(width=1.0), 224, 224) == pytest.approx(30.93, abs=0.01)
    quick, half = plan.forward_gflop(ModelConfig(width=0.25), 64, 64), plan.forward_gflop(ModelConfig(width=0.125), 64, 64)
    assert 3.5 < quick / half < 4.1  # channels halve: convolutions a quarter, the FC layers about so


def test_count_follows_the_config():
    cfg = load_experiment(ROOT / "experiments" / "study.toml", [])
    work = plan.count(cfg)
    assert work.render_frames["blurred_c0"] == 600 * 3
    assert "swap_c0" in work.render_frames and "places" in work.render_frames
    steps, evals = work.train_images["velocity_blurred_c0"]
    assert steps == cfg.train.epochs * 1020 and evals > 1020
    assert "velocity_blurred_c0_s4" in work.train_images and "velocity_blurred_c0_s5" not in work.train_images
    only = plan.count(cfg, ("exp5",))
    assert set(only.train_images) == {f"velocity_constrained{s}" for s in ("", "_s1", "_s2", "_s3", "_s4")} | {
        f"velocity_constrained_sharp{s}" for s in ("", "_s1", "_s2", "_s3", "_s4")}
    assert set(only.experiment_frames) == {"exp5"}


def test_exp10_runs_the_sets_a_study_chooses():
    cfg = load_experiment(ROOT / "experiments" / "exp10_motion_field_128.toml", [])
    work = plan.count(cfg)
    assert set(work.render_frames) == {"mf_handheld"}
    assert {t.rsplit("_s", 1)[0] if t[-3:-1] == "_s" else t for t in work.train_images} == {
        "mfnet_handheld", "mfdirect_handheld"}
    every = plan.count(load_experiment(ROOT / "experiments" / "exp10_motion_field.toml", []))
    assert "mf_car_turning" in every.render_frames and "mfnet_handheld_rs_s2" in every.train_images
    with pytest.raises(ConfigError, match="study.skip_domains: unknown domain 'mf_nope'"):
        plan.count(load_experiment(ROOT / "experiments" / "exp10_motion_field.toml",
                                   ['study.skip_domains=["mf_nope"]']))
    with pytest.raises(ConfigError, match="study.skip_domains: leaves exp10 no set"):
        plan.count(load_experiment(ROOT / "experiments" / "exp10_motion_field_128.toml",
                                   ['study.skip_domains=["mf_handheld", "mf_handheld_rs", "mf_car_turning", '
                                    '"mf_drone_agile", "mf_handheld_still"]']))


@pytest.mark.parametrize("path", sorted((ROOT / "experiments").glob("*.toml")), ids=lambda p: p.stem)
def test_every_experiment_config_loads_and_plans(path):
    work = plan.count(load_experiment(path, []))
    assert work.render_frames and work.train_images and work.experiment_frames


def test_exp11_at_128_px_reads_the_ladder_alone():
    cfg = load_experiment(ROOT / "experiments" / "exp11_bound_128.toml", [])
    work = plan.count(cfg)
    assert set(work.render_frames) == {"blurred_c0", "blurred_c0_x250", "blurred_c0_x500"}
    assert set(work.train_images) == {f"velocity_{d}{s}" for d in ("blurred_c0", "blurred_c0_x250", "blurred_c0_x500")
                                      for s in ("", "_s1")}
    with pytest.raises(ConfigError, match="study.skip_domains: leaves exp11 no set"):
        plan.count(load_experiment(ROOT / "experiments" / "exp11_bound_128.toml",
                                   ['study.skip_domains=["blurred_c0_x250", "blurred_c0_x500", "kitti_camera_c0"]']))


def test_projection_scales_with_the_work_and_the_machine():
    cfg = load_experiment(ROOT / "experiments" / "quickstart.toml", [])
    work = plan.count(cfg)
    slow, fast = plan.project(work, 70.0), plan.project(work, 140.0)
    assert set(slow) == set(fast) and all(slow[k] == pytest.approx(2 * fast[k]) for k in fast)
    longer = plan.project(plan.count(load_experiment(ROOT / "experiments" / "quickstart.toml", ["train.epochs=20"])), 140.0)
    assert longer["train velocity_blurred"] > 1.5 * fast["train velocity_blurred"]  # twice the epochs, one start
    assert longer["render blurred"] == fast["render blurred"]


def test_run_bar_advances_by_each_finished_stage():
    from velnet.study.progress import RunBar

    bar = RunBar({"render a": 10.0, "train b": 30.0, "exp1": 60.0}, enabled=False)
    assert bar.total == 100
    bar.done("train b")
    bar.done("not projected")  # moves nothing
    assert bar.n == 30
    bar.done("train b")  # counted once
    assert bar.n == 30
    bar.close(fill=False)  # a failed run: the bar stays where it stopped
    assert bar.n == 30
    bar = RunBar({"exp1": 60.0}, enabled=False)
    bar.close()
    assert bar.n == 60


def test_pending_projection_leaves_out_what_is_done(tmp_path, monkeypatch):
    from velnet.study.context import Context
    from velnet.study.runner import pending_projection

    monkeypatch.chdir(tmp_path)
    cfg = load_experiment(ROOT / "experiments" / "quickstart.toml", ['study.experiments=["exp5"]'])
    ctx = Context(cfg, progress=False)
    full = pending_projection(ctx, ["exp5"], 140.0)
    assert {"render constrained", "train velocity_constrained", "exp5"} <= set(full)
    d = ctx.dataset_path("constrained")
    d.mkdir(parents=True)
    (d / "manifest.json").write_text("{}")
    run = ctx.summary_path("velocity_constrained").parent
    run.mkdir(parents=True)
    (run / "summary.json").write_text("{}")
    left = pending_projection(ctx, ["exp5"], 140.0)
    assert set(full) - set(left) == {"render constrained", "train velocity_constrained"}
    assert not any(p.name.startswith("constrained_sharp") for p in (tmp_path / "data" / "cache").iterdir())  # nothing rendered


def test_projection_line_sums_the_kinds_of_stage():
    from velnet.study.runner import projection_line

    line = projection_line("qs", {"render a": 600.0, "train b": 1200.0, "exp1": 600.0}, 180.0, 2)
    assert "projected 2,400 CPU-s (render 600, train 1,200, experiments 600)" in line and "about 20 min" in line
    assert "under a minute" in projection_line("qs", {"exp1": 10.0}, 180.0, 2)


def test_bound_work_is_counted_where_an_experiment_bounds():
    cfg = load_experiment(ROOT / "experiments" / "exp11_bound_128.toml", [])
    work = plan.count(cfg)
    n = work.bound_work["exp11"]
    # three rungs (the camera skipped): 100 frames bounded and 12 oracle frames of 50 draws each, every test sequence read
    assert n["bound_frames"] == n["blind_bound_frames"] == 3 * 100 and n["oracle_draws"] == 3 * 12 * 50
    assert n["blind_reads"] == 3 * work.experiment_frames["exp11"] // cfg.study.frames_per_sequence
    small = plan.count(load_experiment(ROOT / "experiments" / "exp11_bound_128.toml",
                                       ["study.width=48", "study.height=48"]))
    assert small.bound_work["exp11"]["blind_reads"] == 0  # the ground-grid reader refuses under 64 px
    p = plan.project(work, plan.REFERENCE.matmul_gflops)
    c = plan.REFERENCE
    bounds = 4 * (300 * (c.bound_frame_cpu_s + c.blind_bound_frame_cpu_s) + 1800 * c.oracle_draw_cpu_s
                  + n["blind_reads"] * c.blind_read_cpu_s)
    assert p["exp11"] == pytest.approx(bounds + work.experiment_frames["exp11"] * c.experiment_frame_cpu_s)
    ego = plan.count(load_experiment(ROOT / "experiments" / "exp10_motion_field.toml", ["study.ego_bound_sequences=5"]))
    # four moving sets; the still twin holds no bound, the rolling shutter's no sign
    assert ego.bound_work["exp10"] == {"bound_frames": 4 * 5, "ego_bound_frames": 4 * 5, "sign_bound_frames": 3 * 5}
    scaling = plan.count(load_experiment(ROOT / "experiments" / "exp12_scaling.toml", []))
    assert scaling.bound_work["exp12"] == {"bound_frames": 200, "oracle_draws": 12 * 50}  # the scene known alone
    assert "exp1" not in plan.count(load_experiment(ROOT / "experiments" / "quickstart.toml", [])).bound_work


def test_an_experiments_step_shows_beside_its_name_on_the_run_bar(tmp_path, monkeypatch, capsys):
    from velnet.study.context import Context
    from velnet.study.progress import RunBar

    monkeypatch.chdir(tmp_path)
    ctx = Context(load_experiment(ROOT / "experiments" / "quickstart.toml", []), progress=False)
    ctx.step("nothing running")  # no experiment, no bar: shows nowhere, fails nothing
    ctx.bar, ctx.running = RunBar({"exp11": 10.0}, enabled=True), "exp11"
    ctx.step("blurred_c0: the bounds of 3 frames")
    ctx.bar.close()
    assert "exp11: blurred_c0: the bounds of 3 frames" in capsys.readouterr().err


def test_the_oracle_reads_distinct_frames_spread_over_the_bounded_ones():
    from velnet.experiments.common import oracle_picks

    picks = oracle_picks(200, 90)
    assert len(set(picks)) == 90 and picks[0] == 0 and picks[-1] == 199  # not a stride's 67
    assert list(oracle_picks(5, 12)) == [0, 1, 2, 3, 4] and len(oracle_picks(7, 0)) == len(oracle_picks(0, 3)) == 0
