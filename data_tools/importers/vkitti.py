"""Virtual KITTI importer (1.3.x and 2.x layouts); speed by the study's method from the extrinsics.

1.3.x: vkitti_1.3.1_extrinsicsgt/<scene>_<variation>.txt ("frame" + 16 values of the 4x4 world-to-camera
matrix per line), images vkitti_1.3.1_rgb/<scene>/<variation>/<frame:05d>.png.
2.x:   Scene<NN>/<variation>/extrinsic.txt ("frame cameraID" + 16 values), images
       Scene<NN>/<variation>/frames/rgb/Camera_0/rgb_<frame:05d>.jpg.
Camera positions P = -R^T T, velocity = temporal difference of positions (data_tools.poses).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..limits import MAX_SPEED_MPS
from ..poses import positions_from_extrinsics
from .common import DatasetError, empty_row, read_text_lines, write_imported

FRAME_RATE_HZ = 10.0


def read_extrinsics(path: Path, camera_column: bool) -> dict[int, np.ndarray]:
    """frame -> 4x4 world-to-camera matrix from a vKITTI extrinsics file (camera 0 only for 2.x)."""
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    out = {}
    lines = read_text_lines(path)
    if not lines or not lines[0].strip().startswith("frame"):
        raise DatasetError(f"{path}:1: expected a header line starting with 'frame'")
    width = 18 if camera_column else 17
    for n, line in enumerate(lines[1:], 2):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != width:
            raise DatasetError(f"{path}:{n}: expected {width} values, got {len(parts)}")
        try:
            vals = [float(v) for v in parts]
        except ValueError:
            raise DatasetError(f"{path}:{n}: non-numeric value") from None
        if not all(np.isfinite(vals)):
            raise DatasetError(f"{path}:{n}: NaN or infinite value")
        if vals[0] != int(vals[0]) or vals[0] < 0 or (camera_column and vals[1] != int(vals[1])):
            raise DatasetError(f"{path}:{n}: frame and camera must be non-negative integers")
        if camera_column and int(vals[1]) != 0:
            continue
        frame = int(vals[0])
        if frame in out:
            raise DatasetError(f"{path}:{n}: frame {frame} appears twice")
        if out and frame < max(out):
            raise DatasetError(f"{path}:{n}: frame {frame} after frame {max(out)} (non-monotonic)")
        out[frame] = _rigid(np.array(vals[-16:]).reshape(4, 4), f"{path}:{n}")
    if len(out) < 2:
        raise DatasetError(f"{path}: fewer than two frames")
    return out


def _rigid(E: np.ndarray, where: str) -> np.ndarray:
    """E when it is a rigid world-to-camera transform (orthonormal 3x3, bottom row 0 0 0 1); else DatasetError."""
    R = E[:3, :3]
    if not np.allclose(E[3], [0, 0, 0, 1], atol=1e-6):
        raise DatasetError(f"{where}: bottom row {E[3].tolist()} is not 0 0 0 1 (not a rigid transform)")
    # Orthonormal, not necessarily proper: a y-up world seen by a y-down camera flips handedness.
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-3):
        raise DatasetError(f"{where}: the rotation part is not orthonormal (R^T R != I: not a camera pose)")
    return E


def _scenes(root: Path, variation: str) -> list[tuple[str, Path, callable, bool]]:
    """(scene name, extrinsics file, frame -> image path, has camera column) for both layouts."""
    found = []
    for ext_dir in sorted(root.glob("*extrinsicsgt*")):
        rgb_dir = next(iter(sorted(root.glob("*_rgb"))), None)
        for f in sorted(ext_dir.glob(f"*_{variation}.txt")):
            scene = f.stem[: -len(variation) - 1]
            if rgb_dir is None:
                raise DatasetError(f"{root}: no *_rgb folder beside {ext_dir.name}")
            found.append((scene, f, lambda fr, s=scene, d=rgb_dir: d / s / variation / f"{fr:05d}.png", False))
    for f in sorted(root.glob(f"Scene*/{variation}/extrinsic.txt")):
        base = f.parent / "frames" / "rgb" / "Camera_0"
        found.append((f.parent.parent.name, f, lambda fr, b=base: b / f"rgb_{fr:05d}.jpg", True))
    return found


def import_vkitti(root_dir: str, out: str, variation: str = "clone", seed: int = 0, progress: bool = True) -> dict:
    """Convert one vKITTI variation (clone, fog, rain, ...) to a dataset folder; scenes are sequences."""
    root = Path(root_dir)
    if not root.is_dir():
        raise DatasetError(f"{root}: not a folder")
    scenes = _scenes(root, variation)
    if not scenes:
        raise DatasetError(f"{root}: no virtual KITTI extrinsics for variation '{variation}' "
                           "(1.3.x *extrinsicsgt/<scene>_<variation>.txt or 2.x Scene*/<variation>/extrinsic.txt)")
    rows, sources, missing = [], [], 0
    for seq, (scene, ext_file, image_of, cam_col) in enumerate(scenes):
        E = read_extrinsics(ext_file, cam_col)
        frames = sorted(E)
        P = positions_from_extrinsics(np.stack([E[f] for f in frames]))
        dt = np.diff(np.array(frames)) / FRAME_RATE_HZ
        v_world = np.diff(P, axis=0) / dt[:, None]
        v_world = np.concatenate([v_world, v_world[-1:]])
        fast = np.flatnonzero(np.linalg.norm(v_world, axis=1) > MAX_SPEED_MPS)
        if len(fast):
            raise DatasetError(f"{ext_file}: frame {frames[fast[0]]} moves the camera at "
                               f"{np.linalg.norm(v_world[fast[0]]):.3g} m/s, over {MAX_SPEED_MPS:g} m/s "
                               "(a jump in the poses, not motion)")
        for k, f in enumerate(frames):
            img = image_of(f)
            if not img.is_file():
                missing += 1
                continue
            R = E[f][:3, :3]
            v_cam = R @ v_world[k]
            row = empty_row(seq, f, "")
            row.update(speed_mps=float(np.linalg.norm(v_world[k])), vx_mps=float(v_cam[0]), vy_mps=float(v_cam[1]),
                       vz_mps=float(v_cam[2]), scene=scene, variation=variation)
            for r in range(3):
                for c in range(4):
                    row[f"e{r}{c}"] = float(E[f][r, c])
            rows.append(row)
            sources.append(img)
    warnings = [f"{missing} extrinsics without an image"] if missing else []
    return write_imported(out, rows, sources, "vkitti", {"importer": "vkitti", "variation": variation,
                                                         "root": str(root), "warnings": warnings},
                          [("source", root)], seed=seed, progress=progress)

