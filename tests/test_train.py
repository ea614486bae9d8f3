"""Training tests: loss goes down, outputs on disk, kill-and-resume equivalence, DDP, evaluate."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import TINY_TRAIN

from velnet.checkpoint import load_checkpoint
from velnet.cli import main
from velnet.steps import shard_indices


def _args(data, out, name, extra=()):
    """CLI argv for a tiny training run."""
    argv = ["train", "--data", str(data), "--out", str(out / name), "--quiet"]
    for s in TINY_TRAIN + list(extra):
        argv += ["--set", s]
    return argv


def test_run_outputs(tiny_run):
    for f in ("config.json", "metrics.csv", "last.pt", "best.pt", "predictions.csv", "summary.json"):
        assert (tiny_run / f).is_file(), f
    m = pd.read_csv(tiny_run / "metrics.csv")
    assert list(m.columns) == ["epoch", "train_loss", "val_mae_mps", "val_rmse_mps", "lr", "epoch_time_s",
                                "epoch_cpu_s"]
    assert len(m) == 2
    p = pd.read_csv(tiny_run / "predictions.csv")
    assert list(p.columns) == ["image", "sequence", "frame", "speed_mps", "pred_mps"]
    s = json.loads((tiny_run / "summary.json").read_text())
    assert s["n"] == len(p) and {"mae_mps", "rmse_mps", "r2"} <= set(s) and "mae_mps" in s["baseline_mean"]
    ckpt = torch.load(tiny_run / "last.pt", weights_only=True)
    assert ckpt["epoch"] == 2 and ckpt["model_config"]["width"] == 0.125 and "torch" in ckpt["versions"]


def test_training_lowers_loss(tiny_dataset, tmp_path):
    rc = main(_args(tiny_dataset, tmp_path, "longer", ["train.epochs=8", "train.lr=1e-3", "model.dropout=0.0",
                                                               "data.brightness=0.0", "data.contrast=0.0"]))
    assert rc == 0
    m = pd.read_csv(tmp_path / "longer" / "metrics.csv")
    assert m.train_loss.iloc[-1] < 0.7 * m.train_loss.iloc[0]


def test_existing_run_needs_resume(tiny_run, tiny_dataset, capsys):
    rc = main(["train", "--data", str(tiny_dataset), "--out", str(tiny_run), "--quiet"] +
              sum([["--set", s] for s in TINY_TRAIN], []))
    assert rc == 2 and "--resume" in capsys.readouterr().err


def test_sigkill_then_resume_matches_uninterrupted(tiny_dataset, tmp_path):
    extra = ["train.epochs=4", "train.deterministic=true"]
    assert main(_args(tiny_dataset, tmp_path, "straight", extra)) == 0
    cmd = [sys.executable, "-m", "velnet.cli"] + _args(tiny_dataset, tmp_path, "killed", extra)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    last = tmp_path / "killed" / "last.pt"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if last.exists():
            try:
                if torch.load(last, weights_only=True)["epoch"] >= 2:
                    break
            except Exception:
                pass
        time.sleep(0.05)
    assert proc.poll() is None, "training finished before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (tmp_path / "killed" / "summary.json").exists()
    assert main(_args(tiny_dataset, tmp_path, "killed", extra) + ["--resume"]) == 0
    a = json.loads((tmp_path / "straight" / "summary.json").read_text())
    b = json.loads((tmp_path / "killed" / "summary.json").read_text())
    assert a["mae_mps"] == b["mae_mps"] and a["rmse_mps"] == b["rmse_mps"]
    wa = load_checkpoint(tmp_path / "straight" / "last.pt")["model"]
    wb = load_checkpoint(tmp_path / "killed" / "last.pt")["model"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_shards_are_disjoint_and_cover():
    parts = [set(shard_indices(101, 3, 0, r, 2).tolist()) for r in range(2)]
    assert not parts[0] & parts[1] and len(parts[0]) == len(parts[1]) == 50
    assert shard_indices(101, 3, 0, 0, 2).tolist() != shard_indices(101, 4, 0, 0, 2).tolist()


def test_ddp_two_processes(tiny_dataset, tmp_path):
    out = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--master_port=29531",
           "-m", "velnet.cli"] + _args(tiny_dataset, tmp_path, "ddp", ["train.epochs=1"])
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    r0 = json.loads((out / "ddp_rank0.json").read_text())
    r1 = json.loads((out / "ddp_rank1.json").read_text())
    assert r0["world"] == r1["world"] == 2
    assert not set(r0["epoch0_indices"]) & set(r1["epoch0_indices"])
    assert r0["param_sum"] == r1["param_sum"] and r0["param_sq_sum"] == r1["param_sq_sum"]
    assert (out / "summary.json").is_file()


def test_evaluate_cli(tiny_run, tiny_dataset, capsys, tmp_path):
    out = tmp_path / "eval.json"
    rc = main(["evaluate", "--checkpoint", str(tiny_run / "best.pt"), "--data", str(tiny_dataset),
               "--out", str(out)])
    assert rc == 0
    printed = json.loads(capsys.readouterr().out)
    written = json.loads(out.read_text())
    summary = json.loads((tiny_run / "summary.json").read_text())
    assert written["mae_mps"] == pytest.approx(summary["mae_mps"], rel=1e-5) and printed["n"] == summary["n"]
    assert main(["evaluate", "--checkpoint", str(tmp_path / "nope.pt"), "--data", str(tiny_dataset)]) == 2
    assert main(["evaluate", "--checkpoint", str(tiny_run / "best.pt"), "--data", str(tmp_path)]) == 2


def test_compiled_training_runs(tiny_dataset, tmp_path):
    assert main(_args(tiny_dataset, tmp_path, "compiled", ["train.epochs=1", "train.compile=true"])) == 0
    s = json.loads((tmp_path / "compiled" / "summary.json").read_text())
    assert s["n"] > 0 and np.isfinite(s["mae_mps"])
    ckpt = torch.load(tmp_path / "compiled" / "best.pt", weights_only=True)
    assert not any(k.startswith("_orig_mod") for k in ckpt["model"])  # plain state_dict keys


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
@pytest.mark.parametrize("channels_last", [False, True])
@pytest.mark.parametrize("threads", [1, 2])
def test_every_precision_layout_and_thread_count_trains_and_predicts(tiny_dataset, tmp_path, precision,
                                                                     channels_last, threads):
    from velnet.checkpoint import model_from_checkpoint
    from velnet.data import load_split
    from velnet.inference import predict_batches

    name = f"{precision}-{int(channels_last)}-{threads}"
    extra = ["train.epochs=1", "train.max_steps_per_epoch=2", f'train.precision="{precision}"',
             f"train.channels_last={str(channels_last).lower()}", f"train.threads={threads}"]
    assert main(_args(tiny_dataset, tmp_path, name, extra)) == 0
    model, cfg = model_from_checkpoint(tmp_path / name / "best.pt")
    s = load_split(tiny_dataset, "test", (48, 48))
    pred = predict_batches(model, s.images, precision=precision, channels_last=channels_last)
    assert pred.shape == (len(s),) and np.isfinite(pred).all()


def test_exposure_input_trains_on_its_dataset_and_refuses_one_without_exposures(exposure_run, tiny_dataset, tmp_path,
                                                                                 capsys):
    """The exposure model's run is complete and its checkpoint says so; a dataset without exposure_s is refused."""
    from velnet.checkpoint import model_from_checkpoint

    model, cfg = model_from_checkpoint(exposure_run / "best.pt")
    assert cfg.model.exposure_input and model.cfg.exposure_input
    labels = pd.read_csv(Path(cfg.data.path) / "labels.csv")
    log_e = np.log(labels[labels.split == "train"].exposure_s.to_numpy())
    assert float(model.exposure_log_mean) == pytest.approx(log_e.mean(), rel=1e-5)
    assert float(model.exposure_log_std) == pytest.approx(log_e.std(ddof=1), rel=1e-4)
    assert (exposure_run / "predictions.csv").is_file() and (exposure_run / "summary.json").is_file()
    bare = tmp_path / "bare"
    shutil.copytree(tiny_dataset, bare)
    df = pd.read_csv(bare / "labels.csv").drop(columns=["exposure_s"])
    df.to_csv(bare / "labels.csv", index=False)
    rc = main(_args(bare, tmp_path / "runs", "bare", ["model.exposure_input=true"]))
    err = capsys.readouterr().err.strip()
    assert rc != 0 and err.count("\n") == 0 and "model.exposure_input" in err and "exposure_s" in err, err


def test_mirrored_frames_mirror_the_lateral_targets():
    """hflip negates vx and the y, z rotation rates of a mirrored frame, and nothing else."""
    from velnet.steps import mirror_targets

    y = torch.tensor([[1.0, 2.0, 3.0, 4.0], [1.0, 2.0, 3.0, 4.0]])
    out = mirror_targets(y, torch.tensor([True, False]), ("vx_mps", "vz_mps", "wx_dps", "wy_dps"))
    assert out.tolist() == [[-1.0, 2.0, 3.0, -4.0], [1.0, 2.0, 3.0, 4.0]]
    speed = torch.tensor([5.0, 6.0])
    assert mirror_targets(speed, torch.tensor([True, True]), ("speed_mps",)) is speed
    assert mirror_targets(speed, torch.tensor([True, False]), ("vx_mps",)).tolist() == [-5.0, 6.0]


def test_several_targets_train_evaluate_and_predict(tiny_dataset, tmp_path, capsys):
    """data.target as a list: one output each, per-target metrics, predictions, intervals; predict --json per target."""
    targets = ["vx_mps", "vz_mps", "wy_dps"]
    argv = _args(tiny_dataset, tmp_path, "multi", ['data.target=["vx_mps", "vz_mps", "wy_dps"]'])
    assert main(argv) == 0
    run = tmp_path / "multi"
    summary = json.loads((run / "summary.json").read_text())
    assert set(summary["targets"]) == set(targets) and np.isfinite(summary["nmae"])
    assert set(summary["baseline_mean"]) == set(targets) and set(summary["intervals"]["targets"]) == set(targets)
    preds = pd.read_csv(run / "predictions.csv")
    for t in targets:
        assert t in preds.columns and f"pred_{t}" in preds.columns
    assert "val_nmae" in pd.read_csv(run / "metrics.csv").columns
    ckpt = load_checkpoint(run / "best.pt")
    assert ckpt["calibration"]["abs_residuals_mps"].shape[1] == 3
    frame = sorted((tiny_dataset / "images").glob("*.png"))[0]
    capsys.readouterr()
    # the tiny validation split has 8 frames: enough for a 50 % interval, not a 90 % one
    assert main(["predict", str(frame), "--checkpoint", str(run / "best.pt"), "--json", "--coverage", "0.5"]) == 0
    rec = json.loads(capsys.readouterr().out)[0]
    for t in targets:
        assert np.isfinite(rec[t]) and rec[f"{t}_lo"] <= rec[t] <= rec[f"{t}_hi"], (t, rec)
    # a signed target's interval is symmetric (not cut at 0 as a speed's is)
    assert rec["vx_mps"] - rec["vx_mps_lo"] == pytest.approx(rec["vx_mps_hi"] - rec["vx_mps"])
    assert main(["predict", str(frame), "--checkpoint", str(run / "best.pt")]) == 0
    line = capsys.readouterr().out.strip()
    assert all(f"{t} " in line for t in targets), line
    # read as a single-target (speed) model, it is refused in one line
    assert main(["predict", str(frame.parent), "--checkpoint", str(run / "best.pt"), "--quiet", "--no-vo"]) != 0
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "predicts 3 targets" in err, err
    rc = main(["evaluate", "--checkpoint", str(run / "best.pt"), "--data", str(tiny_dataset), "--out",
               str(tmp_path / "eval.json")])
    assert rc == 0 and set(json.loads(capsys.readouterr().out)["targets"]) == set(targets)


def test_auto_precision_is_bf16_only_where_the_device_does_bf16(monkeypatch):
    import contextlib

    from velnet import inference

    # An AVX2-only CPU emulates bf16 (a training step ran at 0.08x fp32 there): 'auto' must pick fp32.
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: False, raising=False)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: False, raising=False)
    assert inference.resolve_precision("auto") == "fp32"
    assert isinstance(inference.autocast("auto"), contextlib.nullcontext)
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: True, raising=False)
    assert inference.resolve_precision("auto") == "bf16" and inference.resolve_precision("fp32") == "fp32"
    assert isinstance(inference.autocast("auto"), torch.autocast)


@pytest.mark.parametrize("impl", ["fused", "foreach", "for-loop"])
def test_adamw_impl_reaches_the_optimizer(impl):
    from velnet.config import TrainConfig
    from velnet.steps import make_optimizer

    opt = make_optimizer(torch.nn.Linear(3, 2), TrainConfig(adamw_impl=impl))
    assert bool(opt.defaults["fused"]) == (impl == "fused") and bool(opt.defaults["foreach"]) == (impl == "foreach")
