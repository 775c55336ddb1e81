"""A progress line on stderr for the commands that go through a recording file by file (verify,
index, steps, export): redrawn at most twice a second, so 100,000 files cost nothing to show."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field


@dataclass
class Progress:
    label: str  # "verifying"
    unit: str = "files"
    every_s: float = 0.5
    _last: float = field(default=0.0, init=False)
    _shown: bool = field(default=False, init=False)

    def __call__(self, k: int, n: int) -> None:
        """The k-th of n done; the line is redrawn when `every_s` has passed, and at the last one."""
        now = time.monotonic()
        if k == n or now - self._last >= self.every_s:
            print(f"\r{self.label}: {k}/{n} {self.unit}", end="", file=sys.stderr, flush=True)
            self._last, self._shown = now, True
        if k == n:
            self.end_line()

    def end_line(self) -> None:
        """End the progress line (before a line of one's own, or at the end)."""
        if self._shown:
            print(file=sys.stderr, flush=True)
            self._shown = False
