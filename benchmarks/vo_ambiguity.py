"""Where the two-frame VO's ambiguity thresholds come from: its alias rule swept on renders of their own seed.

    python -m benchmarks.vo_ambiguity [--sequences 40] [--frames 4] [--seed 101] [--size 64]

Renders `blurred` at the quickstart's exposure (x3 at 64 px) with context_coupling 0 (speeds over the
whole range), aligns every consecutive pair once, and for each (separation m, cost fraction) of the
alias rule (velnet.baselines.ground_vo.aliases: a best minimum at the search range's end rivalled by an interior
one, then a second interior minimum within a cost fraction) prints the share of pairs it reports as unmeasurable,
the pairs above 50 % error it still reports as a number, and the 95th / 99th percentile and median of
the relative error of the pairs it keeps. Seed 101 is this sweep's own: no study test split and not the
seed benchmarks.ego_speed reports on.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import numpy as np

from data_tools.camera import Camera
from data_tools.presets import preset_config
from data_tools.render import render_frame, sequence_context

SEPARATIONS_M = (0.25, 0.5, 1.0)
FRACTIONS = (0.02, 0.05, 0.1, 0.2, 0.3)


def pairs(n_seq: int, frames: int, seed: int, size: int, preset: str = "blurred",
          speed_mps: tuple[float, float] = (0.5, 30.0)) -> list[dict]:
    """Every consecutive pair's truth (m/s), estimate (m/s or None), and coarse curve, from one VO call each."""
    from velnet.baselines import ground_vo

    over = {"width": size, "height": size, "seed": seed, "n_sequences": n_seq, "frames_per_sequence": frames,
            "context_coupling": 0.0, "global_speed_mps": list(speed_mps)}
    cfg = preset_config(preset, over)
    if size == 64 and cfg.exposure_s > 0:  # the quickstart's 3x exposure at 64 px (benchmarks.ego_speed)
        cfg = preset_config(preset, {**over, "exposure_s": 3 * cfg.exposure_s})
    dt = 1.0 / cfg.frame_rate_hz
    cam = replace(Camera.from_render_config(cfg), frame_interval_s=dt)
    out = []
    for s in range(n_seq):
        ctx = sequence_context(cfg, s)
        imgs = [render_frame(cfg, ctx, f) for f in range(frames)]
        for f in range(frames - 1):
            (a, row), (b, _) = imgs[f], imgs[f + 1]
            gm = ground_vo.ground_plane_motion(a, b, cam)
            measured = gm.curve[0] and gm.reason is None or (gm.reason or "").startswith("periodic ground")
            est = float(np.hypot(gm.forward_m, gm.lateral_m) / dt) if measured else None
            out.append({"truth": row["speed_mps"], "estimate": est, "grid": np.array(gm.curve[0]),
                        "errs": np.array(gm.curve[1])})
    return out


def sweep(rows: list[dict], separation_m: float, fraction: float, range_end: bool = True) -> dict:
    """The alias rule at one setting over the pairs (range_end: with its rule for a best minimum at the search's
    end): unmeasured share, >50 % errors kept, tail and median of the pairs kept."""
    from velnet.baselines import ground_vo

    old = ground_vo.AMBIGUITY_SEPARATION_M, ground_vo.AMBIGUITY_COST_FRACTION
    ground_vo.AMBIGUITY_SEPARATION_M, ground_vo.AMBIGUITY_COST_FRACTION = separation_m, fraction
    try:
        rel, unmeasured = [], 0
        for r in rows:
            if r["estimate"] is None:
                unmeasured += 1
                continue
            e = np.where(np.isfinite(r["errs"]), r["errs"], np.nan)
            rivals, kind = ground_vo.aliases(r["grid"], r["errs"], int(np.nanargmin(e)))
            if rivals and (range_end or kind != "range end"):
                unmeasured += 1
                continue
            rel.append(abs(r["estimate"] - r["truth"]) / max(r["truth"], 1e-9))
    finally:
        ground_vo.AMBIGUITY_SEPARATION_M, ground_vo.AMBIGUITY_COST_FRACTION = old
    rel = np.array(rel)
    return {"unmeasured": unmeasured / len(rows), "over_50": int((rel > 0.5).sum()),
            "p95": float(np.percentile(rel, 95)), "p99": float(np.percentile(rel, 99)),
            "median": float(np.median(rel))}


def main(argv=None) -> int:
    """Print the sweep's table."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sequences", type=int, default=40)
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--min-speed", type=float, default=0.5, help="speeds drawn from here to 30 m/s (where aliases "
                    "live: 20-30 m/s)")
    a = ap.parse_args(argv)
    rows = pairs(a.sequences, a.frames, a.seed, a.size, speed_mps=(a.min_speed, 30.0))
    print(f"VO alias rule on {len(rows)} pairs of blurred {a.size}x{a.size} (seed {a.seed}, coupling 0); "
          f"speeds {a.min_speed:g}-30 m/s")
    rows = [r for r in rows if r["truth"] > 0.5]
    print(f"{'separation m':>12} {'fraction':>8} {'unmeasured':>10} {'>50% kept':>9} {'p95':>7} {'p99':>7} "
          f"{'median':>7}")
    print(f"{'(no rule)':>12} {'':>8} " + _line(sweep(rows, 1e9, -1.0, range_end=False)))
    print(f"{'range end':>12} {'only':>8} " + _line(sweep(rows, 1e9, -1.0)))
    for sep in SEPARATIONS_M:
        for frac in FRACTIONS:
            print(f"{sep:>12g} {frac:>8g} " + _line(sweep(rows, sep, frac)))
    return 0


def _line(r: dict) -> str:
    """One row of the table."""
    return (f"{r['unmeasured']:>10.1%} {r['over_50']:>9d} {r['p95']:>7.1%} {r['p99']:>7.1%} "
            f"{r['median']:>7.1%}")


if __name__ == "__main__":
    sys.exit(main())
