"""Hostile and careless input across every command, in-process: one line, exit 2, nothing lost or leaked.

Every case asserts: exit status 2, exactly one line on stderr starting `velnet: error:`, no
traceback, no file written anywhere but the lock file beside --out, and no `.partial` left.
"""

import contextlib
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
    from test_importers import oxts_line

    d = raw / "2011_09_26" / f"2011_09_26_drive_{name}_sync"
    for i in range(n):
        _frame(d / "image_02" / "data" / f"{i:010d}.png", (40, 24), seed=i)
        p = d / "oxts" / "data" / f"{i:010d}.txt"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"\xff\xfe garbage" if i in oxts_bad else (oxts_line(10.0 + i, 0, 0, 0) + "\n").encode())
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


# ================================================================== round two: outputs apart from inputs,
# confined paths, validated files, bounded resources. Every case keeps _refused's contract and, where a
# command could overwrite something, checks that its inputs are byte-identical afterwards.

def _digest(*paths) -> dict:
    """path -> bytes of every file under the given files and folders (to show inputs are untouched)."""
    out = {}
    for p in map(Path, paths):
        for f in ([p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file())):
            out[str(f)] = f.read_bytes()
    return out


def _copy_run(tiny_run, tmp_path) -> Path:
    """A private copy of the tiny run's best.pt and last.pt (tests may not alter the session's)."""
    import shutil

    run = tmp_path / "run"
    run.mkdir()
    for name in ("best.pt", "last.pt", "config.json"):
        shutil.copy(tiny_run / name, run / name)
    return run


def _copy_dataset(tiny_dataset, tmp_path, name="ds") -> Path:
    """A private copy of the tiny dataset."""
    import shutil

    return Path(shutil.copytree(tiny_dataset, tmp_path / name))


# ------------------------------------------------------------------ 1. inputs overwritten

@pytest.mark.parametrize("case", ["image", "checkpoint", "derived_name"])
def test_predict_explain_never_overwrites_an_input(tiny_run, tmp_path, capsys, monkeypatch, case):
    monkeypatch.chdir(tmp_path)
    run = _copy_run(tiny_run, tmp_path)
    x, s1, t = _frame(tmp_path / "x.png"), _frame(tmp_path / "s_1.png", seed=1), _frame(tmp_path / "t.png", seed=2)
    argv = {"image": ["predict", str(x), "--checkpoint", str(run / "best.pt"), "--explain", str(x)],
            "checkpoint": ["predict", str(x), "--checkpoint", str(run / "best.pt"), "--explain", str(run / "best.pt")],
            "derived_name": ["predict", str(s1), str(t), "--checkpoint", str(run / "best.pt"),
                             "--explain", str(tmp_path / "s.png")]}[case]
    before = _digest(tmp_path)
    _refused(tmp_path, capsys, argv, "would overwrite")
    assert _digest(tmp_path) == before


@pytest.mark.parametrize("target", ["checkpoint", "labels"])
def test_evaluate_out_never_overwrites_an_input(tiny_run, tiny_dataset, tmp_path, capsys, monkeypatch, target):
    monkeypatch.chdir(tmp_path)
    run, ds = _copy_run(tiny_run, tmp_path), _copy_dataset(tiny_dataset, tmp_path)
    out = run / "best.pt" if target == "checkpoint" else ds / "labels.csv"
    before = _digest(tmp_path)
    _refused(tmp_path, capsys, ["evaluate", "--checkpoint", str(run / "best.pt"), "--data", str(ds), "--out", str(out)],
             "would overwrite")
    assert _digest(tmp_path) == before


def test_import_out_inside_its_source_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    src, labels = _folder_source(tmp_path, "image,sequence,speed_mps\n" + "".join(f"f{i}.png,{i},1\n" for i in range(4)))
    before = _digest(tmp_path)
    _refused(tmp_path, capsys, ["import", "folder", str(src), "--labels", str(labels), "--out", str(src / "o"),
                                "--quiet"], "would overwrite")
    assert _digest(tmp_path) == before


# ------------------------------------------------------------------ 2. runs lost in training

def _train_argv(ds, out, *extra):
    """velnet train on a dataset folder with the tiny settings."""
    from conftest import TINY_TRAIN

    sets = sum([["--set", s] for s in TINY_TRAIN], [])
    return ["train", "--data", str(ds), "--out", str(out), "--quiet", *sets, *extra]


def test_second_train_of_one_run_folder_is_refused(tiny_dataset, tmp_path, capsys, monkeypatch):
    from data_tools.files import output_lock

    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs").mkdir()
    with output_lock(tmp_path / "runs" / "x", wait=False):  # another velnet train holds it
        _refused(tmp_path, capsys, _train_argv(tiny_dataset, tmp_path / "runs" / "x", "--seed", "2"),
                 "being written")


def test_refused_resume_keeps_the_run_config(tiny_run, tiny_dataset, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run = _copy_run(tiny_run, tmp_path)
    argv = _train_argv(tiny_dataset, run, "--resume", "--set", "train.lr=0.5")
    before = _digest(run)
    _refused(tmp_path, capsys, argv, "another config")
    assert _digest(run) == before


def test_resume_from_a_copy_of_best_is_refused(tiny_run, tiny_dataset, tmp_path, capsys, monkeypatch):
    import shutil

    monkeypatch.chdir(tmp_path)
    run = _copy_run(tiny_run, tmp_path)
    shutil.copy(run / "best.pt", run / "last.pt")
    cfg = json.loads((tiny_run / "config.json").read_text())
    argv = ["train", "--resume", "--quiet"] + sum([["--set", f"{sec}.{k}={json.dumps(v)}"] for sec in ("data", "model")
                                                   for k, v in cfg[sec].items()], [])
    argv += sum([["--set", f"train.{k}={json.dumps(v)}"] for k, v in cfg["train"].items()
                 if k not in ("out_dir", "name")], [])
    argv += ["--out", str(run)]
    before = _digest(run)
    _refused(tmp_path, capsys, argv, "resume")
    assert _digest(run) == before


@pytest.mark.parametrize("case", ["image_is_a_folder", "batch_too_big"])
def test_refused_train_leaves_no_run_folder(tiny_dataset, tmp_path, capsys, monkeypatch, case):
    monkeypatch.chdir(tmp_path)
    ds = _copy_dataset(tiny_dataset, tmp_path)
    extra = []
    if case == "image_is_a_folder":
        first = sorted((ds / "images").glob("*.png"))[0]
        first.unlink()
        first.mkdir()
    else:
        extra = ["--batch-size", "65536"]
    (tmp_path / "runs").mkdir()
    _refused(tmp_path, capsys, _train_argv(ds, tmp_path / "runs" / "x", *extra), "")
    assert not (tmp_path / "runs" / "x").exists()


# ------------------------------------------------------------------ 3. datasets stranded or finalised incomplete

_RENDER = ["render", "blurred", "--n-sequences", "3", "--frames-per-sequence", "2", "--size", "16x16", "--quiet"]


def test_render_out_that_is_a_link_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "empty").mkdir()
    (tmp_path / "d").symlink_to(tmp_path / "empty")
    _refused(tmp_path, capsys, _RENDER + ["--out", "d"], "symbolic link")
    assert not any((tmp_path / "empty").iterdir())


@pytest.mark.parametrize("damage", ["image_deleted", "row_truncated"])
def test_resume_redoes_frames_whose_files_are_damaged(tmp_path, capsys, monkeypatch, damage):
    from data_tools.files import atomic_write_json
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset

    monkeypatch.chdir(tmp_path)
    cfg = preset_config("blurred", {"n_sequences": 3, "frames_per_sequence": 2, "width": 16, "height": 16})
    render_dataset(cfg, tmp_path / "ref", progress=False)
    # An interrupted render of the same config: the rows and images of every frame, then one damaged.
    partial = tmp_path / "d.partial"
    import shutil

    from data_tools.dataset import PARTIAL_MARKER
    from data_tools.presets import render_config_dict
    from data_tools.render import render_frame, sequence_context

    (partial / "images").mkdir(parents=True)
    (partial / "rows").mkdir()
    atomic_write_json(partial / PARTIAL_MARKER, {"by": "velnet"})
    atomic_write_json(partial / "config.json", render_config_dict(cfg))
    for s in range(3):
        for f in range(2):
            shutil.copy(tmp_path / "ref" / "images" / f"{s:04d}_{f:04d}.png", partial / "images")
            _, row = render_frame(cfg, sequence_context(cfg, s), f)
            atomic_write_json(partial / "rows" / f"{s:04d}_{f:04d}.json", row)
    if damage == "image_deleted":
        (partial / "images" / "0001_0001.png").unlink()
    else:
        rec = partial / "rows" / "0001_0001.json"
        rec.write_bytes(rec.read_bytes()[:20])
    assert main(_RENDER + ["--out", "d"]) == 0, capsys.readouterr().err
    assert "Traceback" not in capsys.readouterr().err
    assert _digest(tmp_path / "d" / "images") == {k.replace("/ref/", "/d/"): v
                                                  for k, v in _digest(tmp_path / "ref" / "images").items()}
    assert (tmp_path / "d" / "labels.csv").read_bytes() == (tmp_path / "ref" / "labels.csv").read_bytes()


# ------------------------------------------------------------------ 4. reads and writes outside the allowed folders

def test_lock_file_that_is_a_link_is_not_followed(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "victim").write_text("precious")
    (tmp_path / ".d.lock").symlink_to(tmp_path / "victim")
    _refused(tmp_path, capsys, _RENDER + ["--out", "d"], "symbolic link")
    assert (tmp_path / "victim").read_text() == "precious"


@pytest.mark.parametrize("name", ["../elsewhere/x", "ABS"])
def test_report_names_stay_in_runs_dir(tmp_path, capsys, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    other = tmp_path / "elsewhere" / "x"
    (other / "results").mkdir(parents=True)
    (other / "config.json").write_text(json.dumps({"study": {"reports_dir": str(tmp_path / "written_here")}}))
    (tmp_path / "runs").mkdir()
    _refused(tmp_path, capsys, ["report", str(other) if name == "ABS" else name, "--runs-dir", "runs"], "name")
    assert not (tmp_path / "written_here").exists()


@pytest.mark.parametrize("out", ["x/..", ".", "/"])
def test_render_out_names_a_new_folder(tmp_path, capsys, monkeypatch, out):
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, _RENDER + ["--out", out], "--out")
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("image", ["ABS", "../outside.png"])
@pytest.mark.parametrize("command", ["train", "evaluate"])
def test_labels_image_paths_stay_in_the_dataset(tiny_run, tiny_dataset, tmp_path, capsys, monkeypatch, image, command):
    import pandas as pd

    monkeypatch.chdir(tmp_path)
    ds = _copy_dataset(tiny_dataset, tmp_path)
    secret = _frame(tmp_path / "outside.png", (48, 48))
    df = pd.read_csv(ds / "labels.csv")
    df.loc[0, "image"] = str(secret) if image == "ABS" else image
    df.to_csv(ds / "labels.csv", index=False)
    argv = (_train_argv(ds, tmp_path / "runs" / "x") if command == "train" else
            ["evaluate", "--checkpoint", str(tiny_run / "best.pt"), "--data", str(ds), "--split", "all",
             "--out", str(tmp_path / "m.json")])
    (tmp_path / "runs").mkdir()
    _refused(tmp_path, capsys, argv, "not inside")


def test_kitti_drive_linked_from_outside_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    drive = _kitti(tmp_path / "elsewhere", "0001")
    (tmp_path / "raw" / "2011_09_26").mkdir(parents=True)
    (tmp_path / "raw" / "2011_09_26" / drive.name).symlink_to(drive)
    _refused(tmp_path, capsys, ["import", "kitti", str(tmp_path / "raw"), "--out", "o", "--quiet"], "link")


# ------------------------------------------------------------------ 5. unbounded memory or time

def test_checkpoint_with_a_compressed_entry_is_refused_unread(tiny_run, tmp_path, capsys, monkeypatch):
    import zipfile

    monkeypatch.chdir(tmp_path)
    src = tiny_run / "best.pt"
    bomb = tmp_path / "bomb.pt"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(bomb, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename.endswith("/data/0"):
                data = bytes(64 * 1024 * 1024)  # 64 MiB of zeros deflate to ~64 KB
            zout.writestr(info.filename, data, compress_type=zipfile.ZIP_DEFLATED)
    assert bomb.stat().st_size < 2 * src.stat().st_size + 1_000_000
    _refused(tmp_path, capsys, ["predict", str(_frame(tmp_path / "x.png")), "--checkpoint", str(bomb)], "compressed")


def test_render_bounds_a_sequence_length(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, ["render", "blurred", "--out", "d", "--n-sequences", "1", "--frames-per-sequence",
                                "400000", "--size", "8x8"], "frames_per_sequence")


def test_blur_speed_works_on_a_photo_at_a_bounded_size(tmp_path, capsys, monkeypatch):
    import velnet.baselines.ground_blur as gb
    from data_tools.limits import BASELINE_MAX_SIDE_PX

    seen = {}

    def fake(img, camera, search_yaw=False):
        seen["shape"], seen["camera"] = img.shape, camera
        return gb.GroundBlur(None, 0.0, 0.0, 0, "recorded")

    monkeypatch.setattr(gb, "ground_blur_speed", fake)
    photo = tmp_path / "photo.png"
    Image.new("RGB", (4000, 3000), (90, 120, 60)).save(photo)
    main(["blur-speed", str(photo), "--exposure-s", "0.01", "--focal-px", "3000", "--json"])
    assert max(seen["shape"][:2]) == BASELINE_MAX_SIDE_PX
    assert seen["camera"].focal_px == pytest.approx(3000 * BASELINE_MAX_SIDE_PX / 4000)


def test_workers_are_trimmed_to_the_work(tmp_path, monkeypatch):
    import data_tools.render as render
    from data_tools.presets import preset_config

    started = []

    class InProcessPool:
        """Runs the tasks here."""

        def imap_unordered(self, fn, tasks):
            return map(fn, tasks)

    @contextlib.contextmanager
    def recording_pool(n, initializer=None):
        """Records the pool size asked for."""
        started.append(n)
        yield InProcessPool()

    monkeypatch.setattr(render, "spawn_pool", recording_pool)
    cfg = preset_config("blurred", {"n_sequences": 2, "frames_per_sequence": 1, "width": 16, "height": 16})
    render.render_dataset(cfg, tmp_path / "d", workers=24, progress=False)  # 2 frames, 2 tasks
    assert started and max(started) <= min(2, os.cpu_count() or 1)


def test_study_with_a_bad_dataset_path_fails_before_any_work(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, ["run", str(ROOT / "experiments" / "quickstart.toml"), "--quiet",
                                "--set", 'study.datasets=["blurred=/nonexistent/ds"]',
                                "--set", f'study.runs_dir="{tmp_path / "runs"}"',
                                "--set", f'study.data_dir="{tmp_path / "data"}"'], "not a velnet dataset")


# ------------------------------------------------------------------ 6. tracebacks

def _with_calibration(tiny_run, tmp_path, change) -> Path:
    """A copy of best.pt whose calibration dict was changed by change(cal)."""
    ckpt = torch.load(tiny_run / "best.pt", weights_only=True)
    change(ckpt["calibration"])
    path = tmp_path / "changed.pt"
    torch.save(ckpt, path)
    return path


_CALIBRATION_DAMAGE = {
    "missing_ood": lambda c: c.pop("ood"),
    "missing_sigma_floor": lambda c: c.pop("sigma_floor_mps"),
    "camera_list": lambda c: c.update(camera=[1, 2]),
    "residuals_list": lambda c: c.update(abs_residuals_mps=[0.1, 0.2]),
    "threshold_str": lambda c: c["ood"].update(threshold="high"),
    "focal_str": lambda c: c["camera"].update(focal_px="wide"),
    "components_misshaped": lambda c: c["ood"].update(components=c["ood"]["components"][:, :3]),
    "negative_residuals": lambda c: c.update(abs_residuals_mps=-c["abs_residuals_mps"].flip(0)),
    "unsorted_residuals": lambda c: c.update(abs_residuals_mps=c["abs_residuals_mps"].flip(0) + 1),
}


@pytest.mark.parametrize("damage", sorted(_CALIBRATION_DAMAGE))
def test_checkpoint_calibration_is_validated(tiny_run, tmp_path, capsys, monkeypatch, damage):
    monkeypatch.chdir(tmp_path)
    path = _with_calibration(tiny_run, tmp_path, _CALIBRATION_DAMAGE[damage])
    img = _frame(tmp_path / "x.png")
    _refused(tmp_path, capsys, ["predict", str(img), "--checkpoint", str(path)], "calibration")


@pytest.mark.parametrize("content, words", [(b"", "empty"), (b"image,sequence,split\n\xff\xfe,1,train\n", "UTF-8"),
                                            (b'image,sequence,split\n"images/a.png,1,train\n', "CSV")])
def test_labels_csv_is_read_with_a_clear_error(tiny_run, tmp_path, capsys, monkeypatch, content, words):
    monkeypatch.chdir(tmp_path)
    ds = tmp_path / "ds"
    ds.mkdir()
    (ds / "labels.csv").write_bytes(content)
    _refused(tmp_path, capsys, ["evaluate", "--checkpoint", str(tiny_run / "best.pt"), "--data", str(ds),
                                "--out", str(tmp_path / "m.json")], words)


@pytest.mark.parametrize("flag", ["--focal-px", "--camera-height-m"])
def test_flow_speed_refuses_degenerate_cameras(tmp_path, capsys, monkeypatch, flag):
    monkeypatch.chdir(tmp_path)
    a, b = _frame(tmp_path / "a.png"), _frame(tmp_path / "b.png", seed=1)
    _refused(tmp_path, capsys, ["flow-speed", str(a), str(b), flag, "1e-300"], flag.strip("-").replace("-", "_")[:6])


def test_report_with_null_meta(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    root = tmp_path / "runs" / "s"
    (root / "results").mkdir(parents=True)
    (root / "config.json").write_text(json.dumps({"study": {"reports_dir": str(tmp_path / "rep")}}))
    (root / "results" / "exp1.json").write_text(json.dumps({"meta": None}))
    _refused(tmp_path, capsys, ["report", "s", "--runs-dir", "runs"], "meta")


def test_interrupted_render_with_workers_prints_one_line(tmp_path):
    import signal
    import time

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    # A test run launched in the background of a non-interactive shell inherits SIGINT ignored (POSIX), and
    # so would the render: give it the default disposition a terminal's foreground job has.
    p = subprocess.Popen([sys.executable, "-m", "velnet.cli", "render", "blurred", "--out", str(tmp_path / "d"),
                          "--n-sequences", "80", "--frames-per-sequence", "20", "--size", "64x64", "--workers", "2",
                          "--quiet"], stderr=subprocess.PIPE, text=True, env=env, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 60
    while time.time() < deadline and not list((tmp_path / "d.partial" / "rows").glob("*.json")):
        time.sleep(0.2)
    # 1,600 frames: tens of seconds at the numba kernels' speed, so the interrupt lands mid-render
    os.killpg(p.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group, workers included
    err = p.communicate(timeout=60)[1]
    assert p.returncode == 130, err
    assert err.strip().splitlines() == ["velnet: interrupted"], err


# ------------------------------------------------------------------ 7. silent garbage

def test_checkpoint_with_nan_weights_is_refused(tiny_run, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ckpt = torch.load(tiny_run / "best.pt", weights_only=True)
    key = next(k for k, v in ckpt["model"].items() if v.is_floating_point() and v.ndim > 1)
    ckpt["model"][key] = torch.full_like(ckpt["model"][key], float("nan"))
    torch.save(ckpt, tmp_path / "nan.pt")
    _refused(tmp_path, capsys, ["predict", str(_frame(tmp_path / "x.png")), "--checkpoint", str(tmp_path / "nan.pt")],
             "not finite")


@pytest.mark.parametrize("case, words", [
    ("not_orthonormal", "orthonormal"), ("bottom_row", "bottom row"), ("jump", "m/s")])
def test_vkitti_poses_must_be_rigid_and_plausible(tmp_path, capsys, monkeypatch, case, words):
    monkeypatch.chdir(tmp_path)
    bad = {"not_orthonormal": "1 0 2 0 0 0 0 1 0 0 0 0 1 -1 0 0 0 1",
           "bottom_row": "1 0 1 0 0 0 0 1 0 0 0 0 1 -1 1 2 3 4",
           "jump": "1 0 1 0 0 0 0 1 0 0 0 0 1 -1e7 0 0 0 1"}[case]
    _vkitti(tmp_path / "v", bad)
    _refused(tmp_path, capsys, ["import", "vkitti", str(tmp_path / "v"), "--out", "o", "--quiet"], words)


def test_folder_import_bounds_speed_and_pixels(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    src, labels = _folder_source(tmp_path, "image,sequence,speed_mps\nf0.png,a,1\nf1.png,a,1e300\n")
    _refused(tmp_path, capsys, ["import", "folder", str(src), "--labels", str(labels), "--out", "o", "--quiet"],
             "speed")
    Image.new("L", (7000, 6500)).save(src / "f2.png")  # 45.5 Mpx
    (tmp_path / "big.csv").write_text("image,sequence,speed_mps\nf0.png,a,1\nf2.png,a,2\n")
    _refused(tmp_path, capsys, ["import", "folder", str(src), "--labels", str(tmp_path / "big.csv"), "--out", "o",
                                "--quiet"], "too large")


def _strict_json(text: str):
    """json.loads that refuses NaN and Infinity, as every non-Python parser does."""
    def bad(name):
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=bad)


def test_json_outputs_are_strict_when_r2_is_undefined(tiny_run, tiny_dataset, tmp_path, capsys, monkeypatch):
    import pandas as pd

    monkeypatch.chdir(tmp_path)
    ds = _copy_dataset(tiny_dataset, tmp_path)
    df = pd.read_csv(ds / "labels.csv")
    df["speed_mps"] = 5.0  # every speed equal: R² is undefined
    df.to_csv(ds / "labels.csv", index=False)
    assert main(["evaluate", "--checkpoint", str(tiny_run / "best.pt"), "--data", str(ds), "--split", "all",
                 "--out", str(tmp_path / "m.json")]) == 0
    printed = _strict_json(capsys.readouterr().out)
    written = _strict_json((tmp_path / "m.json").read_text())
    assert printed["r2"] is None and written["r2"] is None and written["r2_undefined"]


# ------------------------------------------------------------------ 8. unclear messages and noise

def test_kitti_whose_oxts_all_fail_says_why(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _kitti(tmp_path / "raw", "0001", n=3, oxts_bad=(0, 1, 2))
    _refused(tmp_path, capsys, ["import", "kitti", str(tmp_path / "raw"), "--out", "o", "--quiet"], "oxts")


def test_predict_with_last_pt_points_to_best_pt(tiny_run, tmp_path, capsys):
    assert main(["predict", str(_frame(tmp_path / "x.png")), "--checkpoint", str(tiny_run / "last.pt")]) == 0
    err = capsys.readouterr().err
    assert "best.pt" in err and "older velnet" not in err


def test_a_newline_in_a_file_name_keeps_the_error_on_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a\nb.png").write_bytes(b"not an image")
    _refused(tmp_path, capsys, ["estimate-blur", str(tmp_path / "a\nb.png")], "readable")


def test_flow_speed_refuses_an_absurd_interval(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    a, b = _frame(tmp_path / "a.png"), _frame(tmp_path / "b.png", seed=1)
    _refused(tmp_path, capsys, ["flow-speed", str(a), str(b), "--dt", "1e308"], "--dt")


def _tiff_with_a_bad_tag(path: Path) -> Path:
    """A valid TIFF whose ImageDescription claims 10 MB of data: PIL warns 'Tag data larger than file'."""
    import io
    import struct

    buf = io.BytesIO()
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)).save(
        buf, format="TIFF", description="a description long enough to live outside the IFD")
    data = bytearray(buf.getvalue())
    ifd = struct.unpack_from("<I", data, 4)[0]
    for k in range(struct.unpack_from("<H", data, ifd)[0]):
        entry = ifd + 2 + 12 * k
        if struct.unpack_from("<H", data, entry)[0] == 270:
            struct.pack_into("<I", data, entry + 4, 10_000_000)
    path.write_bytes(bytes(data))
    return path


def test_library_warnings_do_not_reach_stderr(tiny_run, tmp_path, capsys, monkeypatch):
    import warnings

    import velnet.baselines.blur as blur

    tif = _tiff_with_a_bad_tag(tmp_path / "bad_tag.tif")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for argv in (["estimate-blur", str(tif)], ["predict", str(tif), "--checkpoint", str(tiny_run / "best.pt")]):
        r = subprocess.run([sys.executable, "-m", "velnet.cli", *argv], capture_output=True, text=True, env=env)
        assert r.returncode == 0 and "Tag data" not in r.stderr and "Warning" not in r.stderr, r.stderr
    original = blur.estimate_linear_blur

    def with_a_divide_by_zero(img):
        np.log(np.zeros(3))  # numpy warns 'divide by zero' unless told not to
        return original(img)

    monkeypatch.setattr(blur, "estimate_linear_blur", with_a_divide_by_zero)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        assert main(["estimate-blur", str(tif)]) == 0
    assert not [w for w in seen if issubclass(w.category, RuntimeWarning)], [str(w.message) for w in seen]


def test_formula_cells_are_neutralised_in_csv(tmp_path, capsys, monkeypatch):
    import pandas as pd

    from data_tools.files import csv_cell

    assert csv_cell("=HYPERLINK(\"x\")") == "'=HYPERLINK(\"x\")" and csv_cell("-1.5") == "-1.5"
    assert csv_cell("@SUM(A1)") == "'@SUM(A1)" and csv_cell("road") == "road" and csv_cell(3.0) == 3.0
    monkeypatch.chdir(tmp_path)
    src, labels = _folder_source(tmp_path, "image,sequence,speed_mps,scene_class\n"
                                 + "".join(f'f{i}.png,{i},1,"=HYPERLINK(""http://x"")"\n' for i in range(4)))
    assert main(["import", "folder", str(src), "--labels", str(labels), "--out", "o", "--quiet"]) == 0
    cells = pd.read_csv(tmp_path / "o" / "labels.csv").scene_class
    assert all(c == "'=HYPERLINK(\"http://x\")" for c in cells)


# ================================================================== round three: one gate per rule, every sibling

def _clip(path, frames, fps=10, rotation=None):
    """A short H.264 clip of uint8 RGB frames, optionally with a display matrix turning it by `rotation` degrees."""
    import av

    h, w = frames[0].shape[:2]
    with av.open(str(path), "w") as out:
        st = out.add_stream("libx264", rate=fps)
        st.width, st.height, st.pix_fmt = w, h, "yuv420p"
        if rotation is not None:
            st.set_display_rotation(rotation)
        for img in frames:
            out.mux(st.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")))
        out.mux(st.encode(None))
    return path


def _noise(w, h, n=3, seed=0):
    """n random RGB frames of w x h."""
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for _ in range(n)]


# 1. every decoded frame through the image rules
@pytest.mark.parametrize("size", [(4, 4), (1000, 2)])
def test_clips_of_tiny_frames_are_refused(tiny_run, tmp_path, capsys, monkeypatch, size):
    monkeypatch.chdir(tmp_path)
    clip = _clip(tmp_path / "tiny.mp4", _noise(*size))
    _refused(tmp_path, capsys, ["predict", str(clip), "--checkpoint", str(tiny_run / "best.pt"), "--quiet"],
             "too small")


def test_an_oversized_picture_named_as_a_video_is_refused_before_decoding(tiny_run, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Image.new("RGB", (8000, 6000), (90, 90, 90)).save(tmp_path / "huge.png")
    os.replace(tmp_path / "huge.png", tmp_path / "huge.mp4")
    _refused(tmp_path, capsys, ["predict", "huge.mp4", "--checkpoint", str(tiny_run / "best.pt"), "--quiet"],
             "too large")


def test_a_display_matrix_turns_the_frames_as_a_player_does(tmp_path):
    from velnet.footage import video_frames

    img = np.zeros((48, 64, 3), np.uint8)
    img[:16, :16] = 255  # a white block at the coded frame's top left
    frames = list(video_frames(_clip(tmp_path / "turned.mp4", [img] * 2, rotation=90)))
    # 90 degrees counterclockwise: portrait, the block now at the bottom left
    assert frames[0].error is None and frames[0].image.shape == (64, 48, 3)
    assert frames[0].image[-8:, :8].mean() > 0.8 and frames[0].image[:8, :8].mean() < 0.2
    odd = list(video_frames(_clip(tmp_path / "odd.mp4", [img] * 2, rotation=45)))
    assert all(f.image is None and "45 degrees" in f.error for f in odd)


# 2. CSV cells sanitised by value, whatever the column's dtype
def test_formula_cells_are_neutralised_in_string_dtype_columns(tiny_run, tmp_path, capsys, monkeypatch):
    import pandas as pd

    from data_tools.files import csv_text

    df = pd.DataFrame({"source": pd.array(["=HYPERLINK(\"x\").mp4", "+1+2.png", "plain.png"], dtype="string"),
                       "speed_mps": [1.0, 2.0, 3.0]})
    import io

    back = pd.read_csv(io.StringIO(csv_text(df)), keep_default_na=False)
    assert list(back.source) == ["'=HYPERLINK(\"x\").mp4", "'+1+2.png", "plain.png"]
    monkeypatch.chdir(tmp_path)
    clip = _clip(tmp_path / "=HYPERLINK(\"x\").mp4", _noise(64, 48, 2))
    assert main(["predict", str(clip), "--checkpoint", str(tiny_run / "best.pt"), "--out", "t.csv", "--no-vo",
                 "--quiet"]) == 0
    capsys.readouterr()
    assert all(s.startswith("'=HYPERLINK") for s in pd.read_csv(tmp_path / "t.csv").source)


# 3, 4. outputs: absent or a regular file, and apart from each other
@pytest.mark.parametrize("kind", ["fifo", "link_to_dev_null"])
@pytest.mark.parametrize("command", ["explain", "evaluate", "track"])
def test_an_output_that_is_not_a_regular_file_is_refused(tiny_run, tiny_dataset, tmp_path, capsys, monkeypatch, kind,
                                                        command):
    monkeypatch.chdir(tmp_path)
    target = tmp_path / "out"
    os.mkfifo(target) if kind == "fifo" else target.symlink_to("/dev/null")
    img = _frame(tmp_path / "x.png")
    ckpt = str(tiny_run / "best.pt")
    argv = {"explain": ["predict", str(img), "--checkpoint", ckpt, "--explain", str(target)],
            "evaluate": ["evaluate", "--checkpoint", ckpt, "--data", str(tiny_dataset), "--out", str(target)],
            "track": ["predict", str(tiny_dataset / "images"), "--checkpoint", ckpt, "--out", str(target),
                      "--quiet"]}[command]
    _refused(tmp_path, capsys, argv, "not a regular file")
    assert (target.is_fifo() if kind == "fifo" else target.is_symlink()) and Path("/dev/null").is_char_device()


def test_two_outputs_of_one_command_must_differ(tiny_run, tiny_dataset, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, ["predict", str(tiny_dataset / "images"), "--checkpoint", str(tiny_run / "best.pt"),
                                "--out", "t.csv", "--plot", "t.csv", "--quiet"], "same file")


def test_the_atomic_writer_never_replaces_a_device_or_fifo(tmp_path):
    from data_tools.config import ConfigError
    from data_tools.files import atomic_write_text

    os.mkfifo(tmp_path / "pipe")
    (tmp_path / "null").symlink_to("/dev/null")
    for name in ("pipe", "null"):
        with pytest.raises(ConfigError, match="not a regular file"):
            atomic_write_text(tmp_path / name, "x")
    assert (tmp_path / "pipe").is_fifo() and (tmp_path / "null").is_symlink()


# 5. one input reader: regular files only, a size cap, a nesting cap
def _study_root(tmp_path, config=None, result=None):
    """runs/s with a config.json and an exp1 result as given (bytes), or valid small ones."""
    root = tmp_path / "runs" / "s"
    (root / "results").mkdir(parents=True)
    if config is not False:
        (root / "config.json").write_bytes(config or json.dumps({"study": {"reports_dir": "rep"}}).encode())
    (root / "results" / "exp1.json").write_bytes(result or json.dumps({"meta": None}).encode())
    return root


@pytest.mark.parametrize("case, words", [("deep_results", "too deep"), ("deep_config", "too deep"),
                                         ("fifo_config", "not a regular file"),
                                         ("dev_zero_config", "not a regular file")])
def test_report_reads_bounded_regular_files(tmp_path, capsys, monkeypatch, case, words):
    monkeypatch.chdir(tmp_path)
    deep = b"[" * 100_000 + b"]" * 100_000
    if case == "deep_results":
        _study_root(tmp_path, result=deep)
    elif case == "deep_config":
        _study_root(tmp_path, config=deep)
    elif case == "fifo_config":
        os.mkfifo(_study_root(tmp_path, config=False) / "config.json")
    else:
        (_study_root(tmp_path, config=False) / "config.json").symlink_to("/dev/zero")
    _refused(tmp_path, capsys, ["report", "s", "--runs-dir", "runs"], words)


def test_the_input_reader_refuses_what_is_not_a_bounded_regular_file(tmp_path):
    from data_tools.config import ConfigError
    from data_tools.files import read_json

    os.mkfifo(tmp_path / "pipe.json")
    (tmp_path / "zero.json").symlink_to("/dev/zero")
    (tmp_path / "big.json").write_bytes(b" " * 2048)
    (tmp_path / "deep.json").write_bytes(b"{\"a\":" * 50_000 + b"1" + b"}" * 50_000)
    for name, words, cap in (("pipe.json", "not a regular file", None), ("zero.json", "not a regular file", None),
                             (".", "not a regular file", None), ("big.json", "over the 1024-byte bound", 1024),
                             ("deep.json", "too deep", None), ("none.json", "not found", None)):
        with pytest.raises(ConfigError, match=words):
            read_json(tmp_path / name, max_bytes=cap)


def test_a_config_file_that_is_a_fifo_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    os.mkfifo(tmp_path / "c.toml")
    _refused(tmp_path, capsys, ["train", "c.toml"], "not a regular file")
    _refused(tmp_path, capsys, ["run", "c.toml"], "not a regular file")


def test_kitti_oxts_that_are_fifos_do_not_hang_the_import(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    d = _kitti(tmp_path / "raw", "0001", n=3)
    for p in (d / "oxts" / "data").glob("*.txt"):
        p.unlink()
        os.mkfifo(p)
    _refused(tmp_path, capsys, ["import", "kitti", str(tmp_path / "raw"), "--out", "o", "--quiet"], "oxts")


def test_labels_csv_that_is_a_fifo_is_refused(tiny_run, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d").mkdir()
    os.mkfifo(tmp_path / "d" / "labels.csv")
    _refused(tmp_path, capsys, ["evaluate", "--checkpoint", str(tiny_run / "best.pt"), "--data", "d", "--out",
                                "m.json"], "not a regular file")


# 6. no negative speed; no extrapolated exposure
def test_an_exposure_far_outside_training_is_refused(exposure_run, tiny_dataset, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ckpt = str(exposure_run / "best.pt")
    img = _frame(tmp_path / "x.png", (48, 48))
    _refused(tmp_path, capsys, ["predict", str(img), "--checkpoint", ckpt, "--exposure-s", "1e9"], "extrapolation")
    _refused(tmp_path, capsys, ["predict", str(tiny_dataset / "images"), "--checkpoint", ckpt, "--exposure-s", "5",
                                "--out", "t.csv", "--quiet"], "extrapolation")


def test_speeds_are_never_negative(tiny_run, tmp_path, monkeypatch):
    import velnet.inference
    from velnet.predict import load_predictor, qualify

    model, cfg, cal, _ = load_predictor(tiny_run / "best.pt")
    real = velnet.inference.one_pass

    def negative(*a, **k):
        """The real pass, its speeds replaced by a negative one and a positive one."""
        _, feats, trunk = real(*a, **k)
        return np.array([-52.0, 3.0]), feats, trunk

    monkeypatch.setattr(velnet.inference, "one_pass", negative)
    q = qualify(model, cal, torch.zeros((2, 3, 48, 48), dtype=torch.uint8), 0.9, "absolute")
    assert q.speed_mps.tolist() == [0.0, 3.0] and (q.lo_mps >= 0).all()


# 7. checkpoints: weights of the model's own dtypes, calibration ranges ordered
def test_an_integer_weight_is_refused(tiny_run, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ckpt = torch.load(tiny_run / "best.pt", weights_only=True)
    k = next(k for k, v in ckpt["model"].items() if v.is_floating_point() and v.ndim == 4)
    ckpt["model"][k] = (ckpt["model"][k] * 100).to(torch.int64)
    torch.save(ckpt, tmp_path / "int.pt")
    _refused(tmp_path, capsys, ["predict", str(_frame(tmp_path / "x.png")), "--checkpoint", "int.pt"], "int64")


def test_a_calibration_with_its_exposure_range_reversed_is_refused(tiny_run, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = _with_calibration(tiny_run, tmp_path, lambda c: c["camera"].update(exposure_min_s=0.03, exposure_max_s=0.01))
    _refused(tmp_path, capsys, ["predict", str(_frame(tmp_path / "x.png")), "--checkpoint", str(path)],
             "exposure_min_s")


# 8. edges refused elsewhere are refused here too
def test_evaluate_refuses_a_dataset_whose_targets_are_empty(tiny_dataset, tmp_path, capsys, monkeypatch):
    import shutil

    import pandas as pd
    from conftest import TINY_TRAIN

    monkeypatch.chdir(tmp_path)
    targets = '["vx_mps", "vz_mps", "wy_dps"]'
    assert main(["train", "--data", str(tiny_dataset), "--out", str(tmp_path / "multi"), "--quiet",
                 *sum([["--set", s] for s in [*TINY_TRAIN, "train.epochs=1", f"data.target={targets}"]], [])]) == 0
    capsys.readouterr()
    shutil.copytree(tiny_dataset, tmp_path / "blank")
    df = pd.read_csv(tmp_path / "blank" / "labels.csv")
    df[["vx_mps", "vz_mps", "wy_dps"]] = np.nan
    df.to_csv(tmp_path / "blank" / "labels.csv", index=False)
    _refused(tmp_path, capsys, ["evaluate", "--checkpoint", str(tmp_path / "multi" / "best.pt"), "--data", "blank",
                                "--out", "m.json"], "vx_mps")


def test_folder_import_refuses_an_image_every_other_command_refuses(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    src, labels = _folder_source(tmp_path, "image,sequence,speed_mps\n" + "".join(f"f{i}.png,{i},1\n" for i in range(4)))
    _frame(src / "f2.png", (400, 1))
    _refused(tmp_path, capsys, ["import", "folder", str(src), "--labels", str(labels), "--out", "o", "--quiet"],
             "too small")


# 9. a study's model configs are validated; keys a study sets itself are refused
@pytest.mark.parametrize("sets, words", [(["study.width=16"], "study.width"),
                                         (['data.target=["vx_mps", "vz_mps"]'], "data.target"),
                                         (['data.path="elsewhere"'], "data.path")])
def test_study_configs_are_validated(tmp_path, capsys, monkeypatch, sets, words):
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, ["run", str(ROOT / "experiments" / "quickstart.toml"),
                                *sum([["--set", s] for s in sets], [])], words)


# 10. every --json error path prints its one error line
def test_json_error_paths_print_their_line(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    flat = tmp_path / "flat.png"
    Image.new("RGB", (64, 64), (90, 90, 90)).save(flat)
    for argv in (["blur-speed", str(flat), "--exposure-s", "0.02", "--json"],
                 ["flow-speed", str(flat), str(flat), "--json"]):
        rc = main(argv)
        cap = capsys.readouterr()
        err = cap.err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and err[0].startswith("velnet: error:") and "cannot" in err[0], cap.err
        assert json.loads(cap.out)["speed_mps"] is None  # the record still says why, on stdout


# ================================================================== round four: the bound, motion-field models,
# the six-axis track, motion label files, non-speed targets and reports

@pytest.fixture(scope="module")
def bound_source(tmp_path_factory):
    """A rendered 3-sequence x 2-frame dataset at 32 px (the bound re-renders it from its manifest)."""
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset

    root = tmp_path_factory.mktemp("bound_src") / "d"
    render_dataset(preset_config("blurred", {"width": 32, "height": 32, "n_sequences": 3, "frames_per_sequence": 2,
                                             "split_fractions": (0.0, 0.0, 1.0)}), root, progress=False)
    return root


def _copied(src: Path, dst: Path) -> Path:
    """A copy of a dataset folder to mutate."""
    import shutil

    shutil.copytree(src, dst)
    return dst


def _edit_labels(root: Path, column: str, row: int, value) -> None:
    """labels.csv of root with one cell replaced (or the column dropped where value is None)."""
    import pandas as pd

    df = pd.read_csv(root / "labels.csv", dtype=str, keep_default_na=False)
    if value is None:
        df = df.drop(columns=[column])
    else:
        df.loc[row, column] = str(value)
    df.to_csv(root / "labels.csv", index=False)


# 1. velnet bound checks label rows against the manifest, and the manifest's config as a config
@pytest.mark.parametrize("column, value, words", [
    ("speed_mps", None, "speed_mps"), ("frame", None, "frame"), ("speed_mps", "fast", "speed_mps"),
    ("sequence", "s1", "sequence"), ("frame", "nan", "frame"), ("sequence", "-1", "sequence"),
    ("speed_mps", "-5", "speed_mps"), ("speed_mps", "1e300", "speed_mps"), ("sequence", "99", "sequence"),
    ("frame", "7", "frame"),
])
def test_bound_checks_label_rows_against_the_manifest(bound_source, tmp_path, capsys, column, value, words):
    root = _copied(bound_source, tmp_path / "d")
    _edit_labels(root, column, 1, value)
    before = (root / "labels.csv").read_bytes()
    _refused(tmp_path, capsys, ["bound", str(root), "--out", str(tmp_path / "b.csv"), "--quiet"], words)
    assert (root / "labels.csv").read_bytes() == before


def test_bound_refuses_a_manifest_whose_config_is_not_a_table(bound_source, tmp_path, capsys):
    root = _copied(bound_source, tmp_path / "d")
    m = json.loads((root / "manifest.json").read_text())
    (root / "manifest.json").write_text(json.dumps({**m, "config": [1, 2]}))
    _refused(tmp_path, capsys, ["bound", str(root), "--out", str(tmp_path / "b.csv")], "config")


# 2. bound's own options are checked as render's are
@pytest.mark.parametrize("opts, words", [(["--oracle-ml", "--draws", "0"], "--draws"),
                                         (["--oracle-ml", "--draws", "1000000000"], "--draws"),
                                         (["--workers", "0"], "--workers"), (["--workers", "-1"], "--workers")])
def test_bound_checks_its_options(bound_source, tmp_path, capsys, opts, words):
    _refused(tmp_path, capsys, ["bound", str(bound_source), "--out", str(tmp_path / "b.csv"), *opts], words)


@pytest.fixture(scope="module")
def mf_runs(tmp_path_factory):
    """Two one-epoch motion-field models on a global-shutter hand-held set at 32 px: sign-invariant and signed."""
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset
    from velnet.config import EGO_TARGETS, load_config
    from velnet.train import train

    root = tmp_path_factory.mktemp("mf")
    data = root / "hh"
    render_dataset(preset_config("handheld", {"width": 32, "height": 32, "n_sequences": 6, "frames_per_sequence": 2,
                                              "motion_labels": True, "seed": 4, "readout_s": 0.0}), data,
                   progress=False)
    targets = "[" + ", ".join(f'"{t}"' for t in EGO_TARGETS) + "]"
    runs = {}
    for name, inv in (("lines", "true"), ("signed", "false")):
        cfg = load_config(None, ["train.epochs=1", "train.batch_size=4", "model.width=0.125", "data.image_width=32",
                                 "data.image_height=32", "train.precision=fp32", "train.channels_last=false",
                                 "train.threads=1", 'model.head="motion_field"', f"model.sign_invariant={inv}",
                                 f"data.target={targets}", f'data.path="{data}"', f'train.out_dir="{root}"',
                                 f'train.name="{name}"'])
        train(cfg, progress=False)
        runs[name] = root / name / "best.pt"
    return data, runs


# 3. the six-axis track checks --exposure-s as predict does for one image
@pytest.mark.parametrize("exposure", ["1e9", "5"])
def test_the_ego_track_checks_the_exposure(mf_runs, tmp_path, capsys, exposure):
    data, runs = mf_runs
    _refused(tmp_path, capsys, ["predict", str(data / "images"), "--checkpoint", str(runs["lines"]), "--exposure-s",
                                exposure, "--out", str(tmp_path / "t.csv"), "--quiet"], "--exposure-s")


# 4. a motion-field checkpoint's camera is range-checked when it is loaded
@pytest.mark.parametrize("key, value, words", [("focal_px", -38.0, "focal_px"), ("readout_s", 1e6, "readout_s"),
                                               ("input_wh", [0.0, 0.0], "input_wh"),
                                               ("doubled_angle", 7, "doubled_angle"),
                                               ("doubled_angle", 0, "sign_invariant")])
def test_a_motion_field_checkpoints_camera_is_checked(mf_runs, tmp_path, capsys, key, value, words):
    data, runs = mf_runs
    ckpt = torch.load(runs["lines"], weights_only=True)
    old = ckpt["model"][key]
    ckpt["model"][key] = torch.tensor(value, dtype=old.dtype).reshape(old.shape)
    bad = tmp_path / "bad.pt"
    torch.save(ckpt, bad)
    img = sorted((data / "images").glob("*.png"))[0]
    _refused(tmp_path, capsys, ["predict", str(img), "--checkpoint", str(bad), "--exposure-s", "0.02"], words)


# 5 and 6. the sign: no "rolling" through a global shutter; no sign read where nothing moved between the frames
def test_the_ego_tracks_sign_is_read_only_where_the_frames_hold_it(mf_runs, tmp_path):
    import pandas as pd

    data, runs = mf_runs
    assert main(["predict", str(data / "images"), "--checkpoint", str(runs["signed"]), "--exposure-s", "0.02",
                 "--out", str(tmp_path / "signed.csv"), "--quiet"]) == 0
    assert "rolling" not in set(pd.read_csv(tmp_path / "signed.csv").sign)  # a global shutter's frames
    clip = tmp_path / "still"
    clip.mkdir()
    frame = sorted((data / "images").glob("*.png"))[0].read_bytes()
    for k in range(4):
        (clip / f"f{k}.png").write_bytes(frame)  # one frame repeated: nothing moves between them
    for name in ("lines", "signed"):
        assert main(["predict", str(clip), "--checkpoint", str(runs[name]), "--exposure-s", "0.02",
                     "--out", str(tmp_path / f"{name}.csv"), "--quiet"]) == 0
        assert set(pd.read_csv(tmp_path / f"{name}.csv").sign) == {"unresolved"}


# 7. motion label files are read bounded, their header checked against their image before their data
def _label_case(root: Path, case: str) -> None:
    """One of the dataset's motion label files made hostile."""
    from data_tools.motion_labels import MOTION_DIR

    first = sorted((root / MOTION_DIR).glob("*.npy"))[0]
    first.unlink()
    if case == "fifo":
        os.mkfifo(first)
    elif case == "huge":  # a header that claims 3 x 100000 x 100000 float16
        header = np.lib.format.header_data_from_array_1_0(np.zeros((3, 2, 2), np.float16))
        header["shape"] = (3, 100000, 100000)
        with open(first, "wb") as f:
            np.lib.format.write_array_header_1_0(f, header)
            f.write(b"\0" * 24)
    elif case == "small":  # labels of another size than their image
        np.save(first, np.zeros((3, 8, 8), np.float16))
    elif case == "nan":
        np.save(first, np.full((3, 32, 32), np.nan, np.float16))


@pytest.mark.parametrize("case, words", [("fifo", "not a regular file"), ("huge", "100000x100000 px"), ("small", "8x8 px"),
                                         ("nan", "NaN")])
def test_training_reads_motion_labels_bounded_and_checked(mf_runs, tmp_path, capsys, case, words):
    import signal

    data, _ = mf_runs
    root = _copied(data, tmp_path / "hh")
    _label_case(root, case)
    targets = "[" + ", ".join(f'"{t}"' for t in ("vx_mps", "vy_mps", "vz_mps", "wx_dps", "wy_dps", "wz_dps")) + "]"
    signal.alarm(120)  # a FIFO read would block: fail the test, not hang the suite
    try:
        _refused(tmp_path, capsys, ["train", "--data", str(root), "--out", str(tmp_path / "run"), "--set",
                                    'model.head="motion_field"', "--set", f"data.target={targets}", "--set",
                                    "model.width=0.125", "--set", "data.image_width=32", "--set",
                                    "data.image_height=32", "--set", "train.epochs=1", "--set", "train.batch_size=4",
                                    "--quiet"],
                 words)
    finally:
        signal.alarm(0)


# 8. a target's metrics and predictions are named by the target, in train as in evaluate
def test_train_names_a_targets_metrics_by_the_target(tiny_dataset, tmp_path):
    import pandas as pd
    from conftest import TINY_TRAIN

    from velnet.config import load_config
    from velnet.train import train

    cfg = load_config(None, [*TINY_TRAIN, "train.epochs=1", f'data.path="{tiny_dataset}"',
                             'data.target="median_depth_m"', f'train.out_dir="{tmp_path}"', 'train.name="depth"'])
    summary = train(cfg, progress=False)
    assert "mae_m" in summary and "mae_mps" not in summary and summary["unit"] == "m"
    assert "mae_m" in summary["baseline_mean"] and "best_val_mae_m" in summary
    assert list(pd.read_csv(tmp_path / "depth" / "predictions.csv").columns)[-2:] == ["median_depth_m",
                                                                                     "pred_median_depth_m"]
    assert {"val_mae_m", "val_rmse_m"} <= set(pd.read_csv(tmp_path / "depth" / "metrics.csv").columns)


# 9. a study refuses a key that one of its models would silently replace
def test_a_study_refuses_a_key_its_models_set_otherwise(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, ["run", str(ROOT / "experiments" / "exp10_motion_field.toml"), "--set",
                                'model.head="regression"'], "model.head")


# 10 and 11. report names a result it cannot read, and never writes into its own input
@pytest.mark.parametrize("case", ["missing", "folder", "fifo", "device"])
def test_report_names_a_result_it_cannot_read(tmp_path, capsys, monkeypatch, case):
    monkeypatch.chdir(tmp_path)
    root = tmp_path / "runs" / "s"
    (root / "results").mkdir(parents=True)
    (root / "config.json").write_text(json.dumps({"study": {"name": "s", "experiments": ["exp5"],
                                                            "reports_dir": str(tmp_path / "rep")}}))
    res = root / "results" / "exp5.json"
    if case == "folder":
        res.mkdir()
    elif case == "fifo":
        os.mkfifo(res)
    elif case == "device":
        res.symlink_to("/dev/zero")
    _refused(tmp_path, capsys, ["report", "s", "--runs-dir", str(tmp_path / "runs")],
             "exp5" if case == "missing" else "regular file")


def test_report_never_writes_into_its_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    root = tmp_path / "runs" / "s"
    (root / "results").mkdir(parents=True)
    (root / "config.json").write_text(json.dumps({"study": {"name": "s", "reports_dir": "rep"}}))
    _refused(tmp_path, capsys, ["report", "s", "--runs-dir", str(tmp_path / "runs"), "--reports-dir", str(root)],
             "--reports-dir")


# What a user trips over: refused with the reason, or said where it happens
@pytest.mark.parametrize("preset", ["frame_avg", "blur_probe"])
def test_motion_labels_are_refused_where_they_would_not_be_the_motion(tmp_path, capsys, monkeypatch, preset):
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, ["render", preset, "--out", "d", "--n-sequences", "2", "--frames-per-sequence", "1",
                                "--size", "32x32", "--set", "motion_labels=true"], "motion_labels")


def test_flow_speed_refuses_a_field_of_view_and_a_focal_length_together(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    a, b = _frame(tmp_path / "a.png", (96, 64)), _frame(tmp_path / "b.png", (96, 64), seed=1)
    _refused(tmp_path, capsys, ["flow-speed", str(a), str(b), "--fov-deg", "60", "--focal-px", "500"], "not both")


def test_a_study_refuses_real_data_where_an_experiment_re_renders_it(tmp_path, capsys, monkeypatch, tiny_dataset):
    monkeypatch.chdir(tmp_path)
    _refused(tmp_path, capsys, ["run", str(ROOT / "experiments" / "exp12_scaling.toml"), "--set",
                                f'study.datasets=["blurred_c0_x500={tiny_dataset}"]'], "re-renders")


def test_a_saturated_frame_names_saturation_as_the_bounds_reason():
    from data_tools.bound import FrameModel, frame_bound
    from data_tools.exposure import sequence_context
    from data_tools.presets import preset_config

    cfg = preset_config("blurred", {"width": 32, "height": 32, "n_sequences": 1, "frames_per_sequence": 1,
                                    "sensor": "photon", "exposure_s": 0.03})  # the default light: every pixel full
    b = frame_bound(FrameModel(cfg, sequence_context(cfg, 0), 0))
    assert b.crb_mps == np.inf and "saturated" in b.reason


def test_a_saturated_render_warns(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["render", "blurred", "--out", "d", "--n-sequences", "2", "--frames-per-sequence", "1", "--size",
                 "32x32", "--quiet", "--set", 'sensor="photon"', "--set", "exposure_s=0.03"]) == 0
    err = capsys.readouterr().err
    assert "velnet: warning:" in err and "saturated" in err
    assert "_clipped_share" not in (tmp_path / "d" / "labels.csv").read_text()
    assert main(["render", "blurred", "--out", "e", "--n-sequences", "2", "--frames-per-sequence", "1", "--size",
                 "32x32", "--quiet"]) == 0
    assert "saturated" not in capsys.readouterr().err
