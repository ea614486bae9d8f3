"""Importers on small fixture trees written in the real on-disk formats."""

import json

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from data_tools.importers.common import DatasetError
from data_tools.importers.folder import import_folder
from data_tools.importers.kitti import OXTS_FIELDS, import_kitti
from data_tools.importers.places import import_places
from data_tools.importers.vkitti import import_vkitti
from data_tools.poses import camera_to_world_rotation, extrinsic_from_pose
from velnet.cli import main


def _img(path, seed=0, size=(40, 24), fmt=None):
    """A small random RGB image file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.random.default_rng(seed).integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    Image.fromarray(arr).save(path, format=fmt)


def oxts_line(vf, vl, vu, wu):
    """A 30-field oxts line with the given velocities (m/s) and yaw rate (rad/s)."""
    vals = dict.fromkeys(OXTS_FIELDS, 0.0)
    vals.update(lat=49.0, lon=8.4, alt=110.0, vf=vf, vl=vl, vu=vu, wf=0.01, wl=-0.03, wu=wu, navstat=4, numsats=8,
                posmode=5,
                velmode=5, orimode=6)
    return " ".join(f"{vals[k]:.10g}" for k in OXTS_FIELDS)


def _kitti_drive(raw, name, n=6, speeds=None, gap=None, ts_bad=False):
    """Write one KITTI raw drive: images, image timestamps, oxts files and timestamps."""
    d = raw / "2011_09_26" / f"2011_09_26_drive_{name}_sync"
    speeds = speeds if speeds is not None else [10.0 + i for i in range(n)]
    ts = [f"2011-09-26 13:02:{25 + i // 10:02d}.{(i % 10) * 100000000 + 3:09d}" for i in range(n)]
    if ts_bad:
        ts[3], ts[2] = ts[2], ts[3]
    for i in range(n):
        _img(d / "image_02" / "data" / f"{i:010d}.png", seed=i)
        p = d / "oxts" / "data" / f"{i:010d}.txt"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text("" if i == gap else oxts_line(speeds[i], 0.5, 0.1, 0.02) + "\n")
    (d / "image_02" / "timestamps.txt").write_text("\n".join(ts) + "\n")
    (d / "oxts" / "timestamps.txt").write_text("\n".join(ts) + "\n")
    return d


def test_kitti_import(tmp_path):
    raw = tmp_path / "raw"
    for k, name in enumerate(["0001", "0002", "0005", "0009"]):
        _kitti_drive(raw, name, gap=3 if k == 0 else None)
    cats = tmp_path / "cats.csv"
    cats.write_text("drive,category\n2011_09_26_drive_0001_sync,City\n2011_09_26_drive_0002_sync,Road\n"
                    "2011_09_26_drive_0005_sync,Residential\n2011_09_26_drive_0009_sync,Person\n")
    m = import_kitti(str(raw), str(tmp_path / "out"), categories=str(cats), progress=False)
    df = pd.read_csv(tmp_path / "out" / "labels.csv")
    assert m["counts"]["person_drives"] == 1 and m["counts"]["interpolated"] == 1
    assert set(df.scene_class) == {"city", "road", "residential"} and len(df) == 18
    d1 = df[df.drive == "2011_09_26_drive_0001_sync"].sort_values("frame")
    expected = np.sqrt((10.0 + np.arange(6)) ** 2 + 0.5 ** 2 + 0.1 ** 2)  # the gap at 3 interpolates 12 and 14
    np.testing.assert_allclose(d1.speed_mps, expected, rtol=1e-9)
    assert d1.interpolated.tolist() == [0, 0, 0, 1, 0, 0]
    assert (df.groupby("sequence").split.nunique() == 1).all() and set(df.split) == {"train", "val", "test"}
    np.testing.assert_allclose(df.yaw_rate_dps, np.degrees(0.02))
    # IMU rates (forward, left, up) in the camera's axes (right, down, forward).
    np.testing.assert_allclose(df[["wx_dps", "wy_dps", "wz_dps"]].to_numpy(), np.degrees([[0.03, -0.02, 0.01]] * len(df)))
    for name in m["files"]:
        assert (tmp_path / "out" / name).is_file()


def test_kitti_malformed(tmp_path):
    raw = tmp_path / "raw"
    _kitti_drive(raw, "0001", ts_bad=True)
    with pytest.raises(DatasetError, match=r"timestamps.txt:4: .*non-monotonic"):
        import_kitti(str(raw), str(tmp_path / "out"), progress=False)
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()
    with pytest.raises(DatasetError, match="no KITTI raw drives"):
        import_kitti(str(tmp_path), str(tmp_path / "out2"), progress=False)
    raw2 = tmp_path / "raw2"
    d = _kitti_drive(raw2, "0003")
    import shutil
    shutil.rmtree(d / "oxts" / "data")
    with pytest.raises(DatasetError, match="missing oxts folder"):
        import_kitti(str(raw2), str(tmp_path / "out3"), progress=False)
    bad = tmp_path / "cats.csv"
    bad.write_text("drive,category\nx,Mars\n")
    with pytest.raises(DatasetError, match=r"cats.csv:2: unknown category"):
        import_kitti(str(raw), str(tmp_path / "out4"), categories=str(bad), progress=False)


def _poses(n, speed, yaw0):
    """Extrinsics of a camera moving at `speed` m/s (10 Hz) along a yawed heading; also positions."""
    R = camera_to_world_rotation(yaw0, 0.02)
    fwd = R @ np.array([0.0, 0.0, 1.0])
    P = np.array([np.array([3.0, -1.6, 5.0]) + fwd * speed * (i / 10.0) for i in range(n)])
    return [extrinsic_from_pose(R, p) for p in P], P


def test_vkitti_1x_and_2x(tmp_path):
    root1 = tmp_path / "v1"
    for k, scene in enumerate(["0001", "0002", "0006"]):
        E, P = _poses(5, 8.0 + k, 0.3 * k)
        lines = ["frame r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1"]
        lines += [" ".join([str(i)] + [f"{v:.12g}" for v in e.ravel()]) for i, e in enumerate(E)]
        f = root1 / "vkitti_1.3.1_extrinsicsgt" / f"{scene}_clone.txt"
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("\n".join(lines) + "\n")
        for i in range(5):
            _img(root1 / "vkitti_1.3.1_rgb" / scene / "clone" / f"{i:05d}.png", seed=i)
    import_vkitti(str(root1), str(tmp_path / "o1"), progress=False)
    df = pd.read_csv(tmp_path / "o1" / "labels.csv")
    assert len(df) == 15
    for k, (_, g) in enumerate(df.groupby("sequence")):
        np.testing.assert_allclose(g.speed_mps, 8.0 + k, rtol=1e-6)
        # Camera-frame velocity of a camera moving along its own optical axis: (0, 0, speed).
        np.testing.assert_allclose(g[["vx_mps", "vy_mps"]].to_numpy(), 0, atol=1e-6)

    root2 = tmp_path / "v2"
    for k in range(3):
        E, P = _poses(4, 5.0 + k, 0.1)
        lines = ["frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1"]
        for i, e in enumerate(E):
            for cam in (0, 1):
                e2 = e.copy()
                e2[0, 3] += 0.532 * cam  # the right camera is offset; it must be ignored
                lines.append(" ".join([str(i), str(cam)] + [f"{v:.12g}" for v in e2.ravel()]))
        f = root2 / f"Scene0{k + 1}" / "fog" / "extrinsic.txt"
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("\n".join(lines) + "\n")
        for i in range(4):
            _img(f.parent / "frames" / "rgb" / "Camera_0" / f"rgb_{i:05d}.jpg", seed=i, fmt="JPEG")
    m = import_vkitti(str(root2), str(tmp_path / "o2"), variation="fog", progress=False)
    df2 = pd.read_csv(tmp_path / "o2" / "labels.csv")
    assert m["variation"] == "fog" and len(df2) == 12
    np.testing.assert_allclose(df2.groupby("sequence").speed_mps.mean().to_numpy(), [5.0, 6.0, 7.0], rtol=1e-6)
    bad = root2 / "Scene01" / "fog" / "extrinsic.txt"
    bad.write_text(bad.read_text().replace("\n2 0 ", "\n2 0 1.0 ", 1))
    with pytest.raises(DatasetError, match=r"extrinsic.txt:\d+: expected 18 values"):
        import_vkitti(str(root2), str(tmp_path / "o3"), variation="fog", progress=False)
    with pytest.raises(DatasetError, match="no virtual KITTI extrinsics"):
        import_vkitti(str(root2), str(tmp_path / "o4"), variation="rain", progress=False)


def test_places_import(tmp_path):
    root = tmp_path / "places"
    for k, rel in enumerate(["highway/a.jpg", "highway/b.jpg", "bedroom/c.png", "hotel_room/d.jpg",
                             "a/abbey/e.jpg", "village/f.png"]):
        _img(root / rel, seed=k, fmt="PNG" if rel.endswith("png") else "JPEG")
    indoor = tmp_path / "indoor.csv"
    indoor.write_text("scene_class,indoor\nbedroom,1\nhotel_room,1\nhighway,0\nvillage,0\na_abbey,0\n")
    m = import_places(str(root), str(tmp_path / "out"), indoor=str(indoor), progress=False)
    df = pd.read_csv(tmp_path / "out" / "labels.csv")
    assert m["classes"] == ["a_abbey", "bedroom", "highway", "hotel_room", "village"]
    assert df.set_index("scene_class").indoor.to_dict()["bedroom"] == 1 and len(df) == 6
    assert df.sequence.nunique() == 6


def test_folder_import(tmp_path, capsys):
    root = tmp_path / "imgs"
    for i in range(6):
        _img(root / f"f{i}.png", seed=i, size=(40 + 8 * (i % 2), 24))
    _img(root / "unlabelled.png")
    labels = tmp_path / "labels.csv"
    labels.write_text("image,speed_mps\n" + "".join(f"f{i}.png,{i * 1.5}\n" for i in range(6)) + "gone.png,3\n")
    m = import_folder(str(root), str(labels), str(tmp_path / "out"), progress=False)
    assert "leak" in capsys.readouterr().err
    assert any("labels without images" in w for w in m["warnings"])
    assert any("without labels" in w for w in m["warnings"]) and any("mixed image sizes" in w for w in m["warnings"])
    df = pd.read_csv(tmp_path / "out" / "labels.csv")
    assert sorted(df.speed_mps) == [i * 1.5 for i in range(6)]
    labels.write_text("image,sequence,speed_mps\nf0.png,a,1\nf1.png,a,fast\n")
    with pytest.raises(DatasetError, match=r"labels.csv:3: speed 'fast'"):
        import_folder(str(root), str(labels), str(tmp_path / "out2"), progress=False)
    labels.write_text("file,velocity\nf0.png,1\n")
    with pytest.raises(DatasetError, match="needs an 'image' column"):
        import_folder(str(root), str(labels), str(tmp_path / "out3"), progress=False)


def test_import_cli(tmp_path, capsys):
    root = tmp_path / "imgs"
    for i in range(4):
        _img(root / f"f{i}.png", seed=i)
    labels = tmp_path / "l.csv"
    labels.write_text("image,sequence,frame,speed_mps\n" + "".join(f"f{i}.png,{i // 2},{i % 2},{i}\n" for i in range(4)))
    assert main(["import", "folder", str(root), "--labels", str(labels), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert "4 frames in 2 sequences" in capsys.readouterr().out
    assert json.loads((tmp_path / "o" / "manifest.json").read_text())["source"] == "folder"
    assert main(["import", "kitti", str(tmp_path / "nope"), "--out", str(tmp_path / "k"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "not a folder" in err and len(err.splitlines()) == 1
