"""One bound per resource, shared by every command: image pixels, dataset frames, sequence length, workers.

A request beyond a bound is refused before any work starts (or, for workers, trimmed to what can help),
so no input makes velnet build a structure that cannot fit in memory or run for hours unannounced.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os

# Input files: read only as regular files of at most these sizes (defined beside the reader, data_tools/config.py).
from .config import MAX_TABLE_INPUT_BYTES, MAX_TEXT_INPUT_BYTES  # noqa: F401

MAX_IMAGE_PIXELS = 40_000_000  # an image or video frame any command reads (a 45 Mpx photo is refused, not decoded)
MIN_IMAGE_SIDE_PX = 8  # and its shortest side: below it no network input or baseline window is meaningful
MAX_RENDER_PIXELS = 1024 * 1024  # one rendered frame
MAX_FRAMES = 2_000_000  # one dataset
MAX_SEQUENCE_S = 600.0  # one rendered sequence (its trajectory is tabulated every millisecond)
MAX_SPEED_MPS = 1000.0  # a speed label: faster than any camera velnet models (an airliner is ~250 m/s)
MAX_WORKERS = 256
BASELINE_MAX_SIDE_PX = 1280  # the classical baselines work at most at this long side (KITTI's 1242 fits)


def worker_count(requested: int, n_tasks: int) -> int:
    """Processes worth starting: the request, trimmed to the tasks and the machine's cores (at least 1)."""
    return max(1, min(int(requested), int(n_tasks), os.cpu_count() or 1))


@contextlib.contextmanager
def spawn_pool(processes: int, initializer=None):
    """A spawned multiprocessing Pool that, on a normal exit, lets its workers finish instead of killing them.

    Pool's own `with` terminates the workers (SIGTERM), so their exit handlers never run: a lock a worker
    made (tqdm makes one) stays registered with the resource tracker, which then warns of a "leaked
    semaphore" when velnet exits. close() and join() end them cleanly; on an error the pool is terminated.
    """
    pool = mp.get_context("spawn").Pool(processes, initializer=initializer)
    try:
        yield pool
    except BaseException:
        pool.terminate()
        raise
    else:
        pool.close()
    finally:
        pool.join()
