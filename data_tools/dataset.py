"""The dataset-folder protocol shared by the renderer and the importers.

A dataset folder is images/*.png, labels.csv (LABEL_COLUMNS) and manifest.json (sha256 of every file).
It is built in `OUT.partial/` (marked as velnet's), under an OS lock on OUT, and renamed to OUT when
complete: the rename is the moment a dataset exists. Splits are by whole sequences, never frames.
"""

from __future__ import annotations

import csv
import hashlib
import io
import os
import shutil
from pathlib import Path

import numpy as np

from .config import ConfigError
from .files import atomic_write_json, atomic_write_text, check_out_name, csv_cell

LABEL_COLUMNS = (
    ["image", "sequence", "frame", "split", "scene_class", "indoor", "speed_mps", "vx_mps", "vy_mps", "vz_mps",
     "yaw_rate_dps", "wx_dps", "wy_dps", "wz_dps", "exposure_s", "blur_speed_mps", "blur_px_max", "n_subframes",
     "median_depth_m"]
    + [f"e{r}{c}" for r in range(3) for c in range(4)]
    + ["blur_kind", "psf_length_px", "psf_angle_deg", "gauss_sigma_px"]
)
# Written after LABEL_COLUMNS only where the render sets them (light_spread, readout_s, reverse_fraction).
OPTIONAL_LABEL_COLUMNS = ("light_per_s", "readout_s", "reversed")


def split_sequences(sequences, fractions=(0.7, 0.15, 0.15), seed: int = 0) -> dict:
    """Sequence id -> 'train' / 'val' / 'test' by a seeded shuffle of whole sequences (never frames)."""
    ids = sorted(set(sequences))
    order = [ids[i] for i in np.random.default_rng([seed, 999]).permutation(len(ids))]
    n = len(ids)
    n_val = int(round(fractions[1] * n))
    n_test = int(round(fractions[2] * n))
    if n >= 3:
        n_val = max(n_val, 1 if fractions[1] > 0 else 0)
        n_test = max(n_test, 1 if fractions[2] > 0 else 0)
    n_train = n - n_val - n_test
    return {s: ("train" if k < n_train else "val" if k < n_train + n_val else "test") for k, s in enumerate(order)}


PARTIAL_MARKER = ".velnet-partial"


def open_partial(partial: Path, keep_if) -> None:
    """Make (or take over) a dataset's `.partial` folder; only a folder velnet's marker identifies is reused.

    `keep_if(partial)` says whether an existing velnet partial folder can be resumed; otherwise it
    is removed and made afresh. A `.partial` folder without the marker is someone else's: refused.
    """
    if partial.exists():
        if not (partial / PARTIAL_MARKER).is_file():
            raise ConfigError(f"{partial} exists and was not made by velnet (no {PARTIAL_MARKER} marker); "
                              "move it away or choose another --out")
        if keep_if(partial):
            return
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    atomic_write_json(partial / PARTIAL_MARKER, {"pid": os.getpid(), "by": "velnet"})


def check_output_dir(out: Path) -> None:
    """Refuse an output folder named unplainly, that is a link, exists and is not empty, or whose parent is read-only."""
    check_out_name(out)
    if out.is_symlink():
        # The finished dataset is renamed onto --out: a link there would be replaced, not followed.
        raise ConfigError(f"--out {out} is a symbolic link; give the folder it points to instead")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"--out {out} exists and is not an empty folder")
    parent = out.resolve().parent
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not os.access(probe, os.W_OK):
        raise ConfigError(f"--out {out}: {probe} is not writable")


def finish_dataset(partial: Path, out: Path, rows: list[dict], columns: list[str], fields: dict) -> dict:
    """Write labels.csv and manifest.json (with sha256 of every file) into `partial`, then rename it to `out`.

    Shared by the renderer and the importers: the rename is the moment a dataset exists.
    """
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    for row in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else csv_cell(v)) for k, v in row.items()})
    atomic_write_text(partial / "labels.csv", buf.getvalue())
    files = {p.relative_to(partial).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
             for p in sorted((partial / "images").glob("*.png")) + sorted((partial / "motion").glob("*.npy"))
             + [partial / "labels.csv"]}
    manifest = {"format": "velnet-dataset/1", "n_frames": len(rows), "files": files,
                "split_frames": {k: sum(1 for r in rows if r["split"] == k) for k in ("train", "val", "test")},
                **fields}
    atomic_write_json(partial / "manifest.json", manifest)
    if out.exists():
        out.rmdir()
    os.replace(partial, out)
    return manifest
