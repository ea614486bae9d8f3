"""The speed track of footage: real video files encoded here with PyAV, decoded by `velnet predict`."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from velnet.cli import main
from velnet.footage import Selection, encode_video, natural_key, select, video_frames

N_FRAMES = 16


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory):
    """A rendered 128x96 sequence (blur the only cue), its frames as PNGs, and clips encoded from it."""
    from data_tools.presets import preset_config
    from data_tools.render import render_dataset

    root = tmp_path_factory.mktemp("clip")
    cfg = preset_config("blurred", {"n_sequences": 1, "frames_per_sequence": N_FRAMES, "width": 128, "height": 96,
                                    "seed": 3, "context_coupling": 0.0})
    render_dataset(cfg, root / "seq", progress=False)
    labels = pd.read_csv(root / "seq" / "labels.csv")
    imgs = [np.asarray(Image.open(root / "seq" / p).convert("RGB")) for p in labels.image]
    encode_video(imgs, root / "clip.mp4", fps=10)  # H.264
    encode_video(imgs, root / "clip.avi", fps=10, codec="mjpeg")
    vfr = np.cumsum([0.0] + [0.15 if k % 3 == 0 else 0.1 for k in range(N_FRAMES - 1)])
    encode_video(imgs, root / "vfr.mkv", fps=10, times_s=list(vfr))
    np.save(root / "vfr_times.npy", vfr)
    return root


def _track(tmp_path, capsys, argv) -> tuple[pd.DataFrame, str]:
    """Run predict with --out and return the track CSV and stderr."""
    rc = main(argv + ["--out", str(tmp_path / "track.csv"), "--quiet"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    return pd.read_csv(tmp_path / "track.csv"), cap.err


def test_a_clip_gives_one_row_per_frame_with_intervals_and_vo(clip_dir, tiny_run, tmp_path, capsys):
    df, _ = _track(tmp_path, capsys, ["predict", str(clip_dir / "clip.mp4"), "--checkpoint",
                                      str(tiny_run / "best.pt"), "--coverage", "0.8",
                                      "--plot", str(tmp_path / "track.png")])
    assert {"frame", "time_s", "speed_mps", "lo_mps", "hi_mps", "ood_score", "vo_speed_mps", "vo_reason"} <= set(df)
    assert len(df) == N_FRAMES and list(df.frame) == list(range(N_FRAMES))
    np.testing.assert_allclose(df.time_s, np.arange(N_FRAMES) * 0.1, atol=1e-6)
    assert (df.lo_mps <= df.speed_mps).all() and (df.speed_mps <= df.hi_mps).all() and df.ood_score.notna().all()
    # VO: the first frame has no pair (and says why); the others recover the rendered speed.
    assert math.isnan(df.vo_speed_mps[0]) and isinstance(df.vo_reason[0], str)
    labels = pd.read_csv(clip_dir / "seq" / "labels.csv")
    truth = 0.5 * (labels.speed_mps.to_numpy()[1:] + labels.speed_mps.to_numpy()[:-1])
    rel = np.abs(df.vo_speed_mps.to_numpy()[1:] - truth) / truth
    # benchmarks.ego_speed at 128x96 blurred: 1.6 % median, 3.2 % 90th percentile (lossless PNG frames)
    assert np.median(rel) <= 0.05 and np.percentile(rel, 90) <= 0.10, rel
    assert Image.open(tmp_path / "track.png").size[0] > 200


def test_variable_frame_rate_keeps_the_container_times(clip_dir, tiny_run, tmp_path, capsys):
    df, _ = _track(tmp_path, capsys, ["predict", str(clip_dir / "vfr.mkv"), "--checkpoint", str(tiny_run / "best.pt")])
    np.testing.assert_allclose(df.time_s, np.load(clip_dir / "vfr_times.npy"), atol=1e-3)
    labels = pd.read_csv(clip_dir / "seq" / "labels.csv")
    # The VO divides by each pair's own interval; the frames were rendered 0.1 s apart, so a 0.15 s gap reads
    # 1/1.5 of the speed: the times are what the container says, and the VO follows them.
    ratio = df.vo_speed_mps.to_numpy()[1:] / (0.5 * (labels.speed_mps.to_numpy()[1:] + labels.speed_mps.to_numpy()[:-1]))
    expect = 0.1 / np.diff(np.load(clip_dir / "vfr_times.npy"))
    np.testing.assert_allclose(ratio, expect, rtol=0.06)


def test_json_lines_end_with_the_summary(clip_dir, tiny_run, capsys):
    assert main(["predict", str(clip_dir / "clip.avi"), "--checkpoint", str(tiny_run / "best.pt"), "--json",
                 "--quiet", "--no-vo"]) == 0
    lines = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert len(lines) == N_FRAMES + 1 and all(r["vo_speed_mps"] is None for r in lines[:-1])
    s = lines[-1]["summary"]
    assert s["frames"] == s["predicted"] == N_FRAMES and s["vo_pairs_measured"] == 0 and s["undecodable"] == 0


def test_a_folder_is_read_in_natural_order(clip_dir, tiny_run, tmp_path, capsys):
    import shutil

    frames = tmp_path / "frames"
    frames.mkdir()
    src = sorted((clip_dir / "seq" / "images").glob("*.png"))
    for k, p in enumerate(src[:12]):
        shutil.copy(p, frames / f"frame{k}.png")  # frame10 sorts after frame9
    assert natural_key("frame2.png") < natural_key("frame10.png")
    df, _ = _track(tmp_path, capsys, ["predict", str(frames), "--checkpoint", str(tiny_run / "best.pt"), "--dt", "0.1"])
    assert [s.split("/")[-1] for s in df.source] == [f"frame{k}.png" for k in range(12)]
    np.testing.assert_allclose(df.time_s, np.arange(12) * 0.1)
    assert df.vo_speed_mps[1:].notna().all()


def test_selection_by_every_fps_and_time(clip_dir):
    def times(sel):
        return [round(f.time_s, 3) for f in select(video_frames(clip_dir / "clip.mp4"), sel)]

    assert times(Selection(every=4)) == [0.0, 0.4, 0.8, 1.2]
    assert times(Selection(fps=5)) == [round(0.2 * k, 3) for k in range(8)]
    assert times(Selection(start_s=0.5, end_s=0.9)) == [0.5, 0.6, 0.7, 0.8, 0.9]


def test_undecodable_frames_are_reported_and_skipped(clip_dir, tiny_run, tmp_path, capsys):
    data = bytearray((clip_dir / "clip.avi").read_bytes())
    soi = [i for i in range(len(data) - 3) if data[i:i + 3] == b"\xff\xd8\xff"]
    s = soi[5]
    data[s + 600:s + 1400] = b"\xff" * 800  # frame 5's entropy-coded data
    (tmp_path / "damaged.avi").write_bytes(bytes(data))
    df, err = _track(tmp_path, capsys, ["predict", str(tmp_path / "damaged.avi"), "--checkpoint",
                                        str(tiny_run / "best.pt")])
    bad = df[df.error.notna()]
    assert len(df) == N_FRAMES and list(bad.frame) == [5] and df.speed_mps.notna().sum() == N_FRAMES - 1
    assert "frame 5 cannot be decoded" in err
    assert isinstance(df.vo_reason[6], str)  # the pair across the damaged frame is not measured


def _refused(capsys, argv, words):
    """One `velnet: error:` line naming the problem, exit 2, no traceback."""
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("velnet: error:") and words in err[0], err


def test_bad_footage_is_one_line(clip_dir, tiny_run, tmp_path, capsys, monkeypatch):
    import av

    ckpt = ["--checkpoint", str(tiny_run / "best.pt"), "--out", str(tmp_path / "t.csv"), "--quiet"]
    data = (clip_dir / "clip.mp4").read_bytes()
    (tmp_path / "truncated.mp4").write_bytes(data[:len(data) // 2])  # the index (moov) is at the end: lost
    _refused(capsys, ["predict", str(tmp_path / "truncated.mp4"), *ckpt], "not a readable video")
    (tmp_path / "notes.mp4").write_text("these are my notes, not a video")
    _refused(capsys, ["predict", str(tmp_path / "notes.mp4"), *ckpt], "not a readable video")
    (tmp_path / "empty.mp4").write_bytes(b"")
    _refused(capsys, ["predict", str(tmp_path / "empty.mp4"), *ckpt], "empty file")
    with av.open(str(tmp_path / "zero.mkv"), "w") as out:  # a valid container with no frames
        s = out.add_stream("libx264", rate=10)
        s.width, s.height, s.pix_fmt = 64, 48, "yuv420p"
        out.start_encoding()
    _refused(capsys, ["predict", str(tmp_path / "zero.mkv"), *ckpt], "no frames")
    (tmp_path / "nothing_here").mkdir()
    _refused(capsys, ["predict", str(tmp_path / "nothing_here"), *ckpt], "no image files")
    unreadable = tmp_path / "locked"
    unreadable.mkdir()
    original = type(unreadable).iterdir

    def refuse(self):
        if self == unreadable:
            raise PermissionError(13, "Permission denied")
        return original(self)

    monkeypatch.setattr(type(unreadable), "iterdir", refuse)
    _refused(capsys, ["predict", str(unreadable), *ckpt], "cannot be read")
    assert not (tmp_path / "t.csv").exists()


def test_track_outputs_never_overwrite_inputs(clip_dir, tiny_run, tmp_path, capsys):
    import shutil

    clip = Path(shutil.copy(clip_dir / "clip.mp4", tmp_path / "clip.mp4"))
    before = clip.read_bytes()
    _refused(capsys, ["predict", str(clip), "--checkpoint", str(tiny_run / "best.pt"), "--out", str(clip)],
             "would overwrite")
    _refused(capsys, ["predict", str(clip), "--checkpoint", str(tiny_run / "best.pt"), "--plot",
                      str(tiny_run / "best.pt")], "would overwrite")
    assert clip.read_bytes() == before

