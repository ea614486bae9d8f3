"""One progress bar over a whole `velnet run`, paced by the plan's projected CPU-seconds of each stage."""

from __future__ import annotations


class RunBar:
    """A bar whose total is the projected CPU-seconds of the pending stages; a finished stage adds its projection.

    tqdm's rate is then projected CPU-seconds done per wall second, so its estimate of the time left
    corrects itself on a host faster or slower than the projection assumed.
    """

    def __init__(self, projected: dict[str, float], enabled: bool = True):
        from tqdm import tqdm

        self.left = {k: max(0.0, float(v)) for k, v in projected.items()}
        self.total = round(sum(self.left.values()))
        self.n = 0  # projected CPU-seconds of the stages done (kept here: a disabled tqdm counts nothing)
        self.enabled = enabled
        self.bar = tqdm(total=self.total, unit="CPU-s", desc="velnet run", disable=not enabled, dynamic_ncols=True,
                        bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining} {postfix}")

    def stage(self, name: str) -> None:
        """Show the stage now running."""
        self.bar.set_postfix_str(name, refresh=True)

    def done(self, key: str) -> None:
        """Mark a projected stage finished (a key not in the projection moves nothing)."""
        self._advance(round(self.left.pop(key, 0.0)))

    def _advance(self, n: int) -> None:
        """Move the bar n projected CPU-seconds on, never past its total."""
        n = max(0, min(n, self.total - self.n))
        self.n += n
        self.bar.update(n)

    def close(self, fill: bool = True) -> None:
        """Close the bar, filled (stages projected but skipped count as done) unless the run failed."""
        if fill:
            self._advance(self.total - self.n)
        self.bar.close()
