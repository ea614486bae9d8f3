"""Where a study's time went: wall time per stage, exclusive of the stages nested inside it."""

from __future__ import annotations

import contextlib
import time


class StageTimer:
    """Accumulates seconds per stage name; a stage timed inside another is taken out of the outer one."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self._stack: list[list] = []

    @contextlib.contextmanager
    def __call__(self, stage: str):
        """Add the wall time spent inside, minus nested timed stages, to seconds[stage]."""
        frame = [stage, time.perf_counter(), 0.0]
        self._stack.append(frame)
        try:
            yield
        finally:
            self._stack.pop()
            spent = time.perf_counter() - frame[1]
            self.seconds[stage] = self.seconds.get(stage, 0.0) + spent - frame[2]
            if self._stack:
                self._stack[-1][2] += spent

    def lines(self) -> list[str]:
        """The stage breakdown, longest first, with render and train stages summed too."""
        total = sum(self.seconds.values())
        lines = [f"stage timings ({total:.0f} s in all):"]
        for group in ("render", "train"):
            t = sum(v for k, v in self.seconds.items() if k.startswith(group + " "))
            if t:
                lines.append(f"  {group + ' (all)':<40} {t:8.1f} s  {t / max(total, 1e-9):6.1%}")
        for k, v in sorted(self.seconds.items(), key=lambda kv: -kv[1]):
            lines.append(f"  {k:<40} {v:8.1f} s  {v / max(total, 1e-9):6.1%}")
        return lines

    def as_json(self) -> dict:
        """timings.json: every stage and the total, in seconds."""
        return {"stages_s": self.seconds, "total_s": sum(self.seconds.values())}
