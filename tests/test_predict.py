"""predict CLI: every accepted image format, and one-line errors for every bad input."""

import json
import re
import struct
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from PIL import Image

from velnet.cli import main


def _png_bomb(path, w=60000, h=60000):
    """A tiny PNG whose header claims a huge image."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 10))
                     + chunk(b"IEND", b""))


@pytest.fixture
def images(tmp_path, tiny_dataset):
    """One file per accepted format, made from a real rendered frame."""
    src = np.asarray(Image.open(sorted((tiny_dataset / "images").glob("*.png"))[0]))
    out = {}
    Image.fromarray(src).save(p := tmp_path / "rgb.png")
    out["rgb"] = p
    Image.fromarray(src).convert("RGBA").save(p := tmp_path / "rgba.png")
    out["rgba"] = p
    Image.fromarray(src).convert("L").save(p := tmp_path / "grey.png")
    out["grey"] = p
    Image.fromarray(src).save(p := tmp_path / "photo.jpg", quality=95)
    out["jpeg"] = p
    g16 = (np.asarray(Image.fromarray(src).convert("L"), dtype=np.uint16) * 257)
    Image.fromarray(g16).save(p := tmp_path / "grey16.png")
    out["grey16"] = p
    Image.fromarray(np.repeat(np.repeat(src, 3, 0), 3, 1)).save(p := tmp_path / "large.png")
    out["large"] = p
    return out


def test_predict_every_format(tiny_run, images, capsys):
    ckpt = str(tiny_run / "best.pt")
    rc = main(["predict", *map(str, images.values()), "--checkpoint", ckpt, "--json"])
    assert rc == 0
    res = json.loads(capsys.readouterr().out)
    assert len(res) == len(images) and all(np.isfinite(r["speed_mps"]) for r in res)
    by = {r["path"]: r["speed_mps"] for r in res}
    # RGBA (opaque) and RGB are the same pixels; grey 8- and 16-bit agree.
    assert by[str(images["rgb"])] == pytest.approx(by[str(images["rgba"])], abs=1e-5)
    assert by[str(images["grey"])] == pytest.approx(by[str(images["grey16"])], abs=1e-3)
    rc = main(["predict", str(images["rgb"]), "--checkpoint", ckpt, "--coverage", "0.8"])
    line = capsys.readouterr().out.strip()
    m = re.fullmatch(re.escape(str(images["rgb"])) + r"  speed (\S+) m/s  \[(\S+), (\S+)\] 80%.*", line)
    assert rc == 0 and m, line
    assert float(m.group(1)) == pytest.approx(by[str(images["rgb"])], abs=0.05)
    assert float(m.group(2)) <= float(m.group(1)) <= float(m.group(3))


def _bad_files(tmp_path):
    """name -> (path, expected words in the message)."""
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("speed is not an image")
    good = tmp_path / "trunc_src.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)).save(good)
    (tmp_path / "corrupt.png").write_bytes(good.read_bytes()[:200])
    Image.new("RGB", (1, 1)).save(tmp_path / "tiny.png")
    _png_bomb(tmp_path / "bomb.png")
    frames = tmp_path / "frames"  # a folder is footage: here every frame of it is unreadable
    frames.mkdir()
    (frames / "f1.png").write_bytes(b"")
    (frames / "f2.png").write_bytes(good.read_bytes()[:200])
    return {
        "missing": (tmp_path / "missing.png", "not found"),
        "empty": (tmp_path / "empty.png", "empty"),
        "not_image": (tmp_path / "notes.txt", "not a readable image"),
        "corrupt": (tmp_path / "corrupt.png", "not a readable image"),
        "one_pixel": (tmp_path / "tiny.png", "too small"),
        "bomb": (tmp_path / "bomb.png", "too large"),
        "folder": (frames, "no frame could be read"),
    }


@pytest.mark.parametrize("case", ["missing", "empty", "not_image", "corrupt", "one_pixel", "bomb", "folder"])
def test_bad_images(tiny_run, tmp_path, capsys, case):
    path, words = _bad_files(tmp_path)[case]
    rc = main(["predict", str(path), "--checkpoint", str(tiny_run / "best.pt")] + (["--quiet"] * (case == "folder")))
    err = capsys.readouterr().err.strip()
    assert rc == 2 and words in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_good_images_still_predicted_beside_bad(tiny_run, images, tmp_path, capsys):
    rc = main(["predict", str(images["rgb"]), str(tmp_path / "missing.png"), str(images["jpeg"]),
               "--checkpoint", str(tiny_run / "best.pt")])
    cap = capsys.readouterr()
    assert rc == 2
    errors = [line for line in cap.err.splitlines() if line.startswith("velnet: error:")]
    assert len(cap.out.strip().splitlines()) == 2 and len(errors) == 1


@pytest.mark.parametrize("kind", ["missing", "corrupt", "foreign", "empty"])
def test_bad_checkpoints(images, tmp_path, capsys, kind):
    ckpt = tmp_path / "model.pt"
    if kind == "corrupt":
        ckpt.write_bytes(b"\x80\x04garbage" * 10)
    elif kind == "foreign":
        torch.save({"state_dict": {"w": torch.zeros(2)}}, ckpt)
    elif kind == "empty":
        ckpt.write_bytes(b"")
    rc = main(["predict", str(images["rgb"]), "--checkpoint", str(ckpt)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "checkpoint" in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_json_record_fields_and_interval(tiny_run, images, capsys):
    rc = main(["predict", str(images["rgb"]), "--checkpoint", str(tiny_run / "best.pt"), "--json", "--coverage", "0.8"])
    (r,) = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert {"path", "speed_mps", "lo_mps", "hi_mps", "coverage", "ood_score", "warnings", "error"} <= set(r)
    assert r["lo_mps"] <= r["speed_mps"] <= r["hi_mps"] and r["coverage"] == 0.8 and r["error"] is None
    assert np.isfinite(r["ood_score"]) and isinstance(r["warnings"], list)


def test_checkpoint_calibration_matches_validation_residuals(tiny_run, tiny_dataset):
    from velnet.data import load_split
    from velnet.inference import predict_batches
    from velnet.predict import load_predictor

    model, cfg, cal, _ = load_predictor(tiny_run / "best.pt")
    val = load_split(tiny_dataset, "val", (cfg.data.image_height, cfg.data.image_width))
    res = np.sort(np.abs(predict_batches(model, val.images) - val.targets.numpy()))
    np.testing.assert_allclose(cal["abs_residuals_mps"].numpy(), res, rtol=1e-4, atol=1e-4)
    assert cal["camera"]["width_px"] == 48 and cal["camera"]["focal_px"] == pytest.approx(24 / np.tan(np.radians(40)))
    # The test-split coverage and width of both interval kinds are in summary.json.
    s = json.loads((tiny_run / "summary.json").read_text())["intervals"]
    for method in ("absolute", "mc_dropout"):
        # strict JSON: an unbounded width (too few validation frames for 90 %) is written as null
        assert 0 <= s[method]["coverage"] <= 1 and (s[method]["mean_width_mps"] is None or s[method]["mean_width_mps"] > 0)
    # best.pt is lean: resuming state lives in last.pt only.
    best = torch.load(tiny_run / "best.pt", weights_only=True)
    assert "optimizer" not in best and "optimizer" in torch.load(tiny_run / "last.pt", weights_only=True)


def _jpeg_with_exif(path, src, exposure_s, focal_35mm):
    """Write a JPEG carrying EXIF ExposureTime and FocalLengthIn35mmFilm."""
    exif = Image.Exif()
    sub = exif.get_ifd(0x8769)
    sub[0x829A] = exposure_s
    sub[0xA405] = focal_35mm
    Image.fromarray(src).save(path, quality=95, exif=exif)
    return path


def test_exif_camera_is_read_and_compared(tiny_run, tiny_dataset, tmp_path, capsys):
    from velnet.predict import read_exif_camera

    src = np.asarray(Image.open(sorted((tiny_dataset / "images").glob("*.png"))[0]))
    # 1 ms and a 24 mm lens (84 deg wide): the exposure is far from the training 12 ms.
    p = _jpeg_with_exif(tmp_path / "exif.jpg", src, 0.001, 24)
    cam = read_exif_camera(p, 48)
    assert cam["exposure_s"] == pytest.approx(0.001) and cam["focal_px"] == pytest.approx(24 / 36 * 48)
    assert main(["predict", str(p), "--checkpoint", str(tiny_run / "best.pt"), "--json"]) == 0
    (r,) = json.loads(capsys.readouterr().out)
    assert any("exposure 1.0 ms is outside" in w for w in r["warnings"]), r["warnings"]
    assert not any("focal length" in w for w in r["warnings"]), r["warnings"]
    # The user's word wins over EXIF; a long lens is flagged; text mode warns on stderr.
    assert main(["predict", str(p), "--checkpoint", str(tiny_run / "best.pt"), "--exposure-s", "0.012",
                 "--focal-px", "200"]) == 0
    cap = capsys.readouterr()
    assert "exposure" not in cap.err and "focal length" in cap.err and cap.err.startswith("velnet: warning:")


def test_aspect_ratio_is_centre_cropped_not_squashed(tiny_run, tiny_dataset, tmp_path, capsys):
    src = np.asarray(Image.open(sorted((tiny_dataset / "images").glob("*.png"))[0]))
    wide = np.concatenate([np.zeros((48, 24, 3), np.uint8), src, np.full((48, 24, 3), 255, np.uint8)], axis=1)
    Image.fromarray(wide).save(tmp_path / "wide.png")
    Image.fromarray(src).save(tmp_path / "centre.png")
    assert main(["predict", str(tmp_path / "wide.png"), str(tmp_path / "centre.png"),
                 "--checkpoint", str(tiny_run / "best.pt"), "--json"]) == 0
    a, b = json.loads(capsys.readouterr().out)
    assert a["preprocess"] == "centre crop 48x48 of 96x48, resize to 48x48"
    assert a["speed_mps"] == pytest.approx(b["speed_mps"], abs=1e-4)


def test_out_of_distribution_flag(tiny_run, tmp_path, capsys):
    from sklearn.datasets import load_sample_image

    from data_tools.presets import preset_config
    from data_tools.render import render_frame, sequence_context

    # A fresh render of the training domain (another seed, never seen) against photographs and a blank frame.
    cfg = preset_config("blurred", {"n_sequences": 1, "frames_per_sequence": 3, "width": 48, "height": 48,
                                    "seed": 99})
    Image.fromarray(render_frame(cfg, sequence_context(cfg, 0), 1)[0]).save(tmp_path / "render.png")
    for name in ("china.jpg", "flower.jpg"):
        Image.fromarray(load_sample_image(name)).save(tmp_path / name)
    Image.new("RGB", (48, 48), (128, 128, 128)).save(tmp_path / "grey.png")
    names = ["render.png", "china.jpg", "flower.jpg", "grey.png"]
    assert main(["predict", *[str(tmp_path / n) for n in names], "--checkpoint", str(tiny_run / "best.pt"),
                 "--json"]) == 0
    flagged = {Path(r["path"]).name: any(w.startswith("out of distribution") for w in r["warnings"])
               for r in json.loads(capsys.readouterr().out)}
    assert flagged == {"render.png": False, "china.jpg": True, "flower.jpg": True, "grey.png": True}


def test_explain_writes_saliency_overlay(tiny_run, images, tmp_path):
    out = tmp_path / "why.png"
    assert main(["predict", str(images["rgb"]), "--checkpoint", str(tiny_run / "best.pt"), "--explain", str(out)]) == 0
    img = np.asarray(Image.open(out))
    assert img.shape == (48 * 4, 96 * 4, 3) and img[:, 192:].std() > 0


def test_nan_pixels_are_refused(tiny_run, tmp_path, capsys):
    a = np.full((48, 48), 0.5, np.float32)
    a[3, 4] = np.nan
    Image.fromarray(a, mode="F").save(tmp_path / "nan.tiff")
    rc = main(["predict", str(tmp_path / "nan.tiff"), "--checkpoint", str(tiny_run / "best.pt"), "--json"])
    cap = capsys.readouterr()
    assert rc == 2 and "NaN" in cap.err and len(cap.err.strip().splitlines()) == 1
    json.loads(cap.out)  # still valid JSON


@pytest.mark.parametrize("flag", [["--coverage", "1.5"], ["--coverage", "nan"], ["--exposure-s", "-1"],
                                  ["--fov-deg", "0"], ["--focal-px", "inf"]])
def test_bad_predict_options(tiny_run, images, capsys, flag):
    rc = main(["predict", str(images["rgb"]), "--checkpoint", str(tiny_run / "best.pt"), *flag])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and err.startswith("velnet: error:")


def test_conformal_coverage_bound_on_the_tiny_model(tiny_run, tiny_dataset):
    from velnet.calibration import intervals
    from velnet.data import load_split
    from velnet.inference import predict_batches
    from velnet.predict import load_predictor

    model, cfg, cal, _ = load_predictor(tiny_run / "best.pt")
    val = load_split(tiny_dataset, "val", (cfg.data.image_height, cfg.data.image_width))
    y = val.targets.numpy()
    pred = predict_batches(model, val.images)
    for coverage in (0.5, 0.8):
        lo, hi = intervals(cal, pred, None, coverage)
        # Split conformal: on its own calibration frames the interval covers at least the asked share.
        assert ((y >= lo) & (y <= hi)).mean() >= coverage
    # The half-width is the ceil((n + 1) * coverage)-th smallest validation residual, no wider.
    from velnet.calibration import conformal_halfwidth

    res = np.sort(np.abs(pred - y))
    k = int(np.ceil((len(y) + 1) * 0.5))
    assert conformal_halfwidth(cal["abs_residuals_mps"].numpy(), 0.5) == pytest.approx(res[k - 1], abs=1e-4)


def test_exposure_model_takes_the_exposure_and_refuses_without_it(exposure_run, tmp_path, capsys):
    """--exposure-s or EXIF ExposureTime reaches the model; without either: one line, non-zero exit."""
    ckpt = str(exposure_run / "best.pt")
    frame = sorted((Path(json.loads((exposure_run / "config.json").read_text())["data"]["path"]) / "images")
                   .glob("*.png"))[0]
    rc = main(["predict", str(frame), "--checkpoint", ckpt, "--json", "--exposure-s", "0.004"])
    short = json.loads(capsys.readouterr().out)[0]
    rc2 = main(["predict", str(frame), "--checkpoint", ckpt, "--json", "--exposure-s", "0.036"])
    long = json.loads(capsys.readouterr().out)[0]
    assert rc == rc2 == 0 and short["exposure_s"] == 0.004 and long["exposure_s"] == 0.036
    assert short["speed_mps"] != long["speed_mps"]  # the exposure is an input, not a label
    exif = Image.Exif()
    exif.get_ifd(0x8769)[0x829A] = 0.036  # ExposureTime
    Image.open(frame).convert("RGB").save(jpg := tmp_path / "with_exif.jpg", exif=exif, quality=95)
    assert main(["predict", str(jpg), "--checkpoint", ckpt, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)[0]["exposure_s"] == pytest.approx(0.036)
    rc = main(["predict", str(frame), "--checkpoint", ckpt])
    err = capsys.readouterr().err.strip()
    assert rc != 0 and err.count("\n") == 0 and "--exposure-s" in err and "ExposureTime" in err, err
    rc = main(["predict", str(frame.parent), "--checkpoint", ckpt, "--quiet", "--no-vo"])
    err = capsys.readouterr().err.strip()
    assert rc != 0 and err.count("\n") == 0 and "--exposure-s" in err, err


@pytest.fixture(scope="module")
def target_runs(tiny_run, tiny_dataset, tmp_path_factory):
    """One-epoch models of each kind of target the study trains: the speed, the other task's depth, several."""
    from conftest import TINY_TRAIN

    from velnet.config import load_config
    from velnet.train import train

    out = tmp_path_factory.mktemp("target_runs")
    runs = {"speed_mps": tiny_run}
    for name, target in (("depth", '"median_depth_m"'), ("multi", '["vx_mps", "vz_mps", "wy_dps"]')):
        cfg = load_config(None, [*TINY_TRAIN, "train.epochs=1", f'data.path="{tiny_dataset}"', f"data.target={target}",
                                 f'train.out_dir="{out}"', f'train.name="{name}"'])
        train(cfg, progress=False)
        runs["median_depth_m" if name == "depth" else "multi"] = out / name
    return runs


@pytest.mark.parametrize("kind", ["speed_mps", "median_depth_m", "multi"])
def test_predict_names_the_models_own_target_and_unit(target_runs, tiny_dataset, tmp_path, capsys, monkeypatch, kind):
    """predict's JSON keys and text units, the track's columns, summary and plot axis, evaluate's metric names."""
    import velnet.tables

    ckpt = str(target_runs[kind] / "best.pt")
    frame = str(sorted((tiny_dataset / "images").glob("*.png"))[0])
    assert main(["predict", frame, "--checkpoint", ckpt, "--json", "--coverage", "0.5", "--exposure-s", "0.012",
                 "--focal-px", "40"]) == 0
    rec = json.loads(capsys.readouterr().out)[0]
    assert main(["predict", frame, "--checkpoint", ckpt, "--coverage", "0.5"]) == 0
    line = capsys.readouterr().out
    if kind == "speed_mps":
        assert {"speed_mps", "lo_mps", "hi_mps"} <= set(rec) and " m/s " in line
    elif kind == "median_depth_m":
        assert {"median_depth_m", "median_depth_m_lo", "median_depth_m_hi"} <= set(rec)
        assert re.search(r"  median_depth_m \d+\.\d\d m \[", line), line
        # nothing in the record or the line speaks of a speed (a camera warning says its check was skipped)
        assert "speed" not in json.dumps(rec) and "mps" not in json.dumps(rec) and "m/s" not in line, (rec, line)
        assert any("camera check skipped" in w for w in rec["warnings"])
    else:
        assert all(t in rec and f"{t}_lo" in rec for t in ("vx_mps", "vz_mps", "wy_dps")) and "speed_mps" not in rec
        assert re.search(r"vx_mps -?\d+\.\d\d m/s", line) and re.search(r"wy_dps -?\d+\.\d\d deg/s", line), line

    rc = main(["evaluate", "--checkpoint", ckpt, "--data", str(tiny_dataset), "--out", str(tmp_path / "eval.json")])
    ev = json.loads(capsys.readouterr().out)
    assert rc == 0
    if kind == "multi":
        assert ev["targets"]["wy_dps"]["unit"] == "deg/s" and "mae_dps" in ev["targets"]["wy_dps"]
    else:
        suffix = kind.rsplit("_", 1)[1]
        assert ev["target"] == kind and f"mae_{suffix}" in ev and f"rmse_{suffix}" in ev
        assert ("mae_mps" in ev) == (kind == "speed_mps")

    if kind == "multi":
        return  # the track reads a model of one target (refused in one line: tests/test_train.py)
    figs = []
    monkeypatch.setattr(velnet.tables, "savefig", lambda fig, path: figs.append(fig))
    rc = main(["predict", str(tiny_dataset / "images"), "--checkpoint", ckpt, "--quiet", "--coverage", "0.5", "--every", "6",
               "--out", str(tmp_path / "track.csv"), "--plot", str(tmp_path / "track.png")])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    cols = list(pd.read_csv(tmp_path / "track.csv").columns)
    ax = figs[0].axes[0]
    if kind == "speed_mps":
        assert cols[2:5] == ["speed_mps", "lo_mps", "hi_mps"] and "vo_speed_mps" in cols
        assert ax.get_ylabel() == "speed (m/s)"
    else:
        assert cols == ["frame", "time_s", "median_depth_m", "median_depth_m_lo", "median_depth_m_hi", "ood_score",
                        "ood", "source", "error"]
        assert ax.get_ylabel() == "median_depth_m (m)" and "median_depth_m" in ax.get_title()
        assert "two-frame VO skipped" in cap.err and "median median_depth_m" in cap.out
        assert "speed" not in cap.out + cap.err and "m/s" not in cap.out + cap.err, cap
    import matplotlib.pyplot as plt
    plt.close("all")
