"""Project a study's CPU-seconds before running it, from small measurements taken now, in this sitting.

    python -m benchmarks.study_cost experiments/study.toml [--set study.seeds=3] [--measured runs/study/timings.json]

Render: every domain's frames x its CPU-seconds per frame (a few frames of that very render config, one
worker), plus each render worker's start (imports, texture bank). Training: for every model run (tag x
seed, counted by velnet.study.plan) epochs x training frames x CPU-seconds per training image (timed steps of the
study's network at its size, batch and threads per job), plus the inference passes of validation, the final test and the
calibration. Baselines: the test frames of the domains exp4 scores x their CPU-seconds per frame.
Probes, features and reports are left out (a few per cent of the quickstart). With --measured the
projection is set beside a run's timings.json, stage by stage. The sitting's fp32 matmul figure is
printed: CPU-seconds scale with it between sittings.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from data_tools.presets import preset_config
from data_tools.render import render_dataset
from velnet.experiment_config import load_experiment
from velnet.study import plan, registry
from velnet.study.plan import BASELINE_DOMAINS, split_counts
from velnet.study.timing import cpu_seconds, matmul_peak_gflops

WORKER_START_CPU_S = 2.5  # a spawned render worker: imports and its texture bank (measured once below)


def render_cost_per_frame(rc, frames: int = 6) -> float:
    """CPU-seconds per frame of a render config, from `frames` frames of it in this process (one worker)."""
    from dataclasses import replace

    fps = min(rc.frames_per_sequence, 3)
    small = replace(rc, n_sequences=max(2, frames // fps), frames_per_sequence=fps)
    tmp = Path(tempfile.mkdtemp())
    try:
        c0 = cpu_seconds()
        render_dataset(small, tmp / "d", workers=1, progress=False)
        return (cpu_seconds() - c0) / small.n_frames
    finally:
        shutil.rmtree(tmp)


def train_cost_per_image(cfg, threads: int, steps: int = 6) -> tuple[float, float]:
    """(CPU-s per training image, CPU-s per inference image) of the study's network at its size and batch."""
    import torch

    from velnet.inference import CPU, predict_batches
    from velnet.model import build_model
    from velnet.steps import train_step

    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        torch.manual_seed(0)
        model = build_model(cfg.model)
        b, h, w = cfg.train.batch_size, cfg.study.height, cfg.study.width
        x, y = torch.rand(b, 3, h, w), torch.zeros(b)
        if cfg.train.channels_last:
            model = model.to(memory_format=torch.channels_last)
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4)

        def step():
            train_step(model, opt, x, y, cfg.train, CPU)

        model.train()
        step()
        c0 = cpu_seconds()
        for _ in range(steps):
            step()
        train_s = (cpu_seconds() - c0) / (steps * b)
        imgs = (torch.rand(256, 3, h, w) * 255).to(torch.uint8)
        predict_batches(model, imgs[:64], batch_size=128, precision="auto", channels_last=True)
        c0 = cpu_seconds()
        predict_batches(model, imgs, batch_size=128, precision="auto", channels_last=True)
        return train_s, (cpu_seconds() - c0) / len(imgs)
    finally:
        torch.set_num_threads(old)


def baseline_cost_per_frame(rc, ego: bool = False) -> float:
    """CPU-seconds per test frame of the non-CNN baselines on a small render of a domain: exp4's speed baselines,
    or with `ego` exp8's ego-motion baselines (per test sequence: they read its first frame)."""
    from dataclasses import replace

    import numpy as np

    from data_tools.camera import Camera
    from velnet.data import load_split
    from velnet.study.baselines import baseline_scores, ego_motion_baselines

    small = replace(rc, n_sequences=8, frames_per_sequence=3, split_fractions=(0.5, 0.0, 0.5))
    tmp = Path(tempfile.mkdtemp())
    try:
        render_dataset(small, tmp / "d", workers=1, progress=False)
        size = (small.height, small.width)
        tr, te = load_split(tmp / "d", "train", size), load_split(tmp / "d", "test", size)
        c0 = cpu_seconds()
        if ego:
            rows = np.flatnonzero(te.labels.frame.to_numpy() == 0)
            ego_motion_baselines(te, Camera.from_render_config(small), rows, workers=1)
            return (cpu_seconds() - c0) / len(rows)
        baseline_scores(tr, te, Camera.from_render_config(small), workers=1)
        return (cpu_seconds() - c0) / len(te)
    finally:
        shutil.rmtree(tmp)


def project(cfg) -> dict:
    """Projected CPU-seconds per stage (render per domain, train per model run, baselines) of an experiment config.

    The work is velnet.study.plan's count; the unit costs are measured here, in this sitting."""
    s = cfg.study
    exps = registry.experiment_names(s)
    domains, _ = registry.domains_and_models(exps)
    work = plan.count(cfg)
    render, per_frame = {}, {}
    render_cost_per_frame(preset_config("blurred", {"width": 32, "height": 32}), frames=2)  # textures, kernel
    workers = min(s.workers, os.cpu_count() or 1)
    for d, n_frames in work.render_frames.items():
        per_frame[d] = render_cost_per_frame(registry.render_config(domains[d], s))
        render[d] = n_frames * per_frame[d] + workers * WORKER_START_CPU_S
    threads = max(1, (os.cpu_count() or 1) // max(1, s.train_jobs))
    c_train, c_eval = train_cost_per_image(cfg, threads)
    train = {run: steps * c_train + evals * c_eval for run, (steps, evals) in work.train_images.items()}
    base = {}
    if "exp4" in exps:
        c_base = baseline_cost_per_frame(registry.render_config(domains["blurred"], s))
        for d in BASELINE_DOMAINS:
            base[d] = split_counts(registry.render_config(domains[d], s))["test"] * c_base
    if "exp8" in exps:
        from velnet.experiments.exp8_ego_motion import SETS

        for d in (d for d, v in SETS.items() if v[0].startswith("driving")):
            rc = registry.render_config(domains[d], s)
            base[d] = split_counts(rc)["test"] // rc.frames_per_sequence * baseline_cost_per_frame(rc, ego=True)
    return {"render": render, "train": train, "baselines": base, "per_frame_cpu_s": per_frame,
            "train_cpu_s_per_image": c_train, "eval_cpu_s_per_image": c_eval, "threads_per_job": threads}


def measured_stages(path: Path) -> dict[str, float]:
    """CPU-seconds of a run's render, train and baseline stages (timings.json of `velnet run`)."""
    import json

    t = json.loads(path.read_text())["stages_cpu_s"]
    out = {"render": 0.0, "train": 0.0, "baselines": 0.0, "other": 0.0}
    for k, v in t.items():
        key = ("render" if k.startswith("render") else "train" if k.startswith("train") else
               "baselines" if k.startswith("baselines") else "other")
        out[key] += v
    return out


def main(argv=None) -> int:
    """Print the projection per stage, and beside a measured run when given."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("config")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--measured", type=Path, help="a run's timings.json to compare with")
    ap.add_argument("--reference-renderer", action="store_true",
                    help="time renders with the numpy references (data_tools.raycast.REFERENCE), as before numba")
    a = ap.parse_args(argv)
    if a.reference_renderer:
        from data_tools import raycast

        raycast.REFERENCE = True
    cfg = load_experiment(a.config, a.set)
    t0, c0 = time.perf_counter(), cpu_seconds()
    gflops = matmul_peak_gflops("fp32")
    p = project(cfg)
    totals = {k: float(sum(p[k].values())) for k in ("render", "train", "baselines")}
    total = sum(totals.values())
    print(f"study_cost {a.config}: fp32 matmul {gflops:.0f} GFLOP/s in this sitting; the probes took "
          f"{cpu_seconds() - c0:.0f} CPU-s ({time.perf_counter() - t0:.0f} s wall)")
    print(f"  per training image {p['train_cpu_s_per_image'] * 1e3:.2f} CPU-ms ({p['threads_per_job']} thread(s) per "
          f"job), per inference image {p['eval_cpu_s_per_image'] * 1e3:.2f} CPU-ms")
    print("  render CPU-s per frame: " + ", ".join(f"{d} {v:.3f}" for d, v in sorted(p["per_frame_cpu_s"].items())))
    measured = measured_stages(a.measured) if a.measured else None
    for k in ("render", "train", "baselines"):
        line = f"  {k:<10} projected {totals[k]:8.0f} CPU-s ({totals[k] / max(total, 1e-9):5.1%})"
        if measured:
            line += f"   measured {measured[k]:8.0f} CPU-s   projected / measured {totals[k] / max(measured[k], 1e-9):5.2f}"
        print(line)
    line = f"  {'total':<10} projected {total:8.0f} CPU-s"
    if measured:
        m = sum(measured.values())
        line += (f"   measured {m:8.0f} CPU-s (of which {measured['other']:.0f} in stages not projected)   "
                 f"projected / measured {total / max(m, 1e-9):5.2f}")
    print(line)
    for k in ("train",):
        top = sorted(p[k].items(), key=lambda kv: -kv[1])[:5]
        print(f"  largest {k} items: " + ", ".join(f"{t} {v:.0f}" for t, v in top))
    print(f"  models: {len(p['train'])} runs; domains rendered: {len(p['render'])}; "
          f"{np.sum([v for v in p['render'].values()]):.0f} CPU-s of rendering")
    return 0


if __name__ == "__main__":
    sys.exit(main())
