"""Throughput and memory of `velnet predict` on footage (the speed track), in fresh processes.

    python -m benchmarks.track [--checkpoint CKPT]

Clips are encoded here (H.264 with PyAV) from a render: 64x64 frames, and 640x360 frames (a 128x72
render upscaled, as a dashcam clip would be resized to the model's input). Each clip is tracked with
the CNN alone (--no-vo) and with the two-frame VO, under /usr/bin/time; frames/s counts the frames
beyond a short clip's, so the process start (imports, model load) is not spread over them. Peak
RSS at two clip lengths shows whether memory grows with the clip. Without --checkpoint a model of
the quickstart's shape (VGG width 0.25, 64x64 input) is trained for 6 epochs on 192 frames: throughput
does not depend on the weights. The machine's fp32 matmul figure and the host's steal are printed beside.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def steal_ticks() -> tuple[int, int]:
    """(steal, total) jiffies of all CPUs from /proc/stat (0, 1 where unreadable)."""
    try:
        vals = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
    except (OSError, ValueError, IndexError):
        return 0, 1
    return (vals[7] if len(vals) > 7 else 0), sum(vals)


def _timed(cmd: list[str]) -> dict:
    """Run cmd under /usr/bin/time: wall, user and sys seconds and peak RSS (MiB)."""
    r = subprocess.run(["/usr/bin/time", "-f", "%e %U %S %M", *cmd], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    wall, user, sys_s, rss_kb = r.stderr.strip().splitlines()[-1].split()
    return {"wall_s": float(wall), "cpu_s": float(user) + float(sys_s), "rss_mib": int(rss_kb) / 1024}


def _frames(root: Path, size: tuple[int, int], n: int, seed: int) -> list[np.ndarray]:
    """n uint8 frames of one rendered sequence (blurred, coupling 0) at size (W, H)."""
    from PIL import Image

    from data_tools.presets import preset_config
    from data_tools.render import render_dataset

    out = root / f"render_{size[0]}x{size[1]}"
    cfg = preset_config("blurred", {"n_sequences": 1, "frames_per_sequence": n, "width": size[0], "height": size[1],
                                    "seed": seed, "context_coupling": 0.0})
    render_dataset(cfg, out, progress=False)
    return [np.asarray(Image.open(p).convert("RGB")) for p in sorted((out / "images").glob("*.png"))]


def _checkpoint(root: Path) -> Path:
    """A small model of the quickstart's shape (width 0.25 at 64x64): 6 epochs on 24 sequences, blur the only cue."""
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset
    from velnet.config import load_config
    from velnet.train import train

    render_dataset(preset_config("blurred", {"n_sequences": 24, "frames_per_sequence": 8, "width": 64, "height": 64,
                                             "seed": 5, "context_coupling": 0.0}), root / "ds", progress=False)
    cfg = load_config(None, [f'data.path="{root / "ds"}"', "data.image_width=64", "data.image_height=64",
                             "model.width=0.25", "train.epochs=6", "train.batch_size=16", "train.lr=1e-3",
                             "train.warmup_epochs=1",
                             f'train.out_dir="{root / "runs"}"', 'train.name="m"'])
    train(cfg, progress=False)
    return root / "runs" / "m" / "best.pt"


def figure(path: str, checkpoint: str | None) -> int:
    """Track a 128x96 H.264 clip of a 40-frame render (coupling 0) and draw it with the rendered speed."""
    import pandas as pd

    from velnet.footage import encode_video
    from velnet.track import VOCamera, plot_track, speed_track

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        ckpt = Path(checkpoint) if checkpoint else _checkpoint(root)
        frames = _frames(root, (128, 96), 40, seed=3)
        encode_video(frames, root / "clip.mp4", fps=10)
        labels = pd.read_csv(root / "render_128x96" / "labels.csv")
        track = speed_track([str(root / "clip.mp4")], str(ckpt), coverage=0.9, vo=VOCamera(), progress=False)
        plot_track(path, track, title="velnet predict clip.mp4: 128x96 H.264 of a render, a small model (6 epochs, 192 frames)",
                   truth=(list(labels.frame * 0.1), list(labels.speed_mps)))
    print(f"written: {path}")
    return 0


def main(argv=None) -> int:
    """Print frames/s with and without VO at 64 px and 640x360, and peak RSS at two clip lengths."""
    from PIL import Image

    from velnet.footage import encode_video
    from velnet.study.timing import matmul_peak_gflops

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint")
    ap.add_argument("--short", type=int, default=200, help="frames of the short 64 px clip")
    ap.add_argument("--long", type=int, default=2000, help="frames of the long 64 px clip")
    ap.add_argument("--hd-frames", type=int, default=100,
                    help="frames of the long 640x360 clip (short: a fifth; CNN alone: five times as many)")
    ap.add_argument("--figure", help="only draw the track of a 128x96 H.264 clip of a render (true speed beside) here")
    a = ap.parse_args(argv)
    if a.figure:
        return figure(a.figure, a.checkpoint)
    s0, t0 = steal_ticks()
    fp32 = matmul_peak_gflops("fp32")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        ckpt = Path(a.checkpoint) if a.checkpoint else _checkpoint(root)
        small = _frames(root, (64, 64), 100, seed=11)
        hd = [np.asarray(Image.fromarray(f).resize((640, 360), Image.BICUBIC)) for f in _frames(root, (128, 72), 40, 12)]
        clips = {}
        for name, frames, n in (("64_short", small, a.short), ("64_long", small, a.long),
                                ("hd_short", hd, max(2, a.hd_frames // 5)), ("hd_long", hd, a.hd_frames),
                                ("hd_cnn_long", hd, 5 * a.hd_frames)):
            looped = [frames[k % len(frames)] for k in range(n)]  # a loop: memory must not grow with n
            clips[name] = (root / f"{name}.mp4", n)
            encode_video(looped, clips[name][0], fps=10)
        rows = {}
        for name, (path, n) in clips.items():
            for vo in (False, True) if name != "hd_cnn_long" else (False,):
                cmd = [sys.executable, "-m", "velnet.cli", "predict", str(path), "--checkpoint", str(ckpt),
                       "--out", str(root / "t.csv"), "--quiet"] + ([] if vo else ["--no-vo"])
                rows[(name, vo)] = {**_timed(cmd), "frames": n}
    s1, t1 = steal_ticks()
    print(f"sitting: fp32 2048x2048 matmul {fp32:.0f} GFLOP/s; host steal {100 * (s1 - s0) / max(1, t1 - t0):.1f} % "
          "over the benchmark")
    print("| clip | VO | frames | wall s | CPU s | frames/s beyond start | peak RSS MiB |")
    print("|---|---|---|---|---|---|---|")
    for size in ("64", "hd"):
        for vo in (False, True):
            # The CNN alone reads 640x360 frames fast: its long clip is 5x longer, so the difference is measurable.
            long_name = "hd_cnn_long" if (size, vo) == ("hd", False) else f"{size}_long"
            short, long = rows[(f"{size}_short", vo)], rows[(long_name, vo)]
            rate = (long["frames"] - short["frames"]) / max(1e-9, long["wall_s"] - short["wall_s"])
            label = "64x64" if size == "64" else "640x360 -> 64x64"
            for r in (short, long):
                print(f"| {label} | {'yes' if vo else 'no'} | {r['frames']} | {r['wall_s']:.1f} | {r['cpu_s']:.1f} | "
                      f"{rate:.1f} | {r['rss_mib']:.0f} |")
    for vo in (False, True):
        short, long = rows[("64_short", vo)], rows[("64_long", vo)]
        print(f"peak RSS {long['frames']} / {short['frames']} frames ({'with' if vo else 'without'} VO): "
              f"{long['rss_mib'] / short['rss_mib']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
