"""The run's progress on standard error: a bar per pass with the arcs done, the satellite-days
processed per minute and the time left when it is a terminal (``rich``); a plain line per
finished arc otherwise."""

from __future__ import annotations

import sys
import time as wallclock


class RunProgress:
    def __init__(self, enabled: bool = True, stream=None):
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.tty = enabled and self.stream.isatty()
        self.started = wallclock.perf_counter()
        self.total_days = 0.0  # each arc's days twice: its forward pass and its smoothing
        self.done_days = 0.0
        self.computed_days = 0.0
        self.forward_total = self.forward_done_count = 0
        self.smooth_total = self.smooth_done_count = 0
        self._live = None

    def __enter__(self) -> RunProgress:
        if self.tty:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

            self._live = Progress(
                TextColumn("{task.description:<9}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("arcs  {task.fields[rate]}"),
                console=Console(file=self.stream),
                transient=False,
            )
            self._forward = self._live.add_task("forward", total=0, rate="")
            self._smooth = self._live.add_task("smoothed", total=0, rate="")
            self._live.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._live is not None:
            self._live.stop()

    def add_work(self, days: float, forward_arcs: int, smooth_arcs: int) -> None:
        self.total_days += 2 * days
        self.forward_total += forward_arcs
        self.smooth_total += smooth_arcs
        self._refresh()

    def forward_done(self, days: float, outcome: str) -> None:
        """``outcome``: computed, unchanged or failed."""
        self.forward_done_count += 1
        self._step(days, outcome, "forward", self.forward_done_count, self.forward_total)

    def smooth_done(self, days: float, outcome: str) -> None:
        self.smooth_done_count += 1
        self._step(days, outcome, "smoothed", self.smooth_done_count, self.smooth_total)

    def no_smoothing(self, days: float, arcs: int) -> None:
        """Arcs that will not be smoothed in this run (their forward pass failed)."""
        self.smooth_total -= arcs
        self.done_days += days
        self._refresh()

    def _rate(self) -> str:
        minutes = (wallclock.perf_counter() - self.started) / 60.0
        if self.computed_days <= 0 or minutes <= 0:
            return ""
        rate = self.computed_days / minutes
        left = max(self.total_days - self.done_days, 0.0) / rate
        return f"{rate:.2f} satellite-days/min, about {_duration(left * 60)} left"

    def _step(self, days: float, outcome: str, phase: str, count: int, total: int) -> None:
        self.done_days += days
        if outcome == "computed":
            self.computed_days += days
        if not self.enabled:
            return
        if self._live is not None:
            self._refresh()
            return
        elapsed = wallclock.perf_counter() - self.started
        rate = self._rate()
        print(
            f"[{elapsed:6.1f} s] {phase} {count}/{total} arcs"
            + ("" if outcome == "computed" else f" ({outcome})")
            + (f", {rate}" if rate else ""),
            file=self.stream,
            flush=True,
        )

    def _refresh(self) -> None:
        if self._live is None:
            return
        rate = self._rate()
        self._live.update(
            self._forward, total=self.forward_total, completed=self.forward_done_count, rate=rate
        )
        self._live.update(
            self._smooth, total=self.smooth_total, completed=self.smooth_done_count, rate=rate
        )


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
