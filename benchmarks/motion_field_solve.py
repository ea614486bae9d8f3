"""The motion-field solve on a render's true field and depth (the oracle), one variant a row: how much of each axis
the solve itself leaves, before any network.

    python -m benchmarks.motion_field_solve data/cache/handheld-XXXX [--split val]

Rows (RMSE / zero-velocity RMSE per axis, the frames of the chosen split, sign-aligned where the set is read up
to sign): the signed field through the linear solve (a global shutter's, or with the rolling shutter's row timing
at each polynomial degree); the field's doubled-angle form (its lines, what a global shutter shows) through the
lifted solve, before and after each pixel is re-signed. The rotation's slope on the truth shows what the exposure
averages away (a frame holds the mean motion over its exposure, the labels the motion at the frame time).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from data_tools.camera import Camera
from velnet import ego_solve as mf
from velnet.config import EGO_TARGETS
from velnet.data import dataset_render_config, load_motion_labels
from velnet.motion_field import dense_targets


def ratios(pred: torch.Tensor, y: np.ndarray) -> np.ndarray:
    """RMSE / zero-velocity RMSE (6,) of predictions (N, 6) against y (N, 6), each frame's sign nearer y."""
    p = mf.align_sign(pred.float(), torch.tensor(y, dtype=torch.float32)).double().numpy()
    return np.sqrt(((p - y) ** 2).mean(axis=0)) / np.sqrt((y ** 2).mean(axis=0))


def main(argv: list[str] | None = None) -> int:
    """Print the oracle's ratios per solve variant."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--split", default="val", help="train, val, test or all (default val)")
    args = ap.parse_args(argv)
    root = Path(args.dataset)
    labels = pd.read_csv(root / "labels.csv")
    if args.split != "all":
        labels = labels[labels.split == args.split]
    rc = dataset_render_config(root)
    cam = Camera.from_render_config(rc)
    dense = dense_targets(load_motion_labels(root, labels), (cam.height_px, cam.width_px))
    field, logz = dense[:, :2], dense[:, 2:3]
    e = torch.tensor(labels.exposure_s.to_numpy(np.float32))
    y = labels[list(EGO_TARGETS)].to_numpy(np.float64)
    solve = (e, cam.focal_px, cam.width_px, cam.height_px, None)
    print(f"{root.name}: {len(labels)} frames ({args.split}), readout {rc.readout_s:g} s; RMSE / zero-velocity RMSE "
          "per axis " + " ".join(EGO_TARGETS))
    rows = {"signed, global solve": mf.ego_from_dense(field, logz, *solve)}
    if rc.readout_s > 0:
        keep = mf.ROW_TIME_DEGREE
        for deg in (1, 2, 3, 4):
            mf.ROW_TIME_DEGREE = deg
            rows[f"signed, row timing degree {deg}"] = mf.ego_from_dense(field, logz, *solve, rc.readout_s)
        mf.ROW_TIME_DEGREE = keep
    else:
        g = mf.doubled(field)
        lifted = mf.solve_lifted(g, logz.exp(), *solve)
        rows["lines, lifted solve"] = torch.cat([lifted[:, :3], torch.rad2deg(lifted[:, 3:])], dim=1)
        rows["lines, lifted then re-signed"] = mf.ego_from_dense(g, logz, *solve, 0.0, True)
    for name, pred in rows.items():
        print(f"  {name:34s}" + " ".join(f"{v:6.3f}" for v in ratios(pred, y)))
    best = rows["signed, global solve"].double().numpy()
    slope = [float((best[:, k] * y[:, k]).sum() / (y[:, k] ** 2).sum()) for k in range(3, 6)]
    print("  rotation's slope on the truth (global solve): " + " ".join(f"{s:.3f}" for s in slope)
          + f"; exposures {np.percentile(labels.exposure_s, 5) * 1000:.0f}-"
            f"{np.percentile(labels.exposure_s, 95) * 1000:.0f} ms (5-95 %)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
