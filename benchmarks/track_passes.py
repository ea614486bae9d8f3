"""Frames/s of both tracks (speed and six-axis ego-motion) in this process, and a digest of their rows.

    python -m benchmarks.track_passes --speed CKPT --ego CKPT --frames DIR [--repeat 3] [--exposure-s 0.018]

Run it under two trees (PYTHONPATH=<other checkout>) to compare revisions: the digest says whether the tracks'
outputs are the same, frames/s how much a change costs or saves (alternate the runs: a host's speed drifts).
The CNN alone is timed (no VO); one thread, so that a run beside other work takes one core.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import time

import torch


def _digest(rows: list[dict]) -> str:
    """sha256 of the rows (every value, floats to 6 significant digits) of a track."""
    def norm(v):
        return f"{v:.6g}" if isinstance(v, float) else v
    text = json.dumps([{k: norm(v) for k, v in sorted(r.items())} for r in rows], default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def main(argv=None) -> int:
    """Time each track over the frames `repeat` times; print frames/s and the rows' digest as JSON lines."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speed", required=True, help="a speed checkpoint (best.pt)")
    ap.add_argument("--ego", required=True, help="a motion_field checkpoint (best.pt)")
    ap.add_argument("--frames", required=True, help="a folder of frames")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--exposure-s", type=float, default=0.018)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    import velnet
    from velnet.ego_track import ego_track
    from velnet.track import speed_track

    runs = {"speed": lambda: speed_track([a.frames], a.speed, vo=None, progress=False),
            "ego": lambda: ego_track([a.frames], a.ego, exposure_s=a.exposure_s, progress=False)}
    for name, run in runs.items():
        run()  # warm: imports, the first allocation
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            track = run()
            dt = time.perf_counter() - t0
            print(json.dumps({"track": name, "tree": velnet.__file__, "frames": len(track.rows),
                              "frames_per_s": round(len(track.rows) / dt, 1), "digest": _digest(track.rows)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
