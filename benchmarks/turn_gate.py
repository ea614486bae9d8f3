"""The ground-blur turn gate (velnet.baselines.ground_blur.MIN_TURN_GAIN): false turns on renders that do not turn.

    python -m benchmarks.turn_gate [--sequences N] [--size PX]

Renders `blurred` at coupling 0 with the benchmark world seed 21 (not a study split) at 36 ms, whose lane keeping
turns by a few deg/s at most (under 0.1 px over the exposure at 64 px): every turn the speed-and-turn search
reports there is false. For each frame the no-turn speed search gives the trough's rho, the joint search its
best (speed, yaw rate) pair; the gain is how much the turn deepens the trough in z units. The table gives the
share of measured frames whose gain passes each gate, the false-turn rate the gate admits.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    """Render, search, print the false-turn rate per gate."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sequences", type=int, default=40)
    ap.add_argument("--size", type=int, default=64)
    a = ap.parse_args(argv)
    from data_tools.camera import Camera
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset
    from velnet.baselines import ground_blur as gb
    from velnet.data import load_split

    cfg = preset_config("blurred", {"context_coupling": 0.0, "exposure_s": 0.036, "n_sequences": a.sequences,
                                    "frames_per_sequence": 2, "width": a.size, "height": a.size, "seed": 21,
                                    "split_fractions": (0.0, 0.0, 1.0)})
    tmp = Path(tempfile.mkdtemp(prefix="velnet-turn-gate-"))
    try:
        render_dataset(cfg, tmp / "d", workers=1, progress=False)
        te = load_split(tmp / "d", "test", (a.size, a.size))
        cam = Camera.from_render_config(cfg)
        gains, yaw_true = [], []
        for i in range(len(te)):
            img = te.images[i].permute(1, 2, 0).numpy()
            c = cam.with_exposure(float(te.labels.exposure_s.iloc[i]))
            plain = gb.ground_blur_speed(img, c)
            if plain.speed_mps is None:
                continue
            turn = gb.ground_blur_speed(img, c, search_yaw=True, min_turn_gain=-math.inf)  # every turn it finds
            gains.append((plain.rho - turn.rho) * math.sqrt(turn.n_pixels))
            yaw_true.append(float(te.labels.yaw_rate_dps.iloc[i]))
    finally:
        shutil.rmtree(tmp)
    g = np.asarray(gains)
    print(f"turn gate: {len(te)} frames of blurred_c0 (seed 21, {a.size} px, 36 ms), {len(g)} with a speed; "
          f"true |yaw rate| at most {np.abs(yaw_true).max():.1f} deg/s")
    for gate in (3, 4, 5, 6, 8, 10, 12, 15):
        print(f"  gate {gate:>4}: false turns on {np.mean(g >= gate):6.1%} of measured frames")
    print(f"  in use: MIN_TURN_GAIN = {gb.MIN_TURN_GAIN:g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
