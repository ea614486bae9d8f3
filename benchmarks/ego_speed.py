"""Two-frame ego-speed baselines on renders with exact ground truth, over the whole 0.5-30 m/s range.

    python -m benchmarks.ego_speed [--sequences N] [--frames F] [--seed S]
    python -m benchmarks.ego_speed --tail [--sequences 40] [--frames 4] [--seed 202]

Methods: `ground_plane_direct` (velnet's default: direct alignment of the ground plane between
the frames, velnet/baselines/ground_vo.py), `dis_ground_rows` (OpenCV DIS dense flow, the
vertical flow of ground rows turned into metres; the method velnet used before) and
`single_image_blur` (the first frame of each pair alone: the radial blur of its ground plane,
velnet/baselines/ground_blur.py; on `sharp`, which has no blur, it is the negative control: the
frames are read as if exposed like `blurred`, and every speed it reports there is a false alarm). Every
consecutive pair of every sequence counts (context_coupling 0, so speeds cover the whole range);
a pair a method reports as unmeasurable counts as a failure, not as an error. Settings: 64x64 at
the quickstart's exposures (x3) and 128x96 at the presets' own. Targets: median relative error
<= 10 % at 128x96 and <= 20 % at 64x64 on `sharp` and `blurred`.

`--tail` prints the ground-plane VO's error tail per speed bin (0-10, 10-20, 20-30 m/s) at 64x64 and 128x96,
`sharp` and `blurred` at 36 ms: the 95th and 99th percentile relative error of the pairs reported as a number,
the share of pairs reported above 50 % error, and the share unmeasured; for the VO as it was (the best minimum
of the cost curve, periodic ground or not), two-frame (periodic ground unmeasured) and with the third frame
(velnet.baselines.ground_vo.resolve_aliases over each sequence's pairs), all from the same alignments.
Targets on a fresh seed at 64 px, blurred: no pair above 50 % reported, p99 <= 15 %, unmeasured <= 5 %
(two-frame) and <= 1 % (third frame), the median no worse than before.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace

import numpy as np

from data_tools.camera import Camera
from data_tools.presets import preset_config
from data_tools.render import render_frame, sequence_context

BINS_MPS = ((0.0, 5.0), (5.0, 10.0), (10.0, 20.0), (20.0, 30.5))
TARGETS = {64: 0.20, 128: 0.10}


def _ground_direct(a, b, dt, cfg, row):
    """Speed (m/s) or None from the ground-plane alignment."""
    from velnet.baselines.ground_vo import ground_plane_motion

    return ground_plane_motion(a, b, replace(Camera.from_render_config(cfg), frame_interval_s=dt)).speed_mps


def _dis_rows(a, b, dt, cfg, row):
    """Speed (m/s) or None from DIS flow of ground rows."""
    from velnet.baselines.flow import dense_flow, ground_plane_speed_mps

    v = ground_plane_speed_mps(dense_flow(a, b), replace(Camera.from_render_config(cfg), frame_interval_s=dt))
    return v if math.isfinite(v) else None


def _ground_blur(a, b, dt, cfg, row):
    """Speed (m/s) or None from the radial blur of frame a's ground plane alone (one image, no second frame)."""
    from velnet.baselines.ground_blur import ground_blur_speed

    exposure = row["exposure_s"] or row["null_exposure_s"]  # a sharp frame is read as if exposed (control)
    return ground_blur_speed(a, Camera.from_render_config(cfg).with_exposure(exposure)).speed_mps


METHODS = {"ground_plane_direct": _ground_direct, "dis_ground_rows": _dis_rows, "single_image_blur": _ground_blur}


def evaluate(preset: str, width: int, height: int, exposure_scale: float, n_seq: int, frames: int, seed: int):
    """Per-method arrays of (true speed, estimate or nan) and seconds per pair."""
    cfg = preset_config(preset, {"width": width, "height": height, "seed": seed, "n_sequences": n_seq,
                                 "frames_per_sequence": frames, "context_coupling": 0.0})
    if exposure_scale != 1.0 and cfg.exposure_s > 0:
        cfg = preset_config(preset, {"width": width, "height": height, "seed": seed, "n_sequences": n_seq,
                                     "frames_per_sequence": frames, "context_coupling": 0.0,
                                     "exposure_s": cfg.exposure_s * exposure_scale})
    dt = 1.0 / cfg.frame_rate_hz
    # Negative control of the one-image method: `sharp` frames carry no blur, and are read with the exposure
    # the `blurred` preset has at this size; every number it then reports is a false trough.
    null_exposure = preset_config("blurred", {"width": width, "height": height}).exposure_s * exposure_scale
    out = {m: {"y": [], "p": [], "t": 0.0} for m in METHODS}
    for s in range(n_seq):
        ctx = sequence_context(cfg, s)
        imgs = [render_frame(cfg, ctx, f) for f in range(frames)]
        for f in range(frames - 1):
            (a, row), (b, _) = imgs[f], imgs[f + 1]
            row = {**row, "null_exposure_s": null_exposure}
            for name, fn in METHODS.items():
                t0 = time.perf_counter()
                v = fn(a, b, dt, cfg, row)
                out[name]["t"] += time.perf_counter() - t0
                out[name]["y"].append(row["speed_mps"])
                out[name]["p"].append(np.nan if v is None else v)
    return out


def summary(y, p, lo=0.0, hi=1e9):
    """(n, median rel. error, 90th-percentile rel. error, failure rate) for lo <= speed < hi (speed > 0.5)."""
    y, p = np.asarray(y), np.asarray(p)
    sel = (y >= lo) & (y < hi) & (y > 0.5)
    if not sel.any():
        return 0, float("nan"), float("nan"), float("nan")
    ok = sel & np.isfinite(p)
    rel = np.abs(p[ok] - y[ok]) / y[ok]
    fail = 1 - ok.sum() / sel.sum()
    if not len(rel):
        return int(sel.sum()), float("nan"), float("nan"), fail
    return int(sel.sum()), float(np.median(rel)), float(np.percentile(rel, 90)), float(fail)


TAIL_BINS_MPS = ((0.0, 10.0), (10.0, 20.0), (20.0, 30.5))
TAIL_EXPOSURE_S = 0.036


def tail_estimates(preset: str, width: int, height: int, n_seq: int, frames: int, seed: int) -> dict:
    """Truth and the VO's estimates (m/s, nan where unmeasured) of every consecutive pair: as before the alias rule,
    two-frame, and with the third frame."""
    from velnet.baselines.ground_vo import ground_plane_motion, resolve_aliases

    over = {"width": width, "height": height, "seed": seed, "n_sequences": n_seq, "frames_per_sequence": frames,
            "context_coupling": 0.0}
    cfg = preset_config(preset, {**over, "exposure_s": TAIL_EXPOSURE_S} if preset != "sharp" else over)
    dt = 1.0 / cfg.frame_rate_hz
    cam = replace(Camera.from_render_config(cfg), frame_interval_s=dt)
    out = {k: [] for k in ("truth", "before", "two_frame", "three_frame")}
    for s in range(n_seq):
        ctx = sequence_context(cfg, s)
        imgs = [render_frame(cfg, ctx, f) for f in range(frames)]
        motions = [ground_plane_motion(imgs[f][0], imgs[f + 1][0], cam) for f in range(frames - 1)]
        for (v3, _), m, f in zip(resolve_aliases(motions, [dt] * len(motions)), motions, range(frames - 1)):
            aliased = len(m.candidates_m) > 1
            out["truth"].append(imgs[f][1]["speed_mps"])
            out["before"].append(np.hypot(m.forward_m, m.lateral_m) / dt if aliased else m.speed_mps or np.nan)
            out["two_frame"].append(np.nan if m.speed_mps is None else m.speed_mps)
            out["three_frame"].append(np.nan if v3 is None else v3)
    return {k: np.asarray(v, np.float64) for k, v in out.items()}


def tail_row(y: np.ndarray, p: np.ndarray) -> dict:
    """n, median, 95th and 99th percentile relative error of the pairs measured, share > 50 % error, share unmeasured."""
    sel = y > 0.5
    y, p = y[sel], p[sel]
    ok = np.isfinite(p)
    rel = np.abs(p[ok] - y[ok]) / y[ok]
    q = (lambda x: float(np.percentile(rel, x))) if len(rel) else (lambda x: float("nan"))
    return {"n": int(len(y)), "median": q(50), "p95": q(95), "p99": q(99),
            "over_50": float((rel > 0.5).sum() / max(len(y), 1)), "unmeasured": float(1 - ok.mean()) if len(y) else 0.0}


def tail_main(a) -> int:
    """Print the tail table (see the module docstring)."""
    print(f"ground-plane VO tail: {a.sequences} sequences x {a.frames} frames per setting, coupling 0, seed {a.seed}; "
          f"blurred at {TAIL_EXPOSURE_S * 1000:.0f} ms")
    print(f"{'setting':<16} {'VO':<12} {'speed m/s':>9} {'n':>4} {'median':>7} {'p95':>7} {'p99':>7} {'>50%':>6} "
          f"{'unmeas.':>7}")
    for (w, h) in ((64, 64), (128, 96)):
        for preset in ("sharp", "blurred"):
            est = tail_estimates(preset, w, h, a.sequences, a.frames, a.seed)
            for method in ("before", "two_frame", "three_frame"):
                for lo, hi in ((0.0, 1e9),) + TAIL_BINS_MPS:
                    sel = (est["truth"] >= lo) & (est["truth"] < hi)
                    r = tail_row(est["truth"][sel], est[method][sel])
                    label = "all" if hi == 1e9 else f"{lo:.0f}-{min(hi, 30):.0f}"
                    cells = [f"{r[k]:.1%}" if np.isfinite(r[k]) else "-" for k in ("median", "p95", "p99")]
                    print(f"{preset + f' {w}x{h}':<16} {method:<12} {label:>9} {r['n']:4d} {cells[0]:>7} {cells[1]:>7} "
                          f"{cells[2]:>7} {r['over_50']:>6.1%} {r['unmeasured']:>7.1%}")
    return 0


def main(argv=None) -> int:
    """Print the table of every method, domain and size, binned by speed, with the targets (--tail: the VO's tail)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sequences", type=int, default=16)
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--seed", type=int, default=21)
    ap.add_argument("--tail", action="store_true", help="the ground-plane VO's error tail, before and after")
    a = ap.parse_args(argv)
    if a.tail:
        return tail_main(a)
    print(f"ego-speed benchmark: {a.sequences} sequences x {a.frames} frames per setting (every consecutive pair), "
          f"context_coupling 0, seed {a.seed}")
    print(f"{'setting':<26} {'method':<20} {'speed m/s':>9} {'n':>4} {'median':>7} {'p90':>7} {'fail':>6} "
          f"{'ms/call':>8}")
    verdicts = []
    for (w, h, scale) in ((64, 64, 3.0), (128, 96, 1.0)):
        for preset in ("sharp", "blurred", "dusk"):
            res = evaluate(preset, w, h, scale, a.sequences, a.frames, a.seed)
            name = f"{preset} {w}x{h}" + (f" exp x{scale:g}" if scale != 1 and preset != "sharp" else "")
            for method, r in res.items():
                ms = 1000 * r["t"] / max(len(r["y"]), 1)
                for lo, hi in ((0.0, 1e9),) + BINS_MPS:
                    n, med, p90, fail = summary(r["y"], r["p"], lo, hi)
                    label = "all" if hi == 1e9 else f"{lo:.0f}-{min(hi, 30):.0f}"
                    pct = [f"{x:.1%}" if np.isfinite(x) else "-" for x in (med, p90, fail)]
                    timing = f"{ms:.1f}" if label == "all" else ""
                    print(f"{name:<26} {method:<20} {label:>9} {n:4d} {pct[0]:>7} {pct[1]:>7} {pct[2]:>6} {timing:>8}")
                if method == "ground_plane_direct" and preset in ("sharp", "blurred"):
                    med = summary(r["y"], r["p"])[1]
                    verdicts.append(f"{name}: median {med:.1%} vs target <= {TARGETS[w]:.0%}: "
                                    f"{'met' if med <= TARGETS[w] else 'MISSED'}")
    print("\n" + "\n".join(verdicts))
    return 0


if __name__ == "__main__":
    sys.exit(main())
