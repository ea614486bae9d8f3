"""Typed configuration: frozen dataclasses filled from TOML, with strict key and type checks.

Every config in velnet is a frozen dataclass whose field defaults are the defaults.
A TOML file (or a `--set section.key=value` override) lists only what it changes;
unknown keys and wrong types are rejected with the dotted key's name.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import stat
import tomllib
import types
import typing
from pathlib import Path
from typing import Any


class ConfigError(ValueError):
    """A configuration value or key is invalid; the message names the key."""


def _type_name(tp: Any) -> str:
    """Readable name of a type annotation."""
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Check `value` against annotation `tp` and return it in canonical form (lists -> tuples)."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, key)
            except ConfigError:
                pass  # try the union's next type; the error below names them all
        raise ConfigError(f"{key}: expected {_type_name(tp)}, got {value!r}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected a list of {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a table, got {value!r}")
        return from_dict(tp, value, prefix=key)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{key}: must be a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported config type {_type_name(tp)}")


def from_dict(cls: type, data: dict, prefix: str = "") -> Any:
    """Build dataclass `cls` from a (possibly partial) dict; unknown keys and bad types raise ConfigError."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        dotted = f"{prefix}.{key}" if prefix else key
        if key not in names:
            raise ConfigError(f"unknown config key '{dotted}'")
        kwargs[key] = _coerce(value, hints[key], dotted)
    try:
        obj = cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{prefix or cls.__name__}: {exc}") from None
    validate = getattr(obj, "validate", None)
    if validate is not None:
        validate()
    return obj


def to_dict(obj: Any) -> dict:
    """Dataclass to a JSON/TOML-ready dict (tuples become lists)."""
    def conv(v):
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        return v
    return conv(obj)


def parse_value(text: str) -> Any:
    """Parse an override's value as a TOML value; bare words fall back to strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(data: dict, overrides: typing.Iterable[str]) -> dict:
    """Return a copy of nested dict `data` with `section.key=value` overrides applied."""
    out = json.loads(json.dumps(data))
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override '{item}' is not of the form key=value")
        key, text = item.split("=", 1)
        key = key.strip()
        if not key:
            raise ConfigError(f"override '{item}' has an empty key")
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            child = node.setdefault(p, {})
            if not isinstance(child, dict):
                raise ConfigError(f"override '{key}': '{p}' is not a section")
            node = child
        value = parse_value(text.strip())
        if isinstance(value, str) and value.startswith(("[", "{")):
            raise ConfigError(f"override '{key}': {value} is not a TOML list or table (quote each name: "
                              f"{key}=[\"a\", \"b\"])")
        node[parts[-1]] = value
    return out


# Input files are read whole only up to these sizes (data_tools/limits.py lists every bound).
MAX_TEXT_INPUT_BYTES = 64 * 2**20  # a config, results, calibration or manifest JSON, an oxts or timestamps file
MAX_TABLE_INPUT_BYTES = 2 * 2**30  # a labels.csv or an import's CSV (2 M frames of ~500 bytes a row fit)


def quoted_path(p) -> str:
    """A path as it appears in an error: repr-quoted when it holds control characters, so errors stay one line."""
    s = str(p)
    return repr(s) if any(ord(c) < 32 for c in s) else s


# The one reader of input files, here at the bottom layer so that configs themselves are read through it.
def read_bounded(path: str | os.PathLike, what: str = "file", max_bytes: int | None = None) -> bytes:
    """The bytes of a regular file of at most max_bytes (MAX_TEXT_INPUT_BYTES); ConfigError naming the file when it
    is missing, not a regular file (a FIFO would block, /dev/zero never ends), or too large."""
    p, cap = Path(path), max_bytes or MAX_TEXT_INPUT_BYTES
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise ConfigError(f"{quoted_path(p)}: {what} not found") from None
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{quoted_path(p)}: {what} is not a regular file (a folder, FIFO or device)")
    if st.st_size > cap:
        raise ConfigError(f"{quoted_path(p)}: {what} is {st.st_size} bytes, over the {cap}-byte bound")
    fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)  # never waits on a FIFO swapped in since the stat
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ConfigError(f"{quoted_path(p)}: {what} is not a regular file (a folder, FIFO or device)")
        with os.fdopen(fd, "rb", closefd=False) as f:
            data = f.read(cap + 1)
    finally:
        os.close(fd)
    if len(data) > cap:
        raise ConfigError(f"{quoted_path(p)}: {what} is over the {cap}-byte bound")
    return data


def read_text(path: str | os.PathLike, what: str = "file", max_bytes: int | None = None) -> str:
    """A bounded regular file (read_bounded) as UTF-8 text; ConfigError naming the file when it is not UTF-8."""
    data = read_bounded(path, what, max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{quoted_path(path)}: {what} is not UTF-8 text (byte {exc.start})") from None


def load_toml(path: str | os.PathLike) -> dict:
    """Read a TOML file into a dict, with a one-line error for a missing or malformed file."""
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"config file not found: {p}")
    text = read_text(p, "config file")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{p}: config file nests too deep") from None


SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")


def check_name(key: str, name: str) -> None:
    """A name that becomes one folder: letters, digits, '.', '_', '-', not starting with a dot; else ConfigError."""
    if not SAFE_NAME.fullmatch(name or ""):
        raise ConfigError(f"{key}: a plain folder name (letters, digits, '.', '_', '-'; not starting with '.'), "
                          f"got {name!r}")


def check_range(key: str, value: float, lo: float | None = None, hi: float | None = None,
                lo_open: bool = False) -> None:
    """ConfigError naming `key` when value is outside [lo, hi] (or (lo, hi] with lo_open)."""
    bad = (lo is not None and (value <= lo if lo_open else value < lo)) or (hi is not None and value > hi)
    if bad:
        left = "(" if lo_open else "["
        raise ConfigError(f"{key}: must be in {left}{lo if lo is not None else '-inf'}, "
                          f"{hi if hi is not None else 'inf'}], got {value}")
