"""Generic importer: any folder of images plus a CSV with at least image and speed (optional sequence)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from ..config import ConfigError
from ..files import confined
from ..limits import MAX_SPEED_MPS
from .common import DatasetError, empty_row, read_csv_rows, write_imported

SPEED_COLUMNS = ("speed_mps", "speed")


def import_folder(root_dir: str, labels: str, out: str, seed: int = 0, progress: bool = True) -> dict:
    """Rows of the CSV become frames; without a 'sequence' column every image is its own sequence (warned)."""
    root = Path(root_dir)
    if not root.is_dir():
        raise DatasetError(f"{root}: not a folder")
    table = read_csv_rows(Path(labels))
    if not table:
        raise DatasetError(f"{labels}: no rows")
    cols = set(table[0])
    speed_col = next((c for c in SPEED_COLUMNS if c in cols), None)
    if "image" not in cols or speed_col is None:
        raise DatasetError(f"{labels}: needs an 'image' column and a 'speed_mps' (or 'speed') column")
    has_seq = "sequence" in cols
    warnings = []
    if not has_seq:
        warnings.append("no 'sequence' column: every image is its own sequence, so neighbouring frames of one "
                        "recording can land in different splits and leak")
        print(f"velnet: warning: {warnings[-1]}", file=sys.stderr)
    rows, sources, seq_ids, frame_in_seq, missing, seen = [], [], {}, {}, 0, {}
    for n, r in enumerate(table, 2):
        name = (r.get("image") or "").strip()
        try:  # an image path stays inside the source folder: no '..', no absolute paths, no links out
            img = confined(root, name, f"{labels}:{n}: image").resolve()
        except ConfigError as exc:
            raise DatasetError(str(exc)) from None
        key_row = (r.get("sequence", ""), name)
        if key_row in seen:
            raise DatasetError(f"{labels}:{n}: image '{name}' is listed twice (first at line {seen[key_row]})")
        seen[key_row] = n
        if not img.is_file():
            missing += 1
            continue
        try:
            speed = float(r[speed_col])
        except (TypeError, ValueError):
            raise DatasetError(f"{labels}:{n}: speed '{r[speed_col]}' is not a number") from None
        if not math.isfinite(speed) or not 0 <= speed <= MAX_SPEED_MPS:
            raise DatasetError(f"{labels}:{n}: speed must be in [0, {MAX_SPEED_MPS:g}] m/s, got {speed}")
        key = r["sequence"] if has_seq else f"row{n}"
        seq = seq_ids.setdefault(key, len(seq_ids))
        frame = int(r["frame"]) if r.get("frame", "").strip().lstrip("-").isdigit() else frame_in_seq.get(seq, 0)
        frame_in_seq[seq] = frame + 1
        row = empty_row(seq, frame, r.get("scene_class", ""))
        row["speed_mps"] = speed
        rows.append(row)
        sources.append(img)
    on_disk = {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()}
    unlabelled = len(on_disk - {r["image"] for r in table} - {Path(labels).name})
    if missing:
        warnings.append(f"{missing} labels without images")
    if unlabelled:
        warnings.append(f"{unlabelled} files without labels ignored")
    return write_imported(out, rows, sources, "folder", {"importer": "folder", "root": str(root),
                                                         "labels": str(labels), "warnings": warnings},
                          [("source", root), ("--labels", labels)], seed=seed, progress=progress)
