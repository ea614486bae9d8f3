"""Shared writer for imported datasets: PNG images, labels.csv, sequence splits, manifest; atomic."""

from __future__ import annotations

import csv
import io
import os
import shutil
import sys
from pathlib import Path

from ..config import MAX_TABLE_INPUT_BYTES, ConfigError, read_text
from ..dataset import (
    LABEL_COLUMNS,
    PARTIAL_MARKER,
    check_output_dir,
    finish_dataset,
    open_partial,
    split_sequences,
)
from ..files import check_apart, open_image, output_lock

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class DatasetError(ConfigError):
    """A source dataset is malformed; the message names the file (and line)."""


def write_imported(out: str | os.PathLike, rows: list[dict], sources: list[Path], source: str, meta: dict,
                   inputs: list[tuple[str, str | os.PathLike | None]], seed: int = 0, progress: bool = True) -> dict:
    """Write rows (label dicts) and their source images as a dataset folder at `out`, atomically.

    `inputs` (what, path) are the files and folders the import read: `out` may be none of them nor inside one.
    """
    out = Path(out)
    check_apart([("--out", out)], inputs)
    if not rows:
        raise DatasetError(f"{source}: no labelled images found")
    with output_lock(out, progress=progress):
        check_output_dir(out)
        return _write_locked(out, rows, sources, source, meta, seed, progress)


def _write_locked(out: Path, rows: list[dict], sources: list[Path], source: str, meta: dict, seed: int,
                  progress: bool) -> dict:
    """write_imported's work, with the output lock held."""
    from tqdm import tqdm

    partial = out.with_name(out.name + ".partial")
    open_partial(partial, lambda p: False)  # an import always starts afresh
    (partial / "images").mkdir()
    splits = split_sequences([r["sequence"] for r in rows], seed=seed)
    n_seq = len(set(splits))
    warnings = list(meta.get("warnings", []))
    if n_seq < 3:
        warnings.append(f"only {n_seq} sequence(s): training needs at least 3 (train, val and test are split by "
                        "sequence), so this dataset can be evaluated but not trained on")
        print(f"velnet: warning: {warnings[-1]}", file=sys.stderr)
    sizes = set()
    try:
        for row, src in tqdm(list(zip(rows, sources)), desc=f"import {source}", disable=not progress):
            name = f"images/{int(row['sequence']):04d}_{int(row['frame']):06d}.png"
            dst = partial / name
            if dst.exists():
                raise DatasetError(f"{src}: duplicate frame {row['frame']} in sequence {row['sequence']}")
            im = open_image(src)  # missing, unreadable or over the shared pixel bound: one line
            # Writing is outside the read guard: a full disk says so, it does not blame the image.
            with im:
                sizes.add(im.size)
                if src.suffix.lower() == ".png" and im.mode in ("RGB", "L", "I;16", "RGBA"):
                    shutil.copyfile(src, dst)
                else:
                    im.convert("RGB").save(dst)
            row["image"] = name
            row["split"] = splits[row["sequence"]]
        if len(sizes) > 1:
            warnings.append(f"mixed image sizes {sorted(sizes)[:4]}: training resizes all to one input size")
        cols = LABEL_COLUMNS + [c for c in rows[0] if c not in LABEL_COLUMNS]
        (partial / PARTIAL_MARKER).unlink()
        return finish_dataset(partial, out, rows, cols, {"source": source, "n_sequences": len(splits),
                                                         "size": list(sorted(sizes)[0]), **meta,
                                                         "warnings": warnings})
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise


def empty_row(sequence: int, frame: int, scene_class: str = "") -> dict:
    """A label row with every standard column present (empty where unknown)."""
    row = {c: "" for c in LABEL_COLUMNS}
    row.update(sequence=int(sequence), frame=int(frame), scene_class=scene_class, indoor=0)
    return row


def read_mapping_csv(path: str | os.PathLike, key: str, value: str, allowed: dict) -> dict:
    """key -> allowed[value] from a two-column CSV; values match case-insensitively, errors name file:line."""
    path = Path(path)
    out = {}
    for n, r in enumerate(read_csv_rows(path), 2):
        if key not in r or value not in r:
            raise DatasetError(f"{path}: needs columns '{key}' and '{value}'")
        v = (r[value] or "").strip().lower()
        if v not in allowed:
            raise DatasetError(f"{path}:{n}: unknown {value} '{r[value]}' (one of {', '.join(allowed)})")
        out[(r[key] or "").strip()] = allowed[v]
    return out


def read_csv_rows(path: Path) -> list[dict]:
    """Rows of a CSV file, with a clear error for a missing or unreadable file."""
    if not path.exists():
        raise DatasetError(f"{path}: file not found")
    try:
        text = read_text(path, "CSV file", MAX_TABLE_INPUT_BYTES).removeprefix("\ufeff")  # a BOM is not a column
        return list(csv.DictReader(io.StringIO(text, newline="")))
    except ConfigError as exc:
        raise DatasetError(str(exc)) from None
    except (OSError, csv.Error) as exc:
        raise DatasetError(f"{path}: unreadable CSV ({exc})") from None


def read_text_lines(path: Path) -> list[str]:
    """Lines of a UTF-8 text file; DatasetError naming the file when it is missing or not UTF-8."""
    try:
        return read_text(path, "text file").splitlines()
    except ConfigError as exc:
        raise DatasetError(str(exc)) from None
