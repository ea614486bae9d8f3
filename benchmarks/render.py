"""Render benchmark: frames/s of `sharp` and `blurred` per size, one worker, today's ray caster against the reference.

    python -m benchmarks.render [--frames N] [--sizes 64,128] [--repeats R] [--workers K] [--camera]
    python -m benchmarks.render --against TREE    # e.g. TREE from `git worktree add /tmp/landed REV`

Each trial renders the same frames with the numba loops of data_tools.kernels (what `velnet render`
uses: the slab test, the rotation of the rays and the shading) and with their numpy references
(data_tools.raycast with REFERENCE = True: the ray caster before numba), in one process, interleaved
and repeated because timings on a shared machine swing; the ratio is the speed-up. Both produce the
same pixels (tests/test_render.py). One worker by default, so the figure is not a worker count; the
texture bank and the kernels' compilation are paid before timing. The reference path keeps today's
other savings (ray directions computed once per camera), so the ratio is the kernels' share alone.

`--against TREE` instead times whole renders (frames written, as `velnet render` does) of this
checkout against another checkout of velnet, each trial a fresh process on that tree's code
(PYTHONPATH), the two interleaved: the ratio is everything that changed between them, the kernels,
the casting and the writing of the frames alike.

`--camera` instead times the camera stage: `sharp` and `blurred` with numba, clean and through the
KITTI-like camera at the preset's exposure (`data_tools.presets.camera_at_exposure`: lens, Bayer filter
and demosaicing, photon noise, auto exposure's metering, sRGB), interleaved the same way.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from data_tools import raycast
from data_tools.presets import camera_at_exposure, preset_config
from data_tools.render import render_dataset
from data_tools.textures import texture_bank

KERNELS = {"numba": False, "numpy reference": True}  # raycast.REFERENCE

# One trial on a given tree: the same measurement as time_render, in a fresh process. Only names
# every velnet tree has (preset_config, render_dataset) so an older checkout runs it unchanged.
_TRIAL = """
import json, os, shutil, sys, tempfile, time
from pathlib import Path
from data_tools.presets import preset_config
from data_tools.render import render_dataset
def trial(preset, size, frames, fps, seed):
    cfg = preset_config(preset, {"width": size, "height": size, "n_sequences": max(2, frames // fps),
                                 "frames_per_sequence": fps, "seed": seed})
    tmp = Path(tempfile.mkdtemp())
    try:
        t0, c0 = time.perf_counter(), sum(os.times()[:4])
        render_dataset(cfg, tmp / "d", workers=1, progress=False)
        return cfg.n_frames / (time.perf_counter() - t0), (sum(os.times()[:4]) - c0) / cfg.n_frames
    finally:
        shutil.rmtree(tmp)
trial("blurred", 32, 2, 1, 99)  # texture bank and kernels before timing
print(json.dumps(trial(*json.loads(sys.argv[1]))))
"""


def time_render(preset: str, size: int, frames: int, workers: int, seed: int, frames_per_sequence: int = 3,
                overrides: dict | None = None) -> tuple[float, float]:
    """(frames/s, CPU-seconds per frame) of rendering `frames` frames of a preset at size x size (with workers)."""
    cfg = preset_config(preset, {"width": size, "height": size, "n_sequences": max(2, frames // frames_per_sequence),
                                 "frames_per_sequence": frames_per_sequence, "seed": seed, **(overrides or {})})
    tmp = Path(tempfile.mkdtemp())
    try:
        t0, c0 = time.perf_counter(), _cpu()
        render_dataset(cfg, tmp / "d", workers=workers, progress=False)
        return cfg.n_frames / (time.perf_counter() - t0), (_cpu() - c0) / cfg.n_frames
    finally:
        shutil.rmtree(tmp)


def _cpu() -> float:
    """User + sys seconds of this process and its reaped children."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def main(argv=None) -> int:
    """Print frames/s per preset, size and kernel, and the numba / reference speed-up."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--sizes", default="64,128")
    ap.add_argument("--frames-per-sequence", type=int, default=3, help="3: the powered study's short sequences")
    ap.add_argument("--camera", action="store_true", help="time the camera stage (clean against camera) instead")
    ap.add_argument("--against", metavar="TREE", help="time whole renders of this checkout against another one")
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",")]
    if a.against:
        return against_tree(sizes, a)  # each trial warms up in its own process
    texture_bank()
    time_render("blurred", 32, 2, 1, seed=99)  # compile (or load) the kernels before timing
    if a.camera:
        return camera_cost(sizes, a)
    res: dict = {}
    for r in range(a.repeats):
        for size in sizes:
            for preset in ("sharp", "blurred"):
                for name, kernel in KERNELS.items():
                    raycast.REFERENCE = kernel
                    res.setdefault((preset, size, name), []).append(
                        time_render(preset, size, a.frames, a.workers, seed=r, frames_per_sequence=a.frames_per_sequence))
    raycast.REFERENCE = False
    print(f"render benchmark: {a.frames} frames per trial ({a.frames_per_sequence} per sequence), {a.workers} worker(s), "
          f"best of {a.repeats}")
    for size in sizes:
        for preset in ("sharp", "blurred"):
            fast = max(res[(preset, size, "numba")])
            ref = max(res[(preset, size, "numpy reference")])
            cpu = min(c for _, c in res[(preset, size, "numba")])
            print(f"{size:4d}x{size:<4d} {preset:8s} numba {fast[0]:7.1f} frames/s ({cpu:.3f} CPU-s/frame)   "
                  f"reference {ref[0]:7.1f} frames/s   speed-up x{fast[0] / ref[0]:5.2f}")
    return 0


def tree_trial(tree: Path, preset: str, size: int, frames: int, fps: int, seed: int) -> tuple[float, float]:
    """(frames/s, CPU-seconds per frame) of one render trial, one worker, in a fresh process on `tree`'s code."""
    import json
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", _TRIAL, json.dumps([preset, size, frames, fps, seed])], env=env,
                         cwd=tree, check=True, capture_output=True, text=True).stdout
    return tuple(json.loads(out.strip().splitlines()[-1]))


def against_tree(sizes: list[int], a) -> int:
    """Print frames/s and CPU-s per frame of whole renders, this checkout against `a.against`, and their ratio."""
    here, there = Path(__file__).resolve().parents[1], Path(a.against).resolve()
    if not (there / "data_tools" / "render.py").is_file():
        print(f"error: --against {a.against}: not a velnet checkout (no data_tools/render.py)", file=sys.stderr)
        return 2
    res: dict = {}
    for r in range(a.repeats):
        for size in sizes:
            for preset in ("sharp", "blurred"):
                for name, tree in (("here", here), ("there", there)):
                    res.setdefault((preset, size, name), []).append(
                        tree_trial(tree, preset, size, a.frames, a.frames_per_sequence, seed=r))
    print(f"render benchmark: this checkout against {there}: {a.frames} frames per trial "
          f"({a.frames_per_sequence} per sequence), 1 worker, best of {a.repeats}")
    for size in sizes:
        for preset in ("sharp", "blurred"):
            new, old = (max(res[(preset, size, n)]) for n in ("here", "there"))
            cpu_new, cpu_old = (min(c for _, c in res[(preset, size, n)]) for n in ("here", "there"))
            print(f"{size:4d}x{size:<4d} {preset:8s} here {new[0]:7.1f} frames/s ({cpu_new:.3f} CPU-s/frame)   "
                  f"there {old[0]:7.1f} frames/s ({cpu_old:.3f})   speed-up x{new[0] / old[0]:5.2f} frames/s, "
                  f"x{cpu_old / cpu_new:5.2f} CPU-s")
    return 0


def camera_cost(sizes: list[int], a) -> int:
    """Print frames/s of sharp and blurred renders, clean and through the KITTI-like camera, and their ratio."""
    # The sharp preset exposes for 0 s; through the camera it is the blurred preset's still exposure.
    variants = {("sharp", "clean"): ("sharp", {}),
                ("sharp", "camera"): ("blurred", {"blur_speed_scale": 0.0,
                                                  **camera_at_exposure(preset_config("blurred").exposure_s)}),
                ("blurred", "clean"): ("blurred", {}),
                ("blurred", "camera"): ("blurred", camera_at_exposure(preset_config("blurred").exposure_s))}
    res: dict = {}
    for r in range(a.repeats):
        for size in sizes:
            for key, (preset, over) in variants.items():
                res.setdefault((size, *key), []).append(
                    time_render(preset, size, a.frames, a.workers, seed=r, frames_per_sequence=a.frames_per_sequence,
                                overrides=over))
    print(f"camera-stage benchmark: {a.frames} frames per trial ({a.frames_per_sequence} per sequence), "
          f"{a.workers} worker(s), best of {a.repeats}, numba kernels")
    for size in sizes:
        for kind in ("sharp", "blurred"):
            clean, cam = max(res[(size, kind, "clean")]), max(res[(size, kind, "camera")])
            print(f"{size:4d}x{size:<4d} {kind:8s} clean {clean[0]:7.1f} frames/s ({clean[1]:.3f} CPU-s/frame)   "
                  f"camera {cam[0]:7.1f} frames/s ({cam[1]:.3f} CPU-s/frame)   camera / clean time x"
                  f"{clean[0] / cam[0]:5.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
