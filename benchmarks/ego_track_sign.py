"""The ego-motion track's sign from the previous frame on rendered test sequences: how often it is right.

    python -m benchmarks.ego_track_sign DATASET CHECKPOINT [--sequences 60]

Each test sequence of a rendered motion-labelled dataset is tracked as a clip (its frames in order, the preset's
frame interval, the sequence's exposure) by a sign-invariant motion-field model; for every frame whose sign the
track read from its previous frame (`sign = neighbour`), the six-vector is right when it points the true one's way
(its dot product with the truth positive), the criterion exp10's sign rows use.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from velnet.config import EGO_TARGETS
from velnet.data import dataset_render_config
from velnet.ego_track import ego_track


def main(argv: list[str] | None = None) -> int:
    """Print the share of neighbour-read signs that are right, with the counts."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("checkpoint")
    ap.add_argument("--sequences", type=int, default=60)
    args = ap.parse_args(argv)
    root = Path(args.dataset)
    labels = pd.read_csv(root / "labels.csv")
    labels = labels[labels.split == "test"]
    dt_s = 1.0 / dataset_render_config(root).frame_rate_hz
    right = wrong = unresolved = 0
    seqs = sorted(labels.sequence.unique())[:args.sequences]
    for q in seqs:
        rows = labels[labels.sequence == q].sort_values("frame")
        track = ego_track([str(root / p) for p in rows.image], args.checkpoint, dt_s=dt_s,
                          exposure_s=float(rows.exposure_s.iloc[0]), progress=False)
        for r, y in zip(track.rows[1:], rows[list(EGO_TARGETS)].to_numpy(float)[1:]):
            if r["sign"] != "neighbour":
                unresolved += 1
            elif float(np.dot([r[t] for t in EGO_TARGETS], y)) > 0:
                right += 1
            else:
                wrong += 1
    print(f"{root.name}, {len(seqs)} test sequences at {dt_s * 1000:.0f} ms a frame: the previous frame's sign right on "
          f"{right}, wrong on {wrong} (share right {right / max(right + wrong, 1):.3f}), unresolved on {unresolved}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
