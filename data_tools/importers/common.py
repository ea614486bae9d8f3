"""Shared writer for imported datasets: PNG images, labels.csv, sequence splits, manifest; atomic."""

from __future__ import annotations

import csv
import hashlib
import io
import os
import shutil
from pathlib import Path

from PIL import Image

from ..config import ConfigError, atomic_write_json, atomic_write_text
from ..render import LABEL_COLUMNS, check_output_dir, split_sequences

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


class DatasetError(ConfigError):
    """A source dataset is malformed; the message names the file (and line)."""


def write_imported(out: str | os.PathLike, rows: list[dict], sources: list[Path], source: str, meta: dict,
                   seed: int = 0, progress: bool = True) -> dict:
    """Write rows (label dicts) and their source images as a dataset folder at `out`, atomically."""
    from tqdm import tqdm

    out = Path(out)
    check_output_dir(out)
    if not rows:
        raise DatasetError(f"{source}: no labelled images found")
    partial = out.with_name(out.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)
    (partial / "images").mkdir(parents=True)
    splits = split_sequences([r["sequence"] for r in rows], seed=seed)
    sizes = set()
    try:
        for k, (row, src) in enumerate(tqdm(list(zip(rows, sources)), desc=f"import {source}", disable=not progress)):
            name = f"images/{int(row['sequence']):04d}_{int(row['frame']):06d}.png"
            dst = partial / name
            if dst.exists():
                raise DatasetError(f"{src}: duplicate frame {row['frame']} in sequence {row['sequence']}")
            try:
                with Image.open(src) as im:
                    sizes.add(im.size)
                    if src.suffix.lower() == ".png" and im.mode in ("RGB", "L", "I;16", "RGBA"):
                        shutil.copyfile(src, dst)
                    else:
                        im.convert("RGB").save(dst)
            except DatasetError:
                raise
            except Exception as exc:
                raise DatasetError(f"{src}: not a readable image ({type(exc).__name__})") from None
            row["image"] = name
            row["split"] = splits[row["sequence"]]
        buf = io.StringIO()
        cols = LABEL_COLUMNS + [c for c in rows[0] if c not in LABEL_COLUMNS]
        w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n", extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
        atomic_write_text(partial / "labels.csv", buf.getvalue())
        files = {p.relative_to(partial).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
                 for p in sorted((partial / "images").glob("*.png")) + [partial / "labels.csv"]}
        warnings = list(meta.get("warnings", []))
        if len(sizes) > 1:
            warnings.append(f"mixed image sizes {sorted(sizes)[:4]}: training resizes all to one input size")
        manifest = {"format": "velnet-dataset/1", "source": source, "n_frames": len(rows),
                    "n_sequences": len(splits), "split_frames": {k: sum(1 for r in rows if r["split"] == k)
                                                                  for k in ("train", "val", "test")},
                    "size": list(sorted(sizes)[0]), "files": files, **meta, "warnings": warnings}
        atomic_write_json(partial / "manifest.json", manifest)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    if out.exists():
        out.rmdir()
    os.replace(partial, out)
    return manifest


def empty_row(sequence: int, frame: int, scene_class: str = "") -> dict:
    """A label row with every standard column present (empty where unknown)."""
    row = {c: "" for c in LABEL_COLUMNS}
    row.update(sequence=int(sequence), frame=int(frame), scene_class=scene_class, indoor=0)
    return row


def read_csv_rows(path: Path) -> list[dict]:
    """Rows of a CSV file, with a clear error for a missing or unreadable file."""
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    try:
        with open(path, newline="") as f:
            return list(csv.DictReader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise DatasetError(f"{path}: unreadable CSV ({exc})") from None
