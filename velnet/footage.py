"""Footage as a stream of timed frames: a video file (decoded by PyAV), a folder of images, a glob, or image paths.

Frames are yielded one at a time and never kept, so memory does not grow with the clip's length.
A video's frame times are its presentation timestamps (variable frame rate included); a folder's
frames are `dt_s` apart, in natural order (frame2.png before frame10.png). A frame that cannot be
decoded is yielded with its error, so the caller can report it and go on.
"""

from __future__ import annotations

import glob as globlib
import math
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import VelnetError

VIDEO_EXTS = (".mp4", ".m4v", ".mov", ".mkv", ".avi", ".webm", ".mpg", ".mpeg", ".ts", ".wmv", ".flv", ".mjpeg")
IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")


@dataclass
class Frame:
    """One frame of footage: its index in the source, time (s), name, and RGB (H, W, 3) in [0, 1] or an error."""

    index: int
    time_s: float
    name: str
    image: np.ndarray | None = None
    error: str | None = None


@dataclass(frozen=True)
class Selection:
    """Which frames to keep: every Nth, or at most `fps` per second, between start_s and end_s (s)."""

    every: int = 1
    fps: float | None = None
    start_s: float = 0.0
    end_s: float | None = None

    def validate(self) -> None:
        """VelnetError naming the flag of a value that selects nothing sensible."""
        if self.every < 1:
            raise VelnetError(f"--every must be at least 1, got {self.every}")
        if self.fps is not None and not (math.isfinite(self.fps) and 0 < self.fps <= 1000):
            raise VelnetError(f"--fps must be in (0, 1000], got {self.fps}")
        if not math.isfinite(self.start_s) or self.start_s < 0:
            raise VelnetError(f"--start must be a non-negative number of seconds, got {self.start_s}")
        if self.end_s is not None and not (math.isfinite(self.end_s) and self.end_s > self.start_s):
            raise VelnetError(f"--end must be after --start ({self.start_s} s), got {self.end_s}")


def natural_key(name: str) -> list:
    """Sort key that orders digit runs by value: frame2.png before frame10.png."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def is_footage(inputs: list[str]) -> bool:
    """Whether the inputs are footage (one video, folder or glob) rather than a list of single images."""
    if len(inputs) != 1:
        return False
    p = inputs[0]
    return (Path(p).is_dir() or Path(p).suffix.lower() in VIDEO_EXTS
            or (not Path(p).exists() and globlib.has_magic(p)))


def frame_files(inputs: list[str]) -> list[Path]:
    """The image files of a folder or glob (natural order), or the given paths as they are."""
    if len(inputs) == 1 and Path(inputs[0]).is_dir():
        root = Path(inputs[0])
        try:
            files = [p for p in root.iterdir() if p.suffix.lower() in IMAGE_EXTS and p.is_file()]
        except OSError as exc:
            raise VelnetError(f"{root}: folder cannot be read ({exc.strerror or exc})") from None
        if not files:
            raise VelnetError(f"{root}: no image files ({', '.join(IMAGE_EXTS)})")
        return sorted(files, key=lambda p: natural_key(p.name))
    if len(inputs) == 1 and not Path(inputs[0]).exists() and globlib.has_magic(inputs[0]):
        files = [Path(p) for p in globlib.glob(inputs[0]) if Path(p).is_file()]
        if not files:
            raise VelnetError(f"{inputs[0]}: the pattern matches no files")
        return sorted(files, key=lambda p: natural_key(str(p)))
    return [Path(p) for p in inputs]


def image_frames(files: list[Path], dt_s: float) -> Iterator[Frame]:
    """Frames of image files `dt_s` apart; an unreadable file is a frame with its error."""
    from .data import load_image

    for k, path in enumerate(files):
        try:
            yield Frame(k, k * dt_s, str(path), load_image(path))
        except VelnetError as exc:
            yield Frame(k, k * dt_s, str(path), error=str(exc))


def video_frames(path: str | os.PathLike) -> Iterator[Frame]:
    """Decoded frames of a video file's first video stream with their presentation times (s).

    Packets that fail to decode are yielded as errors and decoding goes on; a file PyAV cannot open,
    without a video stream, or with no decodable frame at all is a VelnetError.
    """
    import av

    path = Path(path)
    if not path.is_file():
        raise VelnetError(f"{path}: file not found" if not path.exists() else f"{path}: not a file")
    if path.stat().st_size == 0:
        raise VelnetError(f"{path}: empty file")
    try:
        container = av.open(str(path))
    except av.EOFError:
        raise VelnetError(f"{path}: the clip has no frames (it ends before its first)") from None
    except (av.FFmpegError, UnicodeDecodeError, ValueError) as exc:
        raise VelnetError(f"{path}: not a readable video ({type(exc).__name__})") from None
    with container:
        if not container.streams.video:
            raise VelnetError(f"{path}: has no video stream")
        stream = container.streams.video[0]
        w, h = stream.codec_context.width, stream.codec_context.height
        if w and h:  # the frames' size from the header, refused by the one size rule before a frame is decoded
            _frame_size_ok(w, h, path)
        stream.thread_type = "AUTO"
        # A damaged frame is an error, not a frame FFmpeg conceals with guessed blocks: the CNN would read those.
        stream.codec_context.options = {"err_detect": "explode"}
        rate = float(stream.average_rate or stream.guessed_rate or 0) or None
        decoded = failed = 0
        packets = container.demux(stream)
        while True:
            try:
                packet = next(packets)
            except StopIteration:
                break
            except av.FFmpegError as exc:  # a truncated or damaged container: report where it stopped
                yield Frame(decoded + failed, math.nan, f"{path.name}#{decoded + failed}",
                            error=f"{path}: demuxing stopped after {decoded} frames ({type(exc).__name__})")
                break
            try:
                frames = packet.decode()
            except av.FFmpegError as exc:
                failed += 1
                yield Frame(decoded + failed - 1, _packet_time(packet, rate, decoded + failed - 1),
                            f"{path.name}#{decoded + failed - 1}",
                            error=f"{path}: frame {decoded + failed - 1} cannot be decoded ({type(exc).__name__})")
                continue
            for f in frames:
                k = decoded + failed
                t = float(f.time) if f.time is not None else (k / rate if rate else math.nan)
                name = f"{path.name}#{k}"
                try:
                    fr = Frame(k, t, name, upright_frame(f, name))
                except VelnetError as exc:
                    fr = Frame(k, t, name, error=str(exc))
                yield fr
                decoded += 1
        if decoded == 0:
            raise VelnetError(f"{path}: no frame could be decoded ({failed} failed)" if failed
                              else f"{path}: the clip has no frames")


def _frame_size_ok(width: int, height: int, name) -> None:
    """data_tools.files.check_frame_size (the one size rule of every decoded picture) as a VelnetError."""
    from data_tools.config import ConfigError
    from data_tools.files import check_frame_size

    try:
        check_frame_size(width, height, name)
    except ConfigError as exc:
        raise VelnetError(str(exc)) from None


def upright_frame(frame, name: str) -> np.ndarray:
    """A decoded video frame as float RGB (H, W, 3) in [0, 1], as a player shows it: through the image size rule
    (data_tools.files.check_frame_size) and turned by its display matrix (phones record portrait clips as
    landscape frames with a 90 degree matrix); a turn that is not a multiple of 90 degrees is refused."""
    _frame_size_ok(frame.width, frame.height, name)
    turn = int(getattr(frame, "rotation", 0) or 0)  # degrees counterclockwise (PyAV >= 13 reads the matrix)
    if turn % 90:
        raise VelnetError(f"{name}: its display matrix turns it by {turn} degrees, not a multiple of 90; "
                          "velnet does not resample frames")
    return np.rot90(frame.to_ndarray(format="rgb24"), turn // 90).astype(np.float32) / 255.0


def _packet_time(packet, rate: float | None, k: int) -> float:
    """A packet's presentation time (s), or frame k's nominal time when it has none."""
    if packet.pts is not None and packet.time_base is not None:
        return float(packet.pts * packet.time_base)
    return k / rate if rate else math.nan


def select(frames: Iterator[Frame], sel: Selection) -> Iterator[Frame]:
    """The frames `sel` keeps: inside [start_s, end_s], every Nth, at most `fps` per second (by their times)."""
    next_t, n_in_window = None, 0
    for fr in frames:
        t = fr.time_s
        if math.isfinite(t):
            if sel.end_s is not None and t > sel.end_s + 1e-9:
                return
            if t < sel.start_s - 1e-9:
                continue
        n_in_window += 1
        if (n_in_window - 1) % sel.every:
            continue
        if sel.fps is not None and math.isfinite(t):
            if next_t is not None and t < next_t - 1e-9:
                continue
            next_t = (t if next_t is None else next_t) + 1.0 / sel.fps
        yield fr


def open_footage(inputs: list[str], sel: Selection, dt_s: float) -> tuple[Iterator[Frame], str]:
    """(the selected frames, 'video' or 'images') of a video, a folder, a glob or a list of image paths."""
    sel.validate()
    if len(inputs) == 1 and Path(inputs[0]).suffix.lower() in VIDEO_EXTS and not Path(inputs[0]).is_dir():
        frames = video_frames(inputs[0])
        first = next(frames)  # open errors (not a video, no frames) surface here, before any output
        return select(_chain(first, frames), sel), "video"
    return select(image_frames(frame_files(inputs), dt_s), sel), "images"


def _chain(first: Frame, rest: Iterator[Frame]) -> Iterator[Frame]:
    """first, then rest."""
    yield first
    yield from rest


def encode_video(images: list[np.ndarray], path: str | os.PathLike, fps: float = 10.0, codec: str = "libx264",
                 times_s: list[float] | None = None, quality: int = 18) -> None:
    """Encode uint8 RGB frames (H, W, 3) as a video with PyAV, atomically; `times_s` gives variable frame times.

    For turning a render into a clip (and for the tests): H.264 (`libx264`, constant quality `quality`
    as CRF) or `mjpeg`; with `times_s` the frames keep those presentation times (ms precision).
    """
    import tempfile
    from fractions import Fraction

    import av

    path = Path(path)
    if not images:
        raise VelnetError("no frames to encode")
    h, w = images[0].shape[:2]
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        with av.open(tmp, "w") as out:
            stream = out.add_stream(codec, rate=Fraction(fps).limit_denominator(1000))
            stream.width, stream.height = w - w % 2, h - h % 2  # 4:2:0 needs even sizes
            stream.pix_fmt = "yuvj420p" if codec == "mjpeg" else "yuv420p"
            if codec == "libx264":
                stream.options = {"crf": str(quality), "preset": "fast"}
            elif codec == "mjpeg":
                stream.options = {"q:v": "2"}
            if times_s is not None:
                stream.time_base = stream.codec_context.time_base = Fraction(1, 1000)
            for k, img in enumerate(images):
                frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img[:stream.height, :stream.width]),
                                                   format="rgb24")
                if times_s is not None:
                    frame.pts, frame.time_base = int(round(times_s[k] * 1000)), Fraction(1, 1000)
                out.mux(stream.encode(frame))
            out.mux(stream.encode(None))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
