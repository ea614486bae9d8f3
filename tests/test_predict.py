"""predict CLI: every accepted image format, and one-line errors for every bad input."""

import json
import struct
import zlib

import numpy as np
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
    Image.fromarray(src).save(p := tmp_path / "rgb.png"); out["rgb"] = p
    Image.fromarray(src).convert("RGBA").save(p := tmp_path / "rgba.png"); out["rgba"] = p
    Image.fromarray(src).convert("L").save(p := tmp_path / "grey.png"); out["grey"] = p
    Image.fromarray(src).save(p := tmp_path / "photo.jpg", quality=95); out["jpeg"] = p
    g16 = (np.asarray(Image.fromarray(src).convert("L"), dtype=np.uint16) * 257)
    Image.fromarray(g16).save(p := tmp_path / "grey16.png"); out["grey16"] = p
    Image.fromarray(np.repeat(np.repeat(src, 3, 0), 3, 1)).save(p := tmp_path / "large.png"); out["large"] = p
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
    rc = main(["predict", str(images["rgb"]), "--checkpoint", ckpt])
    line = capsys.readouterr().out.strip()
    assert rc == 0 and line.startswith(str(images["rgb"])) and float(line.split()[-1]) == pytest.approx(
        by[str(images["rgb"])], abs=1e-3)


def _bad_files(tmp_path):
    """name -> (path, expected words in the message)."""
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("speed is not an image")
    good = tmp_path / "trunc_src.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)).save(good)
    (tmp_path / "corrupt.png").write_bytes(good.read_bytes()[:200])
    Image.new("RGB", (1, 1)).save(tmp_path / "tiny.png")
    _png_bomb(tmp_path / "bomb.png")
    return {
        "missing": (tmp_path / "missing.png", "not found"),
        "empty": (tmp_path / "empty.png", "empty"),
        "not_image": (tmp_path / "notes.txt", "not a readable image"),
        "corrupt": (tmp_path / "corrupt.png", "not a readable image"),
        "one_pixel": (tmp_path / "tiny.png", "too small"),
        "bomb": (tmp_path / "bomb.png", "too large"),
        "folder": (tmp_path, "not a file"),
    }


@pytest.mark.parametrize("case", ["missing", "empty", "not_image", "corrupt", "one_pixel", "bomb", "folder"])
def test_bad_images(tiny_run, tmp_path, capsys, case):
    path, words = _bad_files(tmp_path)[case]
    rc = main(["predict", str(path), "--checkpoint", str(tiny_run / "best.pt")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and words in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_good_images_still_predicted_beside_bad(tiny_run, images, tmp_path, capsys):
    rc = main(["predict", str(images["rgb"]), str(tmp_path / "missing.png"), str(images["jpeg"]),
               "--checkpoint", str(tiny_run / "best.pt")])
    cap = capsys.readouterr()
    assert rc == 2
    assert len(cap.out.strip().splitlines()) == 2 and len(cap.err.strip().splitlines()) == 1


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
