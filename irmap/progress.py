"""A small progress bar on stderr for long runs (one line per finished stage when stderr is
not a terminal)."""

from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """Callable as ``progress(done, total, label)``; draws one bar per label.

    On a terminal the bar is redrawn in place; elsewhere (CI, pipes) only the finished line
    of each label is written, so logs stay short.
    """

    def __init__(self, stream=None, enabled: bool = True, width: int = 30):
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.width = width
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self._label = None
        self._start = 0.0

    def __call__(self, done: int, total: int, label: str) -> None:
        if not self.enabled:
            return
        if label != self._label:
            self._label, self._start = label, time.perf_counter()
        fill = int(self.width * done / max(total, 1))
        line = f"{label:<18} [{'#' * fill}{'.' * (self.width - fill)}] {done}/{total}"
        if done >= total:
            self.stream.write(("\r" if self.tty else "") + f"{line} {time.perf_counter() - self._start:.1f} s\n")
        elif self.tty:
            self.stream.write("\r" + line)
        self.stream.flush()
