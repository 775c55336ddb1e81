"""Progress on stderr for long commands (recording, verify, index, steps, export).

On a terminal one line is redrawn in place, at most twice a second; anywhere else (a log file, CI,
`nohup`) a carriage return does not redraw, so a full line is written at most every 10 seconds
instead of a run of redraws on one line. The last report is always shown and the line ended once.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field


@dataclass
class ProgressLine:
    every_s: float = 0.5  # redraws on a terminal
    log_every_s: float = 10.0  # lines elsewhere
    _last: float = field(default=-1e9, init=False)
    _open: bool = field(default=False, init=False)

    def show(self, text: str, last: bool = False) -> None:
        """Report `text` if the interval has passed (always when `last`; that ends the line)."""
        stream = sys.stderr
        tty = stream.isatty()
        now = time.monotonic()
        if not last and now - self._last < (self.every_s if tty else self.log_every_s):
            return
        self._last = now
        if tty:
            print(f"\r{text}", end="", file=stream, flush=True)
            self._open = True
            if last:
                self.end_line()
        else:
            print(text, file=stream, flush=True)

    def end_line(self) -> None:
        """End a redrawn line (before a line of one's own, or at the end)."""
        if self._open:
            print(file=sys.stderr, flush=True)
            self._open = False


@dataclass
class Progress:
    """`progress(k, n)`: "label: k/n unit" for commands that go through a recording file by file."""

    label: str  # "verifying"
    unit: str = "files"
    line: ProgressLine = field(default_factory=ProgressLine)

    def __call__(self, k: int, n: int) -> None:
        self.line.show(f"{self.label}: {k}/{n} {self.unit}", last=k == n)

    def end_line(self) -> None:
        self.line.end_line()
