"""Which models train when: side by side in worker processes on a CPU, or one by one in this process."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import torch

from data_tools.limits import spawn_pool

from ..config import Config
from ..train import run_dir, train


def _train_job(cfg: Config, resume: bool, threads: int) -> str:
    """Train one model in a worker process on `threads` threads; returns its run name."""
    torch.set_num_threads(threads)
    train(cfg, resume=resume, progress=False)
    return cfg.train.name


def _star_train_job(args: tuple) -> str:
    """_train_job(*args), for Pool.imap_unordered."""
    return _train_job(*args)


def rounds(cfgs: list[Config], jobs: int) -> list[tuple[list[Config], int]]:
    """Full rounds of `jobs` models side by side, then the models left over sharing every thread."""
    full = len(cfgs) - len(cfgs) % jobs
    return [(group, n) for group, n in ((cfgs[:full], jobs), (cfgs[full:], len(cfgs) - full)) if group]


def train_side_by_side(cfgs: list[Config], jobs: int, progress: bool = True,
                       on_done: Callable[[str], None] | None = None) -> None:
    """Train (or resume) every config, `jobs` at a time, each in its own process on threads // jobs threads.

    On a 2-core machine two one-thread runs train 1.4x the images per second of one two-thread run
    (small 64 px batches keep two threads half idle). Models left over after full rounds share all
    the threads instead of leaving cores idle while one one-thread run finishes. on_done(run name) is
    called as each model finishes.
    """
    from tqdm import tqdm

    total = torch.get_num_threads()
    bar = tqdm(total=len(cfgs), desc="train models", disable=not progress, dynamic_ncols=True)
    for group, n in rounds(cfgs, jobs):
        args = [(c, (Path(run_dir(c)) / "last.pt").is_file(), max(1, total // n)) for c in group]
        with spawn_pool(n) as pool:
            for name in pool.imap_unordered(_star_train_job, args):
                bar.update(1)
                if on_done:
                    on_done(name)
    bar.close()
