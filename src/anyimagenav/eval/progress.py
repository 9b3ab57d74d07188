"""A dependency-free progress bar on stderr with the live success rate and errors."""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from typing import Any, TextIO

from anyimagenav.eval.records import STATUS_OK

__all__ = ["ProgressBar"]


def _fmt_time(seconds: float) -> str:
    seconds = max(0, int(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class ProgressBar:
    """``[#####.....] 12/40 SR 0.83 pos 0.12 m head 1.4 deg err 0 02:10<05:20``.

    On a terminal it redraws one line; otherwise (a log file, CI) it prints a line
    every ``total // 20`` episodes and at the end.

    Args:
        total: Number of episodes this run will execute.
        done: Episodes already finished (resumed), counted in the bar.
        stream: Where to draw; ``sys.stderr`` by default.
        enabled: ``False`` draws nothing.
        width: Bar width in characters.
    """

    def __init__(
        self,
        total: int,
        *,
        done: int = 0,
        stream: TextIO | None = None,
        enabled: bool = True,
        width: int = 24,
    ) -> None:
        self.total = int(total) + int(done)
        self.count = int(done)
        self._start_count = int(done)
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.width = width
        self.n_ok = 0
        self.n_success = 0.0
        self.n_errors = 0
        self._pos: list[float] = []
        self._head: list[float] = []
        self._t0 = time.monotonic()
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._every = max(1, (self.total - self.count) // 20)

    def update(self, record: Mapping[str, Any]) -> None:
        """Count one finished episode and redraw."""
        self.count += 1
        if record.get("status") == STATUS_OK:
            self.n_ok += 1
            m = record.get("metrics", {})
            self.n_success += float(m.get("success", 0.0) or 0.0)
            if m.get("eps_pos_m") is not None:
                self._pos.append(float(m["eps_pos_m"]))
            if m.get("eps_head_deg") is not None:
                self._head.append(float(m["eps_head_deg"]))
        else:
            self.n_errors += 1
        if self.enabled and (
            self._tty
            or self.count == self.total
            or (self.count - self._start_count) % self._every == 0
        ):
            self._draw()

    def line(self) -> str:
        """The current status line (without control characters)."""
        frac = self.count / self.total if self.total else 1.0
        filled = round(frac * self.width)
        bar = "#" * filled + "." * (self.width - filled)
        sr = f"{self.n_success / self.n_ok:.3f}" if self.n_ok else "-"
        pos = f"{sorted(self._pos)[len(self._pos) // 2]:.2f}" if self._pos else "-"
        head = f"{sorted(self._head)[len(self._head) // 2]:.1f}" if self._head else "-"
        elapsed = time.monotonic() - self._t0
        ran = self.count - self._start_count
        eta = elapsed / ran * (self.total - self.count) if ran else 0.0
        return (
            f"[{bar}] {self.count}/{self.total} SR {sr} med pos {pos} m head {head} deg "
            f"err {self.n_errors} {_fmt_time(elapsed)}<{_fmt_time(eta)}"
        )

    def _draw(self) -> None:
        if self._tty:
            self.stream.write("\r" + self.line() + "\x1b[K")
        else:
            self.stream.write(self.line() + "\n")
        self.stream.flush()

    def close(self) -> None:
        """Finish the line on a terminal."""
        if self.enabled and self._tty:
            self.stream.write("\n")
            self.stream.flush()
