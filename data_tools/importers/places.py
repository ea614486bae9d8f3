"""Places-style importer: a folder of class subfolders (MIT Places / SUN), optional indoor/outdoor map."""

from __future__ import annotations

from pathlib import Path

from .common import IMAGE_EXTS, DatasetError, empty_row, read_mapping_csv, write_imported


def import_places(root_dir: str, out: str, indoor: str | None = None, seed: int = 0, progress: bool = True) -> dict:
    """Each image is its own single-frame sequence labelled with its class folder (nested paths joined by '_')."""
    root = Path(root_dir)
    if not root.is_dir():
        raise DatasetError(f"{root}: not a folder")
    indoor_map = read_mapping_csv(indoor, "scene_class", "indoor", {"0": 0, "1": 1}) if indoor else {}
    files = sorted(p for p in root.rglob("*") if p.suffix.lower() in IMAGE_EXTS and p.is_file()
                   and p.parent != root)
    if not files:
        raise DatasetError(f"{root}: no images in class subfolders")
    rows, sources = [], []
    for k, p in enumerate(files):
        cls = "_".join(p.parent.relative_to(root).parts)
        row = empty_row(k, 0, cls)
        row["indoor"] = indoor_map.get(cls, 0) if indoor_map else ""
        rows.append(row)
        sources.append(p)
    classes = sorted({r["scene_class"] for r in rows})
    unmapped = [c for c in classes if indoor_map and c not in indoor_map]
    warnings = [f"{len(unmapped)} classes missing from the indoor map (taken as outdoor)"] if unmapped else []
    return write_imported(out, rows, sources, "places", {"importer": "places", "root": str(root),
                                                         "classes": classes, "warnings": warnings},
                          [("source", root), ("--indoor", indoor)], seed=seed, progress=progress)
