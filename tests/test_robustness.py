"""Hostile and careless input across every command, in-process: one line, exit 2, nothing lost or leaked.

Every case asserts: exit status 2, exactly one line on stderr starting `velnet: error:`, no
traceback, no file written anywhere but the lock file beside --out, and no `.partial` left.
"""

import errno
import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from velnet.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _tree(root: Path) -> set[str]:
    """Every file and folder under root, relative."""
    return {p.relative_to(root).as_posix() for p in root.rglob("*")}


def _refused(tmp_path, capsys, argv, words=""):
    """Run argv in tmp_path and check the one-line refusal guarantees; returns the error line."""
    before = _tree(tmp_path)
    rc = main(argv)
    cap = capsys.readouterr()
    err = [line for line in cap.err.strip().splitlines() if not line.startswith("velnet: warning:")]
    assert rc == 2, (argv, cap.err)
    assert len(err) == 1 and err[0].startswith("velnet: error:"), cap.err
    assert "Traceback" not in cap.err and words.lower() in err[0].lower(), err[0]
    new = {p for p in _tree(tmp_path) - before if not Path(p).name.endswith(".lock")}
    assert not new, f"files written: {sorted(new)}"
    assert not list(tmp_path.rglob("*.partial")), "a .partial folder was left behind"
    return err[0]


def _frame(path, size=(64, 64), seed=0):
    """A random RGB PNG."""
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.random.default_rng(seed).integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)).save(path)
    return path


# ------------------------------------------------------------------ render: numbers and sizes

@pytest.mark.parametrize("sets, words", [
    (["exposure_s=nan"], "exposure_s"), (["frame_rate_hz=1e-300"], "frame_rate_hz"), (["gain=nan"], "gain"),
    (["far_m=-1"], "far_m"), (["pitch_deg=nan"], "pitch_deg"), (["camera_height_m=-5"], "camera_height_m"),
    (["read_noise=inf"], "read_noise"), (["split_fractions=[nan, 0.5, 0.5]"], "split_fractions"),
    (["exposure_s=1e9"], "exposure_s"), (["aa_samples=0"], "aa_samples"), (["texture_lod_bias=99"], "lod"),
])
def test_render_refuses_nonsense_numbers(tmp_path, capsys, monkeypatch, sets, words):
    monkeypatch.chdir(tmp_path)
    argv = ["render", "blurred", "--out", "d", "--n-sequences", "2", "--frames-per-sequence", "1", "--size", "32x32"]
    _refused(tmp_path, capsys, argv + sum([["--set", s] for s in sets], []), words)


def test_render_refuses_negative_seed_and_huge_counts(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, ["render", "blurred", "--out", "d", "--seed", "-1"], "seed")
    _refused(tmp_path, capsys, ["render", "blurred", "--out", "d", "--n-sequences", "1000000000"], "frames")


def test_partial_folder_not_made_by_velnet_is_left_alone(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.partial").mkdir()
    (tmp_path / "d.partial" / "thesis.tex").write_text("years of work")
    rc = main(["render", "blurred", "--out", "d", "--n-sequences", "2", "--frames-per-sequence", "1",
               "--size", "32x32"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "not made by velnet" in err[0]
    assert (tmp_path / "d.partial" / "thesis.tex").read_text() == "years of work" and not (tmp_path / "d").exists()


# ------------------------------------------------------------------ train and configs

@pytest.mark.parametrize("extra, words", [
    (["--set", "data.target=scene_class"], "scene_class"), (["--set", "data.target=nothing"], "nothing"),
    (["--image-size", "100000x100000"], "pixels"), (["--image-size", "16x16"], "at least 32"),
    (["--set", "train.threads=-5"], "threads"), (["--set", "train.lr=nan"], "train.lr"),
    (["--out", "runs/.."], "train.name"), (["--set", "train.warmup_epochs=99"], "warmup"),
])
def test_train_refuses_before_writing_anything(tmp_path, capsys, monkeypatch, tiny_dataset, extra, words):
    monkeypatch.chdir(tmp_path)
    argv = ["train", "--data", str(tiny_dataset), "--out", "runs/x", "--epochs", "1", "--quiet"] + extra
    _refused(tmp_path, capsys, argv, words)


def test_non_utf8_toml(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.toml").write_bytes(b"[train]\nname = \"caf\xe9\"\n")
    _refused(tmp_path, capsys, ["train", "bad.toml"], "UTF-8")
    _refused(tmp_path, capsys, ["run", "bad.toml"], "UTF-8")


@pytest.mark.parametrize("name", ["..", ".", "../escape", "/abs", "a/b", ""])
def test_study_name_is_one_safe_folder(tmp_path, capsys, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, ["run", str(ROOT / "experiments" / "quickstart.toml"), "--set",
                                f'study.name="{name}"', "--set", f'study.runs_dir="{tmp_path}/runs"'], "study.name")


# ------------------------------------------------------------------ checkpoints

def _checkpoint_variants(tiny_run, tmp_path):
    """name -> path of a broken checkpoint."""
    good = torch.load(tiny_run / "best.pt", weights_only=True)
    out = {}
    wrong = dict(good)
    wrong["config"] = json.loads(json.dumps(good["config"]))
    wrong["config"]["model"]["width"] = 0.25  # architecture mismatch
    torch.save(wrong, out.setdefault("mismatch", tmp_path / "mismatch.pt"))
    torch.save({**good, "config": [1, 2]}, out.setdefault("config_list", tmp_path / "config_list.pt"))
    torch.save({**good, "model": "weights"}, out.setdefault("model_str", tmp_path / "model_str.pt"))
    with open(out.setdefault("protocol4", tmp_path / "p4.pt"), "wb") as f:
        pickle.dump({"format": "x"}, f, protocol=4)
    return out


@pytest.mark.parametrize("kind", ["mismatch", "config_list", "model_str", "protocol4"])
def test_broken_checkpoints(tiny_run, tmp_path, capsys, monkeypatch, kind):
    path = _checkpoint_variants(tiny_run, tmp_path)[kind]
    img = _frame(tmp_path / "img.png", (48, 48))
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, ["predict", str(img), "--checkpoint", str(path)], "checkpoint")
    _refused(tmp_path, capsys, ["evaluate", "--checkpoint", str(path), "--data", str(tmp_path)], "checkpoint")


# ------------------------------------------------------------------ baselines

def test_baselines_refuse_tiny_and_flat_images(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    small = _frame(tmp_path / "small.png", (8, 8))
    _refused(tmp_path, capsys, ["estimate-blur", str(small)], "too small")
    _refused(tmp_path, capsys, ["flow-speed", str(small), str(small)], "too small")
    Image.new("RGB", (64, 64), (90, 90, 90)).save(tmp_path / "flat.png")
    _refused(tmp_path, capsys, ["estimate-blur", str(tmp_path / "flat.png")], "no blur")
    big = _frame(tmp_path / "big.png")
    _refused(tmp_path, capsys, ["flow-speed", str(big), str(big), "--dt", "nan"], "--dt")
    _refused(tmp_path, capsys, ["blur-speed", str(small), "--exposure-s", "0.01"], "too small")
    _refused(tmp_path, capsys, ["blur-speed", str(big), "--exposure-s", "nan"], "--exposure-s")
    _refused(tmp_path, capsys, ["blur-speed", str(big), "--exposure-s", "0"], "--exposure-s")
    _refused(tmp_path, capsys, ["blur-speed", str(big), "--exposure-s", "0.01", "--focal-px", "-1"], "--focal-px")
    _refused(tmp_path, capsys, ["blur-speed", str(tmp_path / "flat.png"), "--exposure-s", "0.01"], "no texture")
    _refused(tmp_path, capsys, ["blur-speed", str(tmp_path / "missing.png"), "--exposure-s", "0.01"], "missing.png")


# ------------------------------------------------------------------ importers

def _folder_source(tmp_path, rows: str, name="labels.csv", bom=False):
    """A folder source with four images and a labels CSV (optionally starting with a UTF-8 BOM)."""
    src = tmp_path / "src"
    for i in range(4):
        _frame(src / f"f{i}.png", (40, 24), seed=i)
    data = rows.encode()
    (tmp_path / name).write_bytes((b"\xef\xbb\xbf" if bom else b"") + data)
    return src, tmp_path / name


@pytest.mark.parametrize("image", ["../outside.png", "ABS"])
def test_folder_import_path_escape(tmp_path, capsys, monkeypatch, image):
    monkeypatch.chdir(tmp_path)
    secret = _frame(tmp_path / "outside.png", (40, 24))
    image = str(secret) if image == "ABS" else image
    src, labels = _folder_source(tmp_path, f"image,sequence,speed_mps\nf0.png,a,1\n{image},a,2\n")
    line = _refused(tmp_path, capsys, ["import", "folder", str(src), "--labels", str(labels), "--out", "o",
                                       "--quiet"], "not inside")
    assert "labels.csv:3" in line


def test_folder_import_bom_and_duplicates(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rows = "image,sequence,frame,speed_mps\n" + "".join(f"f{i}.png,{i % 3},{i},{i}\n" for i in range(4))
    src, labels = _folder_source(tmp_path, rows, bom=True)
    assert main(["import", "folder", str(src), "--labels", str(labels), "--out", "o", "--quiet"]) == 0
    capsys.readouterr()
    src, labels = _folder_source(tmp_path, "image,speed_mps\nf0.png,1\nf1.png,2\nf0.png,1\n", name="dup.csv")
    assert "first at line 2" in _refused(tmp_path, capsys, ["import", "folder", str(src), "--labels", str(labels),
                                                             "--out", "o2", "--quiet"], "listed twice")


def test_import_on_a_full_disk_says_so(tmp_path, capsys, monkeypatch):
    import shutil

    monkeypatch.chdir(tmp_path)
    src, labels = _folder_source(tmp_path, "image,sequence,speed_mps\n" + "".join(
        f"f{i}.png,{i},{i}\n" for i in range(4)))

    def full(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(shutil, "copyfile", full)
    line = _refused(tmp_path, capsys, ["import", "folder", str(src), "--labels", str(labels), "--out", "o",
                                       "--quiet"], "no space left")
    assert "not a readable image" not in line


def _kitti(raw, name, n=5, ts=None, oxts_bad=()):
    """A minimal KITTI raw drive."""
    from test_importers import _oxts_line

    d = raw / "2011_09_26" / f"2011_09_26_drive_{name}_sync"
    for i in range(n):
        _frame(d / "image_02" / "data" / f"{i:010d}.png", (40, 24), seed=i)
        p = d / "oxts" / "data" / f"{i:010d}.txt"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"\xff\xfe garbage" if i in oxts_bad else (_oxts_line(10.0 + i, 0, 0, 0) + "\n").encode())
    lines = ts or [f"2011-09-26 13:02:{25 + i:02d}.000000000" for i in range(n)]
    (d / "image_02" / "timestamps.txt").write_bytes("\n".join(lines).encode() if isinstance(lines[0], str)
                                                     else b"\n".join(lines))
    return d


@pytest.mark.parametrize("case, words", [("non_utf8", "UTF-8"), ("exponent", "not a timestamp")])
def test_kitti_bad_timestamps(tmp_path, capsys, monkeypatch, case, words):
    monkeypatch.chdir(tmp_path)
    ts = ([b"2011-09-26 13:02:25.000000000", b"2011-09-26 13:02:26.\xe9"] if case == "non_utf8"
          else ["2011-09-26 13:02:25.0", "2011-09-26 13:02:28.12e4"])
    _kitti(tmp_path / "raw", "0001", n=2, ts=ts)
    _refused(tmp_path, capsys, ["import", "kitti", str(tmp_path / "raw"), "--out", "o", "--quiet"], words)


def test_kitti_names_bad_oxts_and_warns_on_two_drives(tmp_path, capsys):
    for name in ("0001", "0002"):
        _kitti(tmp_path / "raw", name, oxts_bad=(2,))
    assert main(["import", "kitti", str(tmp_path / "raw"), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    cap = capsys.readouterr()
    assert "0000000002.txt" in cap.out and "at least 3" in cap.err


def _vkitti(root, bad_line=None, raw=None):
    """A minimal vKITTI 2.x scene with an optional replaced data line."""
    f = root / "Scene01" / "clone" / "extrinsic.txt"
    f.parent.mkdir(parents=True, exist_ok=True)
    lines = ["frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1"]
    for i in range(3):
        lines.append(" ".join([str(i), "0"] + [str(v) for v in [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, -i, 0, 0, 0, 1]]))
    if bad_line:
        lines[2] = bad_line
    f.write_bytes(raw if raw is not None else ("\n".join(lines) + "\n").encode())
    for i in range(3):
        _frame(f.parent / "frames" / "rgb" / "Camera_0" / f"rgb_{i:05d}.jpg", (40, 24), seed=i)


@pytest.mark.parametrize("case, words", [
    ("nan_frame", "NaN"), ("inf_camera", "NaN or infinite"), ("nan_pose", "NaN"), ("non_utf8", "UTF-8"),
    ("frac_frame", "integers")])
def test_vkitti_bad_values(tmp_path, capsys, monkeypatch, case, words):
    monkeypatch.chdir(tmp_path)
    vals = "1 0 0 0 0 1 0 0 0 0 1 -1 0 0 0 1"
    bad = {"nan_frame": f"nan 0 {vals}", "inf_camera": f"1 inf {vals}",
           "nan_pose": "1 0 1 0 0 nan 0 1 0 0 0 0 1 -1 0 0 0 1", "frac_frame": f"1.5 0 {vals}"}.get(case)
    _vkitti(tmp_path / "v", bad, raw=b"frame cameraID \xe9\n" if case == "non_utf8" else None)
    _refused(tmp_path, capsys, ["import", "vkitti", str(tmp_path / "v"), "--out", "o", "--quiet"], words)


def test_import_partial_not_made_by_velnet(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    src, labels = _folder_source(tmp_path, "image,sequence,speed_mps\nf0.png,a,1\n")
    (tmp_path / "o.partial").mkdir()
    (tmp_path / "o.partial" / "mine.txt").write_text("keep")
    rc = main(["import", "folder", str(src), "--labels", str(labels), "--out", "o", "--quiet"])
    assert rc == 2 and "not made by velnet" in capsys.readouterr().err
    assert (tmp_path / "o.partial" / "mine.txt").read_text() == "keep"


# ------------------------------------------------------------------ files and concurrency

def test_written_files_follow_the_umask(tmp_path):
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset

    old = os.umask(0o022)
    try:
        cfg = preset_config("blurred", {"width": 32, "height": 32, "n_sequences": 3, "frames_per_sequence": 1})
        render_dataset(cfg, tmp_path / "d", progress=False)
    finally:
        os.umask(old)
    modes = {p.name: p.stat().st_mode & 0o777 for p in (tmp_path / "d").rglob("*") if p.is_file()}
    assert set(modes.values()) == {0o644}, modes


def test_two_renders_of_one_output_at_once(tmp_path):
    argv = [sys.executable, "-m", "velnet.cli", "render", "blurred", "--out", str(tmp_path / "d"), "--n-sequences",
            "4", "--frames-per-sequence", "3", "--size", "32x32", "--workers", "1"]
    procs = [subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    codes = sorted(p.returncode for p in procs)
    # One writes the dataset; the other waits its turn, then refuses the finished folder in one line.
    assert codes == [0, 2], outs
    err = next(e for p, (o, e) in zip(procs, outs) if p.returncode == 2)
    assert err.strip().splitlines()[-1].startswith("velnet: error:") and "Traceback" not in err
    d = tmp_path / "d"
    manifest = json.loads((d / "manifest.json").read_text())
    on_disk = {p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file()}
    assert on_disk == set(manifest["files"]) | {"manifest.json"} and manifest["n_frames"] == 12
    assert not (tmp_path / "d.partial").exists()


def test_old_pickle_checkpoint_in_a_real_process(tiny_run, tmp_path):
    # pytest captures Python warnings, so torch's UserWarning for old pickles only shows in a real process.
    path = _checkpoint_variants(tiny_run, tmp_path)["protocol4"]
    img = _frame(tmp_path / "img.png", (48, 48))
    p = subprocess.run([sys.executable, "-m", "velnet.cli", "predict", str(img), "--checkpoint", str(path)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    err = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(err) == 1 and err[0].startswith("velnet: error:"), p.stderr
