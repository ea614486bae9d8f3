"""Where a study's time went: wall time and CPU-seconds per stage, exclusive of the stages nested inside it.

CPU-seconds are user + sys of this process and of its children once reaped (os.times), so a stage's
pool workers and side-by-side training processes count in the stage that started them: on a shared
host CPU-seconds are the budget, wall time depends on the neighbours.
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path


def cpu_seconds() -> float:
    """User + sys seconds of this process and its reaped children so far."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def matmul_peak_gflops(dtype_name: str = "fp32", n: int = 2048, repeats: int = 10) -> float:
    """Best GFLOP/s of an n x n torch.matmul on this process's threads, fp32 or bf16: the sitting's machine speed."""
    import torch

    dtype = {"fp32": torch.float32, "bf16": torch.bfloat16}[dtype_name]
    a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
    torch.matmul(a, b)
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        torch.matmul(a, b)
        best = max(best, 2 * n ** 3 / (time.perf_counter() - t0) / 1e9)
    return best


def cpu_ticks(path: str = "/proc/stat") -> tuple[int, int] | None:
    """(steal ticks, all ticks) of the host's CPUs so far, or None where /proc/stat is not there (not Linux)."""
    try:
        fields = Path(path).read_text().split("\n", 1)[0].split()
    except OSError:
        return None
    if len(fields) < 9 or fields[0] != "cpu":
        return None
    ticks = [int(x) for x in fields[1:]]
    return ticks[7], sum(ticks[:8])  # user nice system idle iowait irq softirq steal (guest counted in user)


def steal_share(start: tuple[int, int] | None, end: tuple[int, int] | None) -> float:
    """Share of CPU time the hypervisor took between two cpu_ticks readings (NaN without them)."""
    if not start or not end or end[1] <= start[1]:
        return float("nan")
    return (end[0] - start[0]) / (end[1] - start[1])


class StageTimer:
    """Accumulates wall and CPU seconds per stage name; a stage timed inside another is taken out of the outer one."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self.cpu_seconds: dict[str, float] = {}
        self._stack: list[list] = []

    @contextlib.contextmanager
    def __call__(self, stage: str):
        """Add the wall and CPU time spent inside, minus nested timed stages, to the stage's totals."""
        frame = [stage, time.perf_counter(), 0.0, cpu_seconds(), 0.0]
        self._stack.append(frame)
        try:
            yield
        finally:
            self._stack.pop()
            spent, cpu = time.perf_counter() - frame[1], cpu_seconds() - frame[3]
            self.seconds[stage] = self.seconds.get(stage, 0.0) + spent - frame[2]
            self.cpu_seconds[stage] = self.cpu_seconds.get(stage, 0.0) + cpu - frame[4]
            if self._stack:
                self._stack[-1][2] += spent
                self._stack[-1][4] += cpu

    def lines(self) -> list[str]:
        """The stage breakdown, longest first, with render and train stages summed too: wall s, CPU-s, CPU share."""
        total, total_cpu = sum(self.seconds.values()), sum(self.cpu_seconds.values())
        lines = [f"stage timings ({total:.0f} s wall, {total_cpu:.0f} CPU-s in all):"]

        def line(name, wall, cpu):
            return f"  {name:<40} {wall:8.1f} s {cpu:9.1f} CPU-s  {cpu / max(total_cpu, 1e-9):6.1%}"

        for group in ("render", "train"):
            keys = [k for k in self.seconds if k.startswith(group + " ")]
            if keys:
                lines.append(line(group + " (all)", sum(self.seconds[k] for k in keys),
                                  sum(self.cpu_seconds.get(k, 0.0) for k in keys)))
        for k, v in sorted(self.seconds.items(), key=lambda kv: -self.cpu_seconds.get(kv[0], 0.0)):
            lines.append(line(k, v, self.cpu_seconds.get(k, 0.0)))
        return lines

    def as_json(self) -> dict:
        """timings.json: every stage's wall seconds and CPU-seconds, and their totals."""
        return {"stages_s": self.seconds, "total_s": sum(self.seconds.values()),
                "stages_cpu_s": self.cpu_seconds, "total_cpu_s": sum(self.cpu_seconds.values())}
