"""Throughput of velnet's GPU path at the study's paper scale: training and inference images/s, rendering frames/s.

    python -m benchmarks.gpu [--size 224] [--width 1.0] [--batch 32] [--steps 20] [--frames 8] [--device cpu]

Training: the regressor (width 1.0 is torchvision's VGG16 with one output) at bf16 autocast where the device
supports it (velnet's `precision = "auto"`), AdamW, random inputs of the paper's 224 px, timed after a warm-up
with the device synchronised. Inference: the same model under `inference_mode`. Rendering: `blurred` frames at
the same size on this machine's CPU (the renderer does not use the GPU), one process. Without a CUDA device it
says so and exits 0: there is nothing to time (`--device cpu` times the same code on the CPU instead).
"""

from __future__ import annotations

import argparse
import sys
import time


def _timed(fn, steps: int, sync) -> float:
    """Seconds per call of fn over `steps` calls after two warm-up calls, the device synchronised around them."""
    for _ in range(2):
        fn()
    sync()
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    sync()
    return (time.perf_counter() - t0) / steps


def main(argv=None) -> int:
    """Print images/s of training and inference on the GPU and frames/s of rendering."""
    import torch

    from velnet.config import ModelConfig
    from velnet.inference import autocast, resolve_precision
    from velnet.model import VelocityVGG

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=224)
    ap.add_argument("--width", type=float, default=1.0)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--frames", type=int, default=8, help="frames to render")
    ap.add_argument("--device", default="cuda", choices=["cuda", "cpu"])
    a = ap.parse_args(argv)
    if a.device == "cuda" and not torch.cuda.is_available():
        print("benchmarks.gpu: no CUDA device here; nothing to time")
        return 0
    device = torch.device(a.device)
    precision = resolve_precision("auto", device)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    print(f"device {name}, torch {torch.__version__}, precision {precision}, {a.size} px, width {a.width}, "
          f"batch {a.batch}")
    model = VelocityVGG(ModelConfig(width=a.width), 1).to(device).to(memory_format=torch.channels_last)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    x = torch.rand(a.batch, 3, a.size, a.size, device=device).to(memory_format=torch.channels_last)
    y = torch.rand(a.batch, device=device)

    def train_step():
        opt.zero_grad(set_to_none=True)
        with autocast(precision, device):
            loss = (model(x).float() - y).pow(2).mean()
        loss.backward()
        opt.step()

    def infer():
        with torch.inference_mode(), autocast(precision, device):
            model(x)

    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    model.train()
    t_train = _timed(train_step, a.steps, sync)
    model.eval()
    t_infer = _timed(infer, a.steps, sync)
    peak = (f", peak memory {torch.cuda.max_memory_allocated(device) / 2**30:.2f} GiB" if device.type == "cuda"
            else "")
    print(f"training:  {a.batch / t_train:8.1f} images/s ({1000 * t_train:.1f} ms a step){peak}")
    print(f"inference: {a.batch / t_infer:8.1f} images/s")

    from data_tools.presets import preset_config
    from data_tools.render import render_frame, sequence_context

    cfg = preset_config("blurred", {"width": a.size, "height": a.size, "n_sequences": 1,
                                    "frames_per_sequence": a.frames, "seed": 0})
    ctx = sequence_context(cfg, 0)
    render_frame(cfg, ctx, 0)  # numba's kernels compile on the first frame
    t0 = time.perf_counter()
    for f in range(a.frames):
        render_frame(cfg, ctx, f)
    dt = (time.perf_counter() - t0) / a.frames
    print(f"rendering: {1 / dt:8.2f} frames/s of blurred at {a.size} px (CPU, one process)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
