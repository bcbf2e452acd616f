"""A campaign progress bar on standard error: runs done, runs per second, time left."""

from __future__ import annotations

import sys
import time


def _clock(seconds: float) -> str:
    if seconds != seconds or seconds == float("inf"):  # NaN or unknown
        return "--:--"
    s = int(round(seconds))
    h, rem = divmod(s, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class CampaignProgress:
    """``name [#####-----] 420/1000 runs  6.1 runs/s  elapsed 01:09  left 01:35``.

    On a terminal the line is redrawn in place (at most every ``min_interval_s``); otherwise a
    line is printed every ``log_interval_s`` and at the end. The rate counts only the runs done
    in this session, from :meth:`start` (after the workers warmed up).
    """

    def __init__(
        self,
        label: str,
        total: int,
        already_done: int = 0,
        stream=None,
        enabled: bool = True,
        min_interval_s: float = 0.2,
        log_interval_s: float = 10.0,
    ):
        self.label = label
        self.total = total
        self.resumed = already_done
        self.done = already_done
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.min_interval_s = min_interval_s if self.tty else log_interval_s
        self._t0 = time.perf_counter()
        self._last = -1e9

    def start(self) -> None:
        self._t0 = time.perf_counter()
        self._last = -1e9
        self.show(force=True)

    @property
    def rate(self) -> float:
        elapsed = time.perf_counter() - self._t0
        n = self.done - self.resumed
        return n / elapsed if elapsed > 0 and n > 0 else 0.0

    def line(self) -> str:
        elapsed = time.perf_counter() - self._t0
        rate = self.rate
        left = (self.total - self.done) / rate if rate > 0 else float("nan")
        frac = self.done / self.total if self.total else 1.0
        width = 24
        filled = int(frac * width)
        bar = "#" * filled + "-" * (width - filled)
        resumed = f" ({self.resumed} resumed)" if self.resumed else ""
        return (
            f"{self.label} [{bar}] {self.done}/{self.total} runs{resumed}  {rate:.2f} runs/s  "
            f"elapsed {_clock(elapsed)}  left {_clock(left)}"
        )

    def note(self, text: str) -> None:
        """One line of what happens before the first run (``name: starting a local cluster of
        2 workers ...``): the seconds of starting and warming a cluster up otherwise show only
        a bar at 0 runs/s, or nothing."""
        if not self.enabled:
            return
        self.stream.write(("\r\033[K" if self.tty else "") + f"{self.label}: {text}\n")
        self.stream.flush()

    def update(self, n: int) -> None:
        self.done += n
        self.show(force=self.done >= self.total)

    def show(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < self.min_interval_s:
            return
        self._last = now
        if self.tty:
            self.stream.write("\r\033[K" + self.line())
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            self.stream.write("\n")
            self.stream.flush()
