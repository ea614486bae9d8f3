"""Cold start of `velnet predict`: command to answer for one image, against the model's own load + one forward.

    python -m benchmarks.predict_cold --checkpoint CKPT IMAGE [--repeats 3]

Both are timed in fresh processes (nothing cached in the interpreter), interleaved, best of
--repeats. The reference process imports torch and torchvision, rebuilds the model from the
checkpoint and runs one forward pass: the floor any predict command pays. The ratio says what
velnet adds on top (image decoding, calibration, the OOD score, the camera check, output).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time

REFERENCE = """
import sys, time
t0 = time.perf_counter()
import torch
from velnet.checkpoint import model_from_checkpoint
model, cfg = model_from_checkpoint(sys.argv[1])
with torch.no_grad():
    model(torch.rand(1, 3, cfg.data.image_height, cfg.data.image_width))
print(time.perf_counter() - t0)
"""


def main(argv=None) -> int:
    """Print both cold-start times and their ratio."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("image")
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args(argv)
    cmd, ref = [], []
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "velnet.cli", "predict", a.image, "--checkpoint", a.checkpoint],
                       check=True, capture_output=True)
        cmd.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", REFERENCE, a.checkpoint], check=True, capture_output=True)
        ref.append(time.perf_counter() - t0)
    print(f"velnet predict, one image, fresh process: {min(cmd):.2f} s (best of {a.repeats})")
    print(f"model load + one forward, fresh process:  {min(ref):.2f} s")
    print(f"ratio predict / (load + forward): {min(cmd) / min(ref):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
