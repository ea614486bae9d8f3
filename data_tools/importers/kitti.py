"""KITTI raw importer: <date>/<drive>_sync/image_02/data/*.png + oxts/data/*.txt (30 fields) + timestamps."""

from __future__ import annotations

import math
from datetime import datetime
from pathlib import Path

import numpy as np

from ..config import read_text
from .common import DatasetError, empty_row, read_mapping_csv, read_text_lines, write_imported

# The 30 fields of an oxts line, as documented in KITTI's raw-data devkit.
OXTS_FIELDS = ("lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu", "ax", "ay", "az", "af",
               "al", "au", "wx", "wy", "wz", "wf", "wl", "wu", "pos_accuracy", "vel_accuracy", "navstat", "numsats",
               "posmode", "velmode", "orimode")
CATEGORIES = ("road", "residential", "city", "campus", "person")


def read_timestamps(path: Path) -> np.ndarray:
    """Seconds (float, from the first line) of a KITTI timestamps.txt; rejects non-monotonic times."""
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    times, t0 = [], None
    for n, line in enumerate(read_text_lines(path), 1):
        line = line.strip()
        if not line:
            continue
        try:
            date, frac = (line.split(".") + ["0"])[:2]
            if not frac.isdigit() or line.count(".") > 1:
                raise ValueError(frac)
            whole = datetime.strptime(date, "%Y-%m-%d %H:%M:%S")
            t0 = whole if t0 is None else t0
            # Whole seconds relative to the first line, so nanosecond fractions keep their precision.
            t = (whole - t0).total_seconds() + float("0." + frac)
        except ValueError:
            raise DatasetError(f"{path}:{n}: not a timestamp: '{line}'") from None
        if times and t <= times[-1]:
            raise DatasetError(f"{path}:{n}: timestamp not after the previous line (non-monotonic)")
        times.append(t)
    return np.array(times)


def read_oxts(path: Path) -> dict | None:
    """One oxts file as a field dict, or None when it is missing, not a regular file (a FIFO would block), empty,
    not text or has fewer than 30 numbers."""
    try:
        vals = [float(v) for v in read_text(path, "oxts file").split()]
    except (OSError, ValueError):  # ConfigError (the bounded reader's refusal) is a ValueError
        return None
    if len(vals) < len(OXTS_FIELDS) or not all(math.isfinite(v) for v in vals[:len(OXTS_FIELDS)]):
        return None
    return dict(zip(OXTS_FIELDS, vals))


def _drives(raw: Path) -> list[Path]:
    """Drive folders (*_sync) under a raw root, a date folder, or a drive folder itself."""
    if raw.name.endswith("_sync") and raw.is_dir():
        return [raw]
    found = sorted(p for p in raw.glob("*_sync") if p.is_dir()) + sorted(p for p in raw.glob("*/*_sync") if p.is_dir())
    return found


def import_kitti(raw_dir: str, out: str, categories: str | None = None, camera: str = "image_02",
                 seed: int = 0, progress: bool = True) -> dict:
    """Convert KITTI raw drives to a dataset folder; speed = |(vf, vl, vu)|, outages interpolated linearly."""
    raw = Path(raw_dir)
    if not raw.is_dir():
        raise DatasetError(f"{raw}: not a folder")
    drives = _drives(raw)
    if not drives:
        raise DatasetError(f"{raw}: no KITTI raw drives (<date>/<date>_drive_XXXX_sync) found")
    cat_map = read_mapping_csv(categories, "drive", "category", {c: c for c in CATEGORIES}) if categories else {}
    rows, sources = [], []
    counts = {"interpolated": 0, "unlabelled_images": 0, "labels_without_images": 0, "person_drives": 0}
    bad_oxts: list[str] = []
    for seq, drive in enumerate(drives):
        cat = cat_map.get(drive.name, "")
        if cat == "person":
            counts["person_drives"] += 1  # no ego-motion: excluded, as in the study
            continue
        img_dir, oxts_dir = drive / camera / "data", drive / "oxts" / "data"
        for d in (drive, img_dir, oxts_dir):
            if d.exists() and not d.resolve().is_relative_to(raw.resolve()):
                raise DatasetError(f"{d}: leads outside {raw} through a link; copy the drive in instead")
        if not img_dir.is_dir():
            raise DatasetError(f"{img_dir}: missing image folder")
        if not oxts_dir.is_dir():
            raise DatasetError(f"{oxts_dir}: missing oxts folder")
        images = {int(p.stem): p for p in img_dir.glob("*.png") if p.stem.isdigit()}
        oxts_files = {int(p.stem): p for p in oxts_dir.glob("*.txt") if p.stem.isdigit()}
        counts["labels_without_images"] += len(set(oxts_files) - set(images))
        frames = sorted(images)
        ts_file = drive / camera / "timestamps.txt"
        if ts_file.is_file():
            t = read_timestamps(ts_file)
            if len(t) < (max(frames) + 1 if frames else 0):
                raise DatasetError(f"{ts_file}: {len(t)} lines for {max(frames) + 1} frames")
        else:
            t = np.arange(max(frames) + 1 if frames else 0) * 0.1
        if (drive / "oxts" / "timestamps.txt").is_file():
            read_timestamps(drive / "oxts" / "timestamps.txt")  # validated: monotonic
        data = {f: read_oxts(oxts_files[f]) if f in oxts_files else None for f in frames}
        bad_oxts += [str(oxts_files[f]) for f in frames if f in oxts_files and data[f] is None]
        valid = [f for f in frames if data[f] is not None]
        if len(valid) < 1:
            counts["unlabelled_images"] += len(frames)
            continue
        tv = np.array([t[f] for f in valid])
        series = {k: np.array([data[f][k] for f in valid]) for k in ("vf", "vl", "vu", "wf", "wl", "wu")}
        for f in frames:
            if not (t[f] >= tv[0] - 1e-9 and t[f] <= tv[-1] + 1e-9):
                counts["unlabelled_images"] += 1  # outside the oxts coverage: cannot interpolate
                continue
            if data[f] is None:
                counts["interpolated"] += 1
            v = {k: float(np.interp(t[f], tv, s)) for k, s in series.items()}
            row = empty_row(seq, f, cat)
            # IMU axes (x forward, y left, z up) to camera axes (x right, y down, z forward).
            row.update(speed_mps=math.sqrt(v["vf"] ** 2 + v["vl"] ** 2 + v["vu"] ** 2), vx_mps=-v["vl"],
                       vy_mps=-v["vu"], vz_mps=v["vf"], yaw_rate_dps=math.degrees(v["wu"]),
                       # Angular rates the same way (the cameras are mounted about level with the IMU).
                       wx_dps=-math.degrees(v["wl"]), wy_dps=-math.degrees(v["wu"]), wz_dps=math.degrees(v["wf"]),
                       drive=drive.name,
                       interpolated=int(data[f] is None))
            rows.append(row)
            sources.append(images[f])
    warnings = [f"{v} {k.replace('_', ' ')}" for k, v in counts.items() if v]
    if bad_oxts:
        more = f" and {len(bad_oxts) - 3} more" if len(bad_oxts) > 3 else ""
        warnings.append(f"{len(bad_oxts)} unreadable oxts files interpolated over: {', '.join(bad_oxts[:3])}{more}")
    if not rows and bad_oxts:
        raise DatasetError(f"{raw}: no labelled images: all {len(bad_oxts)} oxts files are unreadable (missing, not a file, "
                           f"empty, not UTF-8 or fewer than {len(OXTS_FIELDS)} finite numbers), e.g. {bad_oxts[0]}")
    return write_imported(out, rows, sources, "kitti", {"importer": "kitti", "raw_dir": str(raw), "counts": counts,
                                                        "warnings": warnings},
                          [("source", raw), ("--categories", categories)], seed=seed, progress=progress)
