"""How velnet touches files: atomic writes, strict JSON, safe CSV cells, path rules, one writer per output.

The rules every command follows (docs/robustness.md):
- an output is written to a temporary file in its folder and renamed, so it is whole or absent;
- an output never resolves to, or inside, one of the same command's inputs (the same inode counts);
- an output is named plainly: not '.', '..' or '/', and no '..' part that would create folders first;
- a relative path read from a file (labels.csv, an import's CSV) stays inside its folder, links included;
- one writer per output at a time: an flock on `.NAME.lock` beside it, opened without following links;
- JSON is strict (a non-finite number is written as null), and a CSV cell that a spreadsheet would
  run as a formula is written with a leading apostrophe (OWASP's advice; the text after it is unchanged);
- an output is absent or a regular file (never a device or FIFO that a rename would replace), and apart
  from every other output and input of its command (check_outputs);
- an input file (config, results, calibration, labels, oxts) is read only when it is a regular file, up
  to a size cap, and a JSON no deeper than the parser can nest (read_bounded, read_json).
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import os
import stat
import sys
import tempfile
from pathlib import Path, PurePosixPath
from typing import Any

from .config import ConfigError, quoted_path, read_text

# ---------------------------------------------------------------- atomic, strict writes

@functools.lru_cache(maxsize=1)
def _umask() -> int:
    """The process umask (read once; setting it back at once leaves it unchanged)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _not_a_file(path: Path) -> bool:
    """Whether path exists (through links) as something other than a regular file: a device, FIFO, socket."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not stat.S_ISREG(mode) and not stat.S_ISDIR(mode)


def atomic_write_bytes(path: str | os.PathLike, data: bytes, durable: bool = True) -> None:
    """Write bytes to `path` via a temporary file in the same folder and an atomic rename.

    `durable` fsyncs the file before the rename (about 3 ms a file on this machine's disk). A writer of
    many small files (a render's frames) passes False and calls `sync_all` once before it declares the
    whole finished: whole-or-absent still holds against a crashed process, one sync covers the lot, and
    what a power cut may leave half-written is checked when the work resumes.
    """
    path = Path(path)
    if _not_a_file(path):  # a rename would replace /dev/null or a FIFO with a regular file
        raise ConfigError(f"{_quoted(path)} is not a regular file (a device, FIFO or socket); name a file to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            if durable:
                os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; files should follow the umask like open() does
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike, text: str, durable: bool = True) -> None:
    """Write text atomically (UTF-8)."""
    atomic_write_bytes(path, text.encode("utf-8"), durable)


def sync_all() -> None:
    """Flush every written file to disk: one `sync` instead of an fsync per file (1,000 small files here: 45 ms, not ~3 s)."""
    os.sync()


def finite_or_none(obj: Any) -> Any:
    """A copy of a JSON-like object with every non-finite float (NaN, inf; numpy too) replaced by None."""
    if isinstance(obj, dict):
        return {k: finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_none(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, str):
        return obj
    if hasattr(obj, "item") and callable(obj.item) and getattr(obj, "ndim", 1) == 0:
        obj = obj.item()  # numpy / torch scalars
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    return obj


def strict_json(obj: Any, indent: int | None = 2, sort_keys: bool = True) -> str:
    """JSON that every parser accepts: non-finite numbers become null (never the bare NaN of Python's default)."""
    return json.dumps(finite_or_none(obj), indent=indent, sort_keys=sort_keys, allow_nan=False)


def nan_for_null(obj: Any, keep: tuple[str, ...] = ()) -> Any:
    """Strict JSON read back for arithmetic: every null becomes NaN, except under the dict keys in `keep`."""
    if obj is None:
        return float("nan")
    if isinstance(obj, dict):
        return {k: (v if k in keep else nan_for_null(v, keep)) for k, v in obj.items()}
    if isinstance(obj, list):
        return [nan_for_null(v, keep) for v in obj]
    return obj


def atomic_write_json(path: str | os.PathLike, obj: Any, durable: bool = True) -> None:
    """Write an object as indented, key-sorted strict JSON atomically."""
    atomic_write_text(path, strict_json(obj) + "\n", durable)


FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def csv_cell(value: Any) -> Any:
    """A text cell a spreadsheet would evaluate (=, +, -, @, tab, CR first) prefixed with an apostrophe; else as is.

    Numbers written as text ('-1.5') are left alone: they are data, not formulas.
    """
    if not isinstance(value, str) or not value.startswith(FORMULA_START):
        return value
    try:
        float(value)
        return value
    except ValueError:
        return "'" + value


def csv_text(df, float_format: str = "%.6g") -> str:
    """A DataFrame as CSV text with its text cells neutralised (csv_cell); floats in one fixed format."""
    import io

    import pandas as pd

    safe = df.copy()
    for col in safe.columns:
        # by value, whatever the column's dtype: pandas 3 reads text as its own string dtype, not object
        if not (pd.api.types.is_numeric_dtype(safe[col]) or pd.api.types.is_bool_dtype(safe[col])):
            safe[col] = safe[col].map(csv_cell).astype(object)
    safe.columns = [csv_cell(str(c)) for c in safe.columns]
    buf = io.StringIO()
    safe.to_csv(buf, index=False, float_format=float_format, lineterminator="\n")
    return buf.getvalue()


# ---------------------------------------------------------------- path rules

_quoted = quoted_path  # one rule for paths in errors (data_tools/config.py)


def check_out_name(out: str | os.PathLike, flag: str = "--out") -> None:
    """ConfigError unless `out` names a folder or file plainly: not '.', '..' or '/', no '..' part, no empty name."""
    text = os.fspath(out)
    parts = PurePosixPath(text).parts
    if not text or text.endswith("/.") or text in (".", "/") or ".." in parts or Path(text).name in ("", ".", ".."):
        raise ConfigError(f"{flag} {_quoted(text) or repr(text)}: name a new folder or file "
                          "(not '.', '..' or '/', and no '..' part)")


def _same_or_inside(a: Path, b: Path) -> bool:
    """Whether path a is b, lies inside b (both resolved), or is the same file as b by inode."""
    ra, rb = a.resolve(), b.resolve()
    if ra == rb or ra.is_relative_to(rb):
        return True
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def check_apart(outputs: list[tuple[str, str | os.PathLike]], inputs: list[tuple[str, str | os.PathLike]]) -> None:
    """ConfigError when an output (flag, path) is, or lies inside, an input (what, path) of the same command."""
    for flag, out in outputs:
        if out is None:
            continue
        for what, inp in inputs:
            if inp is not None and _same_or_inside(Path(out), Path(inp)):
                raise ConfigError(f"{flag} {_quoted(out)} would overwrite the {what} {_quoted(inp)}; "
                                  "choose another output path")


def check_outputs(outputs: list[tuple[str, str | os.PathLike | None]],
                  inputs: list[tuple[str, str | os.PathLike | None]]) -> None:
    """ConfigError unless every output file (flag, path) is absent or a regular file, no two outputs are the same
    file, and none is or lies inside an input (check_apart): the one gate before a command writes anything."""
    given = [(flag, Path(out)) for flag, out in outputs if out is not None]
    for flag, out in given:
        if _not_a_file(out):
            raise ConfigError(f"{flag} {_quoted(out)} is not a regular file (a device, FIFO or socket); name a file")
        if out.is_dir():
            raise ConfigError(f"{flag} {_quoted(out)} is a folder; name a file")
    for k, (flag, out) in enumerate(given):
        for flag2, out2 in given[k + 1:]:
            if _same_or_inside(out, out2) or _same_or_inside(out2, out):
                raise ConfigError(f"{flag} and {flag2} name the same file {_quoted(out)}; give each its own")
    check_apart(outputs, inputs)


def confined(root: str | os.PathLike, rel: str, what: str) -> Path:
    """root/rel for a relative path read from a file; ConfigError when it is absolute, has '..' or leaves root by a link."""
    root = Path(root)
    pure = PurePosixPath(rel or "")
    if not rel or pure.is_absolute() or ".." in pure.parts or "\\" in rel:
        raise ConfigError(f"{what} '{_quoted(rel)}' is not inside {_quoted(root)}: give a relative path without '..'")
    path = root / rel
    if not path.resolve().is_relative_to(root.resolve()):
        raise ConfigError(f"{what} '{_quoted(rel)}' is not inside {_quoted(root)}: it leads out through a link")
    return path


# ---------------------------------------------------------------- one writer at a time

def _open_lock(lock: Path) -> int:
    """The lock file's descriptor, opened without following a link; ConfigError for a link or a non-file."""
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        if exc.errno == 40:  # ELOOP: the lock is a symbolic link, perhaps to somebody's file
            raise ConfigError(f"{_quoted(lock)} is a symbolic link, not velnet's lock file; remove it") from None
        raise
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise ConfigError(f"{_quoted(lock)} is not a regular file, so it cannot be velnet's lock file; remove it")
    return fd


@contextlib.contextmanager
def output_lock(out: str | os.PathLike, wait: bool = True, progress: bool = True):
    """Hold an exclusive OS lock (flock) on `out` while it is written; the kernel drops it if we die.

    The lock file `.OUT.lock` sits beside the output and is never deleted (deleting it would let a
    waiting and a new writer both think they hold it). A second writer waits, saying once who holds
    it, or with `wait=False` is refused in one line.
    """
    import fcntl

    out = Path(out)
    check_out_name(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd = _open_lock(out.with_name(f".{out.name}.lock"))
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "another process"
            if not wait:
                raise ConfigError(f"{_quoted(out)} is being written by {holder}; try again when it has finished") \
                    from None
            if progress:
                print(f"velnet: waiting for {holder}, which is writing {_quoted(out)}", file=sys.stderr, flush=True)
            fcntl.flock(fd, fcntl.LOCK_EX)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"velnet pid {os.getpid()}".encode(), 0)
        yield
    finally:
        os.close(fd)


# ---------------------------------------------------------------- files read by any command

def read_json(path: str | os.PathLike, what: str = "JSON file", max_bytes: int | None = None) -> Any:
    """A bounded regular file parsed as JSON; ConfigError naming the file when it is not JSON or nests too deep."""
    text = read_text(path, what, max_bytes)
    try:
        return json.loads(text)
    except RecursionError:
        raise ConfigError(f"{_quoted(path)}: {what} nests too deep to be velnet's") from None
    except ValueError as exc:
        raise ConfigError(f"{_quoted(path)}: {what} is not valid JSON ({type(exc).__name__})") from None


# ---------------------------------------------------------------- images read by any command

def check_frame_size(width: int, height: int, name: str | os.PathLike) -> None:
    """ConfigError naming the image or frame when its size is over the pixel bound or under the minimum side: the
    one size rule for every decoded picture (image files, folders, globs, video frames, importers)."""
    from .limits import MAX_IMAGE_PIXELS, MIN_IMAGE_SIDE_PX

    if width * height > MAX_IMAGE_PIXELS:
        raise ConfigError(f"{_quoted(name)}: {width}x{height} is too large (over {MAX_IMAGE_PIXELS} pixels)")
    if min(width, height) < MIN_IMAGE_SIDE_PX:
        raise ConfigError(f"{_quoted(name)}: {width}x{height} is too small (at least {MIN_IMAGE_SIDE_PX}x"
                          f"{MIN_IMAGE_SIDE_PX})")


def open_image(path: str | os.PathLike):
    """An image file decoded by PIL (the caller closes it); ConfigError naming the file when it is missing, empty,
    not an image, or outside the size rule every command shares (check_frame_size, from the header, before
    decoding)."""
    import warnings

    from PIL import Image

    p = Path(path)
    if not p.exists():
        raise ConfigError(f"{_quoted(p)}: file not found")
    if not p.is_file():
        raise ConfigError(f"{_quoted(p)}: not a file")
    if p.stat().st_size == 0:
        raise ConfigError(f"{_quoted(p)}: empty file")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # PIL's notes on odd metadata: the pixels are what count
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            im = Image.open(p)
            try:
                check_frame_size(*im.size, p)
            except ConfigError:
                im.close()
                raise
            im.load()
    except ConfigError:
        raise
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise ConfigError(f"{_quoted(p)}: image too large (decompression bomb guard)") from None
    except Exception as exc:
        raise ConfigError(f"{_quoted(p)}: not a readable image ({type(exc).__name__})") from None
    return im
