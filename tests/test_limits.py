"""data_tools.limits: worker pools that end cleanly."""

import os
import subprocess
import sys
from pathlib import Path

_POOL_SCRIPT = """
import multiprocessing as mp
import os
import sys

from data_tools.limits import spawn_pool


def job(x):
    from tqdm import tqdm
    tqdm.get_lock()  # a spawned worker's lock, registered with the resource tracker
    return x


if __name__ == "__main__":
    if sys.argv[1] == "killed":  # the control: a lock whose process dies without its exit handlers
        lock = mp.get_context("spawn").Lock()
        print([0, 1, 2, 3], flush=True)
        os._exit(0)
    with spawn_pool(2) as p:
        print(sorted(p.imap_unordered(job, range(4))))
"""


def test_spawn_pool_workers_exit_cleanly(tmp_path):
    """Workers of spawn_pool run their exit handlers: no "leaked semaphore" warning (Pool's own `with` kills them)."""
    script = tmp_path / "pool.py"
    script.write_text(_POOL_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}

    def run(kind):
        r = subprocess.run([sys.executable, str(script), kind], capture_output=True, text=True, env=env, timeout=120)
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == "[0, 1, 2, 3]"
        return r.stderr

    assert "leaked semaphore" in run("killed")  # the warning is seen where a lock's process dies unclean
    assert "leaked semaphore" not in run("spawn_pool")
