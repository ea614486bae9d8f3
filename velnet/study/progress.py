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
        self.bar = tqdm(total=round(sum(self.left.values())), unit="CPU-s", desc="velnet run", disable=not enabled,
                        dynamic_ncols=True, bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining} {postfix}")

    def stage(self, name: str) -> None:
        """Show the stage now running."""
        self.bar.set_postfix_str(name, refresh=True)

    def done(self, key: str) -> None:
        """Mark a projected stage finished (a key not in the projection moves nothing)."""
        n = self.left.pop(key, 0.0)
        if n:
            self.bar.update(min(round(n), self.bar.total - self.bar.n))

    def close(self) -> None:
        """Fill the bar (stages projected but skipped count as done) and close it."""
        self.bar.update(max(0, self.bar.total - self.bar.n))
        self.bar.close()
