"""Progress of long jobs, one way everywhere: a tqdm bar with ETA on a terminal, plain periodic lines otherwise
(CI, logs, a pipe), nothing when quiet.

    with Progress(len(poses), "views", quiet=not progress) as bar:
        for pose in poses:
            ...
            bar.update(info=f"{fixes} fixes")

The lines (not a terminal) read ``views: 40/200 (20%), 3.1/s, elapsed 13 s, ETA 52 s, 31 fixes``: one at the
first step, then one every ``every_s`` seconds, and a last one at the end. Output goes to stderr by default, so
a command's results on stdout stay clean.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any, TextIO, TypeVar

__all__ = ["Progress", "track"]

T = TypeVar("T")


def _seconds(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


class Progress:
    """Counts steps of a job of ``total`` steps (None: unknown) and shows them (see the module docstring).

    ``tty``: force the terminal (True) or line (False) form; None asks ``stream.isatty()``.
    """

    def __init__(
        self,
        total: int | None,
        desc: str,
        *,
        quiet: bool = False,
        stream: TextIO | None = None,
        every_s: float = 10.0,
        tty: bool | None = None,
    ) -> None:
        if total is not None and total < 0:
            raise ValueError(f"total must be >= 0, got {total}")
        self.total = total
        self.desc = desc
        self.quiet = quiet
        self.stream = stream if stream is not None else sys.stderr
        self.every_s = float(every_s)
        self.n = 0
        self.info = ""
        self._t0 = time.perf_counter()
        self._last_line: float | None = None
        self._closed = False
        self._bar: Any = None
        if quiet:
            return
        is_tty = tty if tty is not None else bool(getattr(self.stream, "isatty", lambda: False)())
        if is_tty:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, file=self.stream, dynamic_ncols=True, leave=True)

    def set_total(self, total: int) -> None:
        """The job's size once known (or changed, as a time-limited training's epochs)."""
        self.total = int(total)
        if self._bar is not None:
            self._bar.total = self.total
            self._bar.refresh()

    def update(self, n: int = 1, info: str = "") -> None:
        """``n`` more steps done; ``info`` is shown after the counts (e.g. ``"31 fixes"``)."""
        self.n += n
        if info:
            self.info = info
        if self.quiet:
            return
        if self._bar is not None:
            if info:
                self._bar.set_postfix_str(info, refresh=False)
            self._bar.update(n)
            return
        now = time.perf_counter()
        if self._last_line is None or now - self._last_line >= self.every_s:
            self._line(now)

    def line(self) -> str:
        """The plain line for the current state."""
        elapsed = time.perf_counter() - self._t0
        rate = self.n / elapsed if elapsed > 0 else 0.0
        if self.total:
            parts = [f"{self.desc}: {self.n}/{self.total} ({100.0 * self.n / self.total:.0f}%)"]
        else:
            parts = [f"{self.desc}: {self.n}"]
        parts.append(f"{rate:.2f}/s" if rate < 10 else f"{rate:.0f}/s")
        parts.append(f"elapsed {_seconds(elapsed)}")
        if self.total and 0 < self.n < self.total and rate > 0:
            parts.append(f"ETA {_seconds((self.total - self.n) / rate)}")
        if self.info:
            parts.append(self.info)
        return ", ".join(parts)

    def _line(self, now: float) -> None:
        self._last_line = now
        print(self.line(), file=self.stream, flush=True)

    def close(self) -> None:
        """The last line (or the finished bar); idempotent."""
        if self._closed:
            return
        self._closed = True
        if self.quiet:
            return
        if self._bar is not None:
            self._bar.close()
        elif self.n and self._last_line is not None:
            self._line(time.perf_counter())

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def track(iterable: Iterable[T], desc: str, *, total: int | None = None, quiet: bool = False, **kw: Any) -> Iterator[T]:
    """``for x in track(items, "episodes"):`` — :class:`Progress` over an iterable (``total``: its length)."""
    if total is None:
        try:
            total = len(iterable)  # type: ignore[arg-type]
        except TypeError:
            total = None
    with Progress(total, desc, quiet=quiet, **kw) as bar:
        for item in iterable:
            yield item
            bar.update()
