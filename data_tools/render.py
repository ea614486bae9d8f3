"""Dataset rendering: frames (data_tools.exposure) written into atomic, resumable dataset folders, one process,
a worker pool or torchrun ranks.

A dataset is built in `OUT.partial/` (resumable: finished frames are kept) and renamed to OUT only when
complete; frame (s, i) depends only on (config, seed, s, i), so the output is identical whatever the worker
count, order or number of ranks.
"""

from __future__ import annotations

import io
import json
import os
import shutil
from pathlib import Path

import numpy as np
from PIL import Image

from .config import ConfigError
from .dataset import (
    LABEL_COLUMNS,
    OPTIONAL_LABEL_COLUMNS,
    PARTIAL_MARKER,
    check_output_dir,
    finish_dataset,
    open_partial,
)
from .exposure import RENDERER_VERSION, T0_S, assign_splits, render_frame, sequence_context
from .files import atomic_write_bytes, atomic_write_json, output_lock, read_json, sync_all
from .frame_model import SequenceContext
from .limits import spawn_pool, worker_count
from .motion_labels import MOTION_DIR, label_bytes, motion_labels
from .presets import RenderConfig, render_config_dict

# What other modules import from here: a frame and its sequence (data_tools.exposure), the dataset writer.
__all__ = ["LABEL_COLUMNS", "RENDERER_VERSION", "T0_S", "SequenceContext", "assign_splits", "one_thread_worker",
           "render_dataset", "render_distributed", "render_frame", "sequence_context", "summarise"]

def _version() -> str:
    """The installed velnet version (or 'dev')."""
    try:
        from importlib.metadata import version

        return version("velnet")
    except Exception:
        return "dev"


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"  # the empty IEND chunk every PNG ends with


def _png_bytes(img: np.ndarray) -> bytes:
    """Deterministic PNG encoding of a uint8 image."""
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG", optimize=False, compress_level=6)
    return buf.getvalue()


CLIPPED_KEY = "_clipped_share"  # a frame record's share of clipped pixels: read by _finalise, never a label
CLIPPED_WARN_SHARE = 0.5  # a frame at least this clipped is saturated; a render whose median frame is warns


# Worker state: one sequence context cached, since tasks arrive grouped by sequence.
_WORKER: dict = {}


def _render_task(args: tuple) -> list[dict]:
    """Render a run of frames of one sequence into the partial folder; return their label rows."""
    cfg, partial, seq, frames = args
    ctx = _WORKER.get("ctx")
    if ctx is None or _WORKER.get("key") != (cfg, seq):
        ctx = sequence_context(cfg, seq)
        _WORKER.update(ctx=ctx, key=(cfg, seq))
    rows = []
    for frame in frames:
        img, row = render_frame(cfg, ctx, frame)
        name = f"{seq:04d}_{frame:04d}"
        if cfg.motion_labels:  # before the image and the row: a frame is done when its row is there
            atomic_write_bytes(Path(partial) / MOTION_DIR / f"{name}.npy", label_bytes(motion_labels(cfg, ctx, frame)),
                               durable=False)
        # No fsync per file (two a frame, ~6 ms of waiting on this disk): the render syncs once before
        # its manifest (_finalise), and a resume checks every frame is whole (_frames_done).
        atomic_write_bytes(Path(partial) / "images" / f"{name}.png", _png_bytes(img), durable=False)
        # the share of pixels clipped at full scale, for the render's warning (kept out of labels.csv)
        row = {**row, CLIPPED_KEY: float((np.asarray(img) >= 255).any(axis=-1).mean())}
        atomic_write_json(Path(partial) / "rows" / f"{name}.json", row, durable=False)
        rows.append(row)
    return rows


def one_thread_worker() -> None:
    """Keep each worker on one thread (parallelism comes from the processes), and leave Ctrl-C to the parent.

    The parent stops the pool on an interrupt; workers that also caught it would each print a traceback.
    """
    import signal

    os.environ["OMP_NUM_THREADS"] = "1"
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def render_dataset(cfg: RenderConfig, out: str | os.PathLike, workers: int = 1, progress: bool = True,
                   reuse_complete: bool = False) -> dict:
    """Render a whole dataset to `out` (images/, labels.csv, manifest.json); returns the manifest.

    Work goes to `out.partial/` first; an interrupted render resumes from the frames
    already there, and `out` appears only when every file is written. Writers of the same
    `out` take turns (an OS lock); with `reuse_complete`, one that finds the dataset finished
    by another returns its manifest instead of refusing the folder. Under `torchrun` the
    sequences are shared out by rank (render_distributed).
    """
    out = Path(out)
    if workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")
    if int(os.environ.get("WORLD_SIZE", 1)) > 1:
        return render_distributed(cfg, out, workers, progress)
    with output_lock(out, progress=progress):
        if reuse_complete and (out / "manifest.json").is_file():
            return read_json(out / "manifest.json", "manifest")
        check_output_dir(out)
        partial = _open_render(cfg, out)
        _render_shard(cfg, partial, _frames_done(partial), workers, progress)
        return _finalise(cfg, render_config_dict(cfg), partial, out)


def _open_render(cfg: RenderConfig, out: Path) -> Path:
    """Make or take over `out.partial/` (resumed only when it holds this config) and stamp it; returns it."""
    partial = out.with_name(out.name + ".partial")
    cfg_dict = render_config_dict(cfg)

    def same_config(p: Path) -> bool:
        try:
            return read_json(p / "config.json", "render config") == cfg_dict
        except (OSError, ValueError):
            return False

    open_partial(partial, same_config)
    (partial / "images").mkdir(parents=True, exist_ok=True)
    (partial / "rows").mkdir(exist_ok=True)
    if cfg.motion_labels:
        (partial / MOTION_DIR).mkdir(exist_ok=True)
    atomic_write_json(partial / "config.json", cfg_dict)
    return partial


def _render_shard(cfg: RenderConfig, partial: Path, done: set[str], workers: int, progress: bool,
                  rank: int = 0, world: int = 1) -> None:
    """Render the frames not in `done` of the sequences s with s % world == rank into `partial`."""
    from tqdm import tqdm

    tasks = []
    chunk = 5
    mine = range(rank, cfg.n_sequences, world)
    for s in mine:
        todo = [f for f in range(cfg.frames_per_sequence) if f"{s:04d}_{f:04d}" not in done]
        for k in range(0, len(todo), chunk):
            tasks.append((cfg, str(partial), s, todo[k:k + chunk]))
    total = len(mine) * cfg.frames_per_sequence
    bar = tqdm(total=total, initial=total - sum(len(t[3]) for t in tasks), unit="frame", dynamic_ncols=True,
               desc=f"render {cfg.preset}" + (f" (rank {rank}/{world})" if world > 1 else ""), disable=not progress)
    workers = worker_count(workers, len(tasks))
    if workers == 1:
        for t in tasks:
            bar.update(len(_render_task(t)))
    else:
        # Each worker builds its own texture bank (~1.5 s): handing the parent's over through the pool's
        # initargs measured 10-20 % slower renders in the workers (4 interleaved runs of 450 dusk frames).
        with spawn_pool(workers, initializer=one_thread_worker) as pool:
            for rows in pool.imap_unordered(_render_task, tasks):
                bar.update(len(rows))
    bar.close()


def render_distributed(cfg: RenderConfig, out: Path, workers: int = 1, progress: bool = True) -> dict:
    """A render shared out under `torchrun`: every rank renders its sequences into one `.partial` folder.

    Rank 0 holds the output lock, opens (or resumes) the partial folder and, once every rank has
    passed the barrier after its shard, writes labels and manifest; the others wait on the barrier
    and return the manifest. A shared file system holds the folder; gloo carries the barriers. The
    result is byte-identical to a one-process render: frame i depends only on (seed, i).
    """
    import contextlib

    import torch.distributed as dist

    started = not dist.is_initialized()
    if started:
        dist.init_process_group("gloo")
    rank, world = dist.get_rank(), dist.get_world_size()
    partial = out.with_name(out.name + ".partial")
    try:
        with output_lock(out, progress=progress) if rank == 0 else contextlib.nullcontext():
            error = [None]
            if rank == 0:
                try:
                    check_output_dir(out)
                    _frames_done(_open_render(cfg, out))  # damaged frames removed before anyone reads the folder
                except ConfigError as exc:
                    error = [str(exc)]
            dist.broadcast_object_list(error, src=0)
            if error[0]:
                raise ConfigError(error[0])
            done = {p.stem for p in (partial / "rows").glob("*.json")}
            _render_shard(cfg, partial, done, workers, progress and rank == 0, rank, world)
            sync_all()  # this rank's frames on disk before rank 0 declares the dataset finished
            dist.barrier()
            if rank == 0:
                _finalise(cfg, render_config_dict(cfg), partial, out)
            dist.barrier()
        return read_json(out / "manifest.json", "manifest")
    finally:
        if started:
            dist.destroy_process_group()


def _frames_done(partial: Path) -> set[str]:
    """Frames of a resumed render whose row record parses and whose image is whole; the others are redone.

    A frame's image is written before its row record, each atomically, so a record without its
    image was not left by a crashed process; frames are not fsynced one by one, so after a power
    cut a file may be short: a record that does not parse, or a PNG without its closing IEND chunk,
    is removed with its partner and redrawn.
    """
    done = set()
    for rec in (partial / "rows").glob("*.json"):
        img = partial / "images" / f"{rec.stem}.png"
        labels = partial / "motion" / f"{rec.stem}.npy"
        try:
            ok = isinstance(json.loads(rec.read_text()), dict) and _png_is_whole(img)
            if ok and (partial / "motion").is_dir():
                np.load(labels, allow_pickle=False)  # a short .npy does not load
        except (OSError, ValueError):
            ok = False
        if ok:
            done.add(rec.stem)
        else:
            for p in (rec, img, labels):
                p.unlink(missing_ok=True)
    return done


def _png_is_whole(path: Path) -> bool:
    """Whether a file starts with the PNG signature and ends with the IEND chunk (a short write does not)."""
    with open(path, "rb") as f:
        head = f.read(8)
        f.seek(0, os.SEEK_END)
        if f.tell() < len(PNG_SIGNATURE) + len(PNG_END):
            return False
        f.seek(-len(PNG_END), os.SEEK_END)
        return head == PNG_SIGNATURE and f.read() == PNG_END


def _finalise(cfg: RenderConfig, cfg_dict: dict, partial: Path, out: Path) -> dict:
    """Write labels.csv and manifest.json into the partial folder, then rename it to `out`."""
    splits = assign_splits(cfg)
    rows = []
    for s in range(cfg.n_sequences):
        for f in range(cfg.frames_per_sequence):
            row = json.loads((partial / "rows" / f"{s:04d}_{f:04d}.json").read_text())
            row["split"] = splits[s]
            rows.append(row)
    # The records go before the sync: never written back, they cost nothing to delete (on this disk,
    # mounted with `discard`, deleting a file already on disk waited ~4 ms).
    shutil.rmtree(partial / "rows")
    (partial / "config.json").unlink()
    (partial / PARTIAL_MARKER).unlink()
    sync_all()  # the frames of every worker (one page cache) on disk before the manifest says they are there
    columns = LABEL_COLUMNS + [c for c in OPTIONAL_LABEL_COLUMNS if rows and c in rows[0]]
    clipped = [r.pop(CLIPPED_KEY, 0.0) for r in rows]
    warn = {}
    if rows and float(np.median(clipped)) >= CLIPPED_WARN_SHARE:
        warn = {"warnings": [f"the frames are saturated: the median frame has {100 * float(np.median(clipped)):.0f} % "
                             "of its pixels clipped at full scale (lower exposure_s or light_per_s)"]}
    return finish_dataset(partial, out, rows, columns, {
        "velnet_version": _version(), "renderer_version": RENDERER_VERSION, "source": "render",
        "preset": cfg.preset, "seed": cfg.seed, "config": cfg_dict, "n_sequences": cfg.n_sequences,
        "size": [cfg.width, cfg.height], **warn})


def summarise(manifest: dict, labels_csv: str | os.PathLike) -> str:
    """A few lines describing a dataset: frames, splits, speed and blur ranges."""
    import pandas as pd

    df = pd.read_csv(labels_csv)
    lines = [
        f"{manifest['n_frames']} frames in {manifest['n_sequences']} sequences "
        f"({', '.join(f'{k} {v}' for k, v in manifest['split_frames'].items())}), "
        f"{manifest['size'][0]}x{manifest['size'][1]} px, preset {manifest['preset']}",
        f"speed_mps    min {df.speed_mps.min():.2f}  mean {df.speed_mps.mean():.2f}  max {df.speed_mps.max():.2f}",
        f"blur_px_max  min {df.blur_px_max.min():.2f}  mean {df.blur_px_max.mean():.2f}  max {df.blur_px_max.max():.2f}",
        "scene_class  " + ", ".join(f"{k} {v}" for k, v in df.scene_class.value_counts().sort_index().items()),
    ]
    return "\n".join(lines)
