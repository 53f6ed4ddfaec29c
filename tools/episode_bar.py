"""The episodes' progress bar of ``srmr learn`` and ``srmr run``: until the first episodes are done it says
that numba is compiling (kernels are cached on disk, so only a first run waits), and it counts its rate
and ETA from then on, not from a start that included the compiling."""

from __future__ import annotations

from tqdm import tqdm

__all__ = ["COMPILING", "EpisodeBar"]

COMPILING = "compiling (first run only, up to a minute)"


class EpisodeBar(tqdm):
    """tqdm over episodes whose first update ends the compiling: the bar then starts its clock afresh."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, postfix=COMPILING, **kwargs)
        self.compiling = not self.disable

    def update(self, n: float | None = 1) -> bool | None:
        if not (self.compiling and n):
            return super().update(n)
        self.compiling = False
        done = self.n + n
        self.reset()  # a fresh start time and rate averages, at zero episodes
        self.initial = self.n = self.last_print_n = done
        self.set_postfix_str("")  # refreshes the bar
        return True
