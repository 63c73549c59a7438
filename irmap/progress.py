"""A small progress bar on stderr for long runs (one line per finished stage when stderr is
not a terminal)."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """Callable as ``progress(done, total, label)``; draws one bar per label, or a count
    with its rate while the total is unknown (``total=None``: a streamed log).

    On a terminal the bar is redrawn in place, at most ten times a second; elsewhere (CI,
    pipes) only the finished line of each label is written, so logs stay short.
    """

    def __init__(self, stream=None, enabled: bool = True, width: int = 30):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.width = width
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self._label = None
        self._start = self._drawn = 0.0

    def __call__(self, done: int, total: int | None, label: str) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if label != self._label:
            self._label, self._start, self._drawn = label, now, 0.0
        finished = total is not None and done >= total
        if not (finished or (self.tty and now - self._drawn >= 0.1)):
            return
        self._drawn = now
        if total is None:
            line = f"{label:<18} {done} ({done / max(now - self._start, 1e-9):.0f}/s)"
        else:
            fill = int(self.width * done / max(total, 1))
            line = f"{label:<18} [{'#' * fill}{'.' * (self.width - fill)}] {done}/{total}"
        if finished:
            self.stream.write(("\r" if self.tty else "") + f"{line} {now - self._start:.1f} s\n")
        else:
            self.stream.write("\r" + line)
        self.stream.flush()
