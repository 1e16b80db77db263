"""Progress bars on standard error, without dependencies.

:func:`progress` returns a :class:`Progress`: a counter that redraws one line
on a stream (standard error by default) at most every ``interval`` seconds,
with the count, the rate and, when the total is known, a bar, the share done
and the time left. It draws only when enabled: by default when the stream is a
terminal, never with ``quiet=True``; ``enabled=True`` forces it on (logs,
tests). A disabled bar still counts, so a caller can use it unconditionally.

    with progress(total=len(jobs), desc="episodes", quiet=args.quiet) as bar:
        for job in jobs:
            run(job)
            bar.update()

    for item in progress(items, desc="sweep"):  # wraps an iterable
        ...

    bar = progress(total=n, desc="diagnosis")   # callback style
    fit(..., callback=bar.update)               # callback(k) adds k, callback() adds 1
    bar.close()
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import IO, Any

__all__ = ["Progress", "progress"]

#: Characters of the bar between its brackets.
BAR_WIDTH = 24


def _duration(seconds: float) -> str:
    """``m:ss`` (or ``h:mm:ss``) of a duration in seconds."""
    s = max(int(round(seconds)), 0)
    h, rest = divmod(s, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """A progress counter drawn as one line on ``stream`` (see the module docstring).

    Parameters
    ----------
    total
        Expected count (None: unknown; the line then shows the count and rate only).
    desc
        Label in front of the line.
    enabled
        Draw the line: None (default) when ``stream`` is a terminal, True always,
        False never.
    quiet
        Never draw (wins over ``enabled``).
    stream
        Where to draw (default: ``sys.stderr`` at construction).
    interval
        Least time [s] between two redraws (the last one, at :meth:`close`, always
        happens).
    iterable
        Items to yield when the object is iterated (see :func:`progress`).
    """

    def __init__(
        self,
        total: int | None = None,
        desc: str = "",
        enabled: bool | None = None,
        quiet: bool = False,
        stream: IO[str] | None = None,
        interval: float = 0.1,
        iterable: Iterable[Any] | None = None,
    ) -> None:
        self.stream = sys.stderr if stream is None else stream
        if enabled is None:
            isatty = getattr(self.stream, "isatty", None)
            enabled = bool(isatty()) if callable(isatty) else False
        self.enabled = bool(enabled) and not quiet
        self.total = None if total is None else int(total)
        self.desc = desc
        self.postfix = ""
        self.n = 0
        self.interval = float(interval)
        self.closed = False
        self._iterable = iterable
        self._start = time.monotonic()
        self._last_draw = -float("inf")
        self._width = 0  # length of the last line drawn, to blank its tail
        self._draw(force=True)

    # ----------------------------------------------------------- counting
    def update(self, n: int = 1) -> None:
        """Add ``n`` to the count (redraws if ``interval`` has passed)."""
        self.n += int(n)
        self._draw()

    def set(self, n: int, total: int | None = None) -> None:
        """Set the count to ``n`` (and the total, if given): for ``callback(done, total)``."""
        self.n = int(n)
        if total is not None:
            self.total = int(total)
        self._draw()

    def set_postfix(self, text: str) -> None:
        """Text shown after the figures (the current item, a running metric)."""
        self.postfix = str(text)
        self._draw()

    def write(self, message: str) -> None:
        """Print ``message`` on its own line above the bar (plainly when disabled)."""
        if self.enabled:
            self.stream.write("\r" + " " * self._width + "\r")
        self.stream.write(message.rstrip("\n") + "\n")
        self._width = 0
        self._draw(force=True)

    def close(self) -> None:
        """Draw the final line and end it with a newline (once)."""
        if self.closed:
            return
        self._draw(force=True)
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
        self.closed = True

    # ------------------------------------------------------------ drawing
    def line(self) -> str:
        """The line as drawn now (without the carriage return)."""
        elapsed = time.monotonic() - self._start
        rate = self.n / elapsed if elapsed > 0 else 0.0
        head = f"{self.desc}: " if self.desc else ""
        if self.total:
            frac = min(self.n / self.total, 1.0)
            fill = int(frac * BAR_WIDTH)
            bar = "#" * fill + "-" * (BAR_WIDTH - fill)
            left = (self.total - self.n) / rate if rate > 0 and self.n < self.total else 0.0
            text = (
                f"{head}{frac:4.0%} [{bar}] {self.n}/{self.total} "
                f"{_duration(elapsed)}<{_duration(left)} {rate:.3g}/s"
            )
        else:
            text = f"{head}{self.n} {_duration(elapsed)} {rate:.3g}/s"
        return f"{text} {self.postfix}" if self.postfix else text

    def _draw(self, force: bool = False) -> None:
        if not self.enabled or self.closed:
            return
        now = time.monotonic()
        if not force and now - self._last_draw < self.interval:
            return
        self._last_draw = now
        text = self.line()
        pad = max(self._width - len(text), 0)
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()
        self._width = len(text)

    # ------------------------------------------------------------ protocols
    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __iter__(self) -> Iterator[Any]:
        if self._iterable is None:
            raise TypeError("this Progress was made without an iterable")
        try:
            for item in self._iterable:
                yield item
                self.update()
        finally:
            self.close()


def progress(
    iterable: Iterable[Any] | int | None = None,
    desc: str = "",
    *,
    total: int | None = None,
    enabled: bool | None = None,
    quiet: bool = False,
    stream: IO[str] | None = None,
    interval: float = 0.1,
) -> Progress:
    """A :class:`Progress` over an iterable or a count (see the module docstring).

    ``iterable``: items to yield (the total is its ``len()`` where it has one), or
    an int, the total (as ``total=``). ``enabled``: None draws only when the stream
    is a terminal; ``quiet=True`` never draws.
    """
    items = None
    if isinstance(iterable, int) and not isinstance(iterable, bool):
        total = iterable if total is None else total
    elif iterable is not None:
        items = iterable
        if total is None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
    return Progress(total=total, desc=desc, enabled=enabled, quiet=quiet, stream=stream,
                    interval=interval, iterable=items)  # fmt: skip
