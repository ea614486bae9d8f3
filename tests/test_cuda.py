"""The GPU path, where a CUDA device exists (skipped elsewhere): bf16 training, predict, a two-rank render, NCCL DDP.

Run on a GPU machine with `python -m pytest tests/test_cuda.py`; `python -m benchmarks.gpu` times the same path.
"""

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import TINY_TRAIN

from velnet.cli import main

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")

# The CPU suite's tiny run, minus the settings that pin it to the CPU's fp32 path.
GPU_TRAIN = [s for s in TINY_TRAIN if not s.startswith(("train.precision", "train.threads"))]


def _free_port() -> int:
    """A TCP port free on the loopback now (for one process group)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_bf16_training_on_the_gpu_then_predict(tiny_dataset, tmp_path, capsys):
    argv = ["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "gpu"), "--quiet"]
    for s in [*GPU_TRAIN, "train.epochs=1", "train.precision=bf16"]:
        argv += ["--set", s]
    assert main(argv) == 0
    summary = json.loads((tmp_path / "gpu" / "summary.json").read_text())
    assert np.isfinite(summary["mae_mps"]) and summary["n"] > 0
    frame = sorted((tiny_dataset / "images").glob("*.png"))[0]
    capsys.readouterr()
    assert main(["predict", str(frame), "--checkpoint", str(tmp_path / "gpu" / "best.pt"), "--json"]) == 0
    assert np.isfinite(json.loads(capsys.readouterr().out)[0]["speed_mps"])


def test_two_rank_render_matches_one_process(tmp_path):
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset

    cfg = preset_config("blurred", {"n_sequences": 4, "frames_per_sequence": 2, "width": 48, "height": 48, "seed": 5})
    render_dataset(cfg, tmp_path / "one", workers=1, progress=False)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", f"--master_port={_free_port()}",
           "-m", "velnet.cli", "render", "blurred", "--out", str(tmp_path / "two"), "--n-sequences", "4",
           "--frames-per-sequence", "2", "--size", "48x48", "--seed", "5"]
    res = subprocess.run(cmd, env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    one = json.loads((tmp_path / "one" / "manifest.json").read_text())["files"]
    two = json.loads((tmp_path / "two" / "manifest.json").read_text())["files"]
    assert one == two


def test_ddp_in_one_process_with_nccl(tiny_dataset, monkeypatch):
    """One rank of a real NCCL process group: DDP wraps the model, a step runs, its gradients are all-reduced."""
    import torch.distributed as dist

    from velnet.config import ModelConfig
    from velnet.model import VelocityVGG

    monkeypatch.setenv("MASTER_ADDR", "127.0.0.1")
    monkeypatch.setenv("MASTER_PORT", str(_free_port()))
    dist.init_process_group("nccl", rank=0, world_size=1)
    try:
        model = VelocityVGG(ModelConfig(width=0.125), 1).cuda()
        net = torch.nn.parallel.DistributedDataParallel(model)
        x = torch.rand(4, 3, 48, 48, device="cuda")
        with torch.autocast("cuda", dtype=torch.bfloat16):
            loss = net(x).float().pow(2).mean()
        loss.backward()
        assert torch.isfinite(loss) and all(p.grad is not None and torch.isfinite(p.grad).all()
                                            for p in model.parameters() if p.requires_grad)
        assert dist.get_backend() == "nccl"
    finally:
        dist.destroy_process_group()
