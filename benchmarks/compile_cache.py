"""What `torch.compile` costs a study whose models share one shape, when inductor's caches persist across processes.

    python -m benchmarks.compile_cache [--processes K] [--images N]

K fresh processes, one after another, each build the quick model (width 0.25, 64 px, batch 32,
channels_last, bf16 where the CPU does bf16 arithmetic and fp32 where it would emulate it, as
`precision = "auto"` trains) and time their first training step (compilation included) and the steady step rate,
compiled, all with one TORCHINDUCTOR_CACHE_DIR made empty for this run: process 1 compiles cold,
the rest find inductor's FX-graph and AOT-autograd caches filled. Beside them an uncompiled process
gives the plain step rate. The verdict projects one model of N training images (the quickstart's
blurred model: 252 sequences x 3 frames x 12 epochs = 9,072): compile pays when the warm compile
costs less than the steps it saves. A projection from one shape and one batch, not a study measured.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile


def _run(variant: str, cache_dir: str) -> dict:
    """One benchmarks.train worker process (quick setting, train mode) with the given inductor cache folder."""
    env = {**os.environ, "TORCHINDUCTOR_CACHE_DIR": cache_dir}
    out = subprocess.run([sys.executable, "-m", "benchmarks.train", "--worker", "quick", variant, "train"],
                         capture_output=True, text=True, env=env)
    if out.returncode != 0:
        raise SystemExit(f"compile_cache: worker {variant} failed: {out.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    """Cold and warm compile times, step rates, and the per-model verdict."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--processes", type=int, default=3)
    ap.add_argument("--images", type=int, default=9072)
    a = ap.parse_args(argv)
    from velnet.inference import native_bf16

    batch = 32  # benchmarks.train's quick training batch
    base = "bf16+cl" if native_bf16() else "fp32+cl"  # the precision "auto" trains at
    with tempfile.TemporaryDirectory(prefix="velnet-inductor-") as cache:
        plain = _run(base, cache)
        compiled = [_run(base + "+compile", cache) for _ in range(a.processes)]
    step_plain_s = batch / plain["img_s"]
    print(f"compile_cache: quick model, {plain['threads']} thread(s); plain {base} {plain['img_s']:.0f} img/s, "
          f"first step {plain['first_step_s']:.1f} s")
    for k, r in enumerate(compiled):
        extra = r["first_step_s"] - batch / r["img_s"]
        print(f"  process {k + 1} ({'cold' if k == 0 else 'warm'} cache): first step {r['first_step_s']:.1f} s "
              f"(compile {extra:.1f} s), then {r['img_s']:.0f} img/s ({r['img_s'] / plain['img_s']:.2f}x plain)")
    warm = compiled[1:] or compiled
    warm_compile_s = min(r["first_step_s"] - batch / r["img_s"] for r in warm) - (plain["first_step_s"] - step_plain_s)
    img_s = max(r["img_s"] for r in warm)
    saved_s = a.images / plain["img_s"] - a.images / img_s
    cold_s = compiled[0]["first_step_s"] - plain["first_step_s"]
    print(f"  one model of {a.images} training images: compiled steps save {saved_s:.1f} s; compile costs "
          f"{cold_s:.1f} s cold, {warm_compile_s:.1f} s warm (over the plain first step) -> "
          f"{'pays' if saved_s > warm_compile_s else 'does not pay'} with a warm cache, "
          f"{'pays' if saved_s > cold_s else 'does not pay'} cold")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
