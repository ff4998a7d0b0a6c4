"""One progress display for the whole package: a tqdm bar on a terminal, plain lines in a log.

A tqdm bar redraws itself with ``\\r``; piped into a file or a CI log every redraw becomes
text.  :func:`progress` shows the bar only when the stream is a terminal and otherwise
prints one plain line (no ``\\r``) every ``every_percent`` percent or ``every_seconds``
seconds, and a last line on close::

    >>> from scp_planner.progress import progress
    >>> for case in progress(range(3), "sweep", unit="case", quiet=True):
    ...     pass

It also holds the round reporter of long solves (:func:`reporting`, :func:`report_round`): library calls stay
silent, and only ``with reporting():`` (what ``scp-planner solve`` does unless ``--quiet``) makes the SCP loop and
SLSQP report a line per round or iteration -- after ``delay`` seconds, a tqdm bar on a terminal, plain lines
otherwise, naming the run when restarts or a global search start the count again.

This module imports nothing from the package, so any layer may use it.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterable, Iterator
from contextvars import ContextVar
from typing import Any, TextIO


def is_terminal(stream: Any) -> bool:
    """Whether ``stream`` is an interactive terminal (``False`` for files, pipes and closed streams)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class Progress:
    """A counter shown as a tqdm bar (terminal) or as plain lines (anything else).

    The tqdm-like subset the package uses: :meth:`update`, :attr:`total` (may grow),
    :attr:`n`, :meth:`set_postfix_str`, :meth:`refresh`, :meth:`close`; also a context
    manager and, when built from an iterable, an iterator over it.
    """

    def __init__(self, iterable: Iterable[Any] | None = None, total: int | None = None, desc: str = "",
                 *, unit: str = "item", stream: TextIO | None = None, quiet: bool = False, initial: int = 0,
                 every_percent: float = 10.0, every_seconds: float = 10.0, bar: bool | None = None,
                 clock: Any = time.monotonic) -> None:
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
        self.iterable = iterable
        self.desc, self.unit, self.quiet = desc, unit, bool(quiet)
        self.stream = sys.stderr if stream is None else stream
        self.every_percent, self.every_seconds = float(every_percent), float(every_seconds)
        self._clock = clock
        self._t0 = self._last_time = clock()
        self._total = int(total or 0)
        self.n = int(initial)
        self._postfix = ""
        self._last_bucket = self._bucket()
        self._last_shown = (self.n, self._total)
        self._closed = False
        self._printed = False
        self._tqdm: Any = None
        use_bar = is_terminal(self.stream) if bar is None else bool(bar)
        if not self.quiet and use_bar:
            try:
                from tqdm import tqdm
            except ImportError:  # pragma: no cover - tqdm is a dependency; plain lines then
                tqdm = None
            if tqdm is not None:
                self._tqdm = tqdm(total=self._total or None, desc=desc, unit=unit, file=self.stream,
                                  initial=self.n, dynamic_ncols=True, leave=True)

    # ------------------------------------------------------------------ tqdm subset
    @property
    def total(self) -> int:
        return self._total

    @total.setter
    def total(self, value: int) -> None:
        self._total = int(value or 0)
        if self._tqdm is not None:
            self._tqdm.total = self._total or None
        b = self._bucket()
        if b < self._last_bucket:  # a grown total: count the percent steps from here
            self._last_bucket = b

    def update(self, n: int = 1) -> None:
        """Count ``n`` more done; a plain line when a percent step or the time interval is passed."""
        self.n += int(n)
        if self.quiet:
            return
        if self._tqdm is not None:
            self._tqdm.update(n)
            return
        b, now = self._bucket(), self._clock()
        if b > self._last_bucket or now - self._last_time >= self.every_seconds:
            self._line()
            self._last_bucket, self._last_time = max(b, self._last_bucket), now

    def set_postfix_str(self, s: str) -> None:
        """A short note shown after the count (the current stage, say)."""
        self._postfix = str(s)
        if self._tqdm is not None and not self.quiet:
            self._tqdm.set_postfix_str(s)

    def refresh(self) -> None:
        if self._tqdm is not None and not self.quiet:
            self._tqdm.refresh()

    def close(self) -> None:
        """End the display: the bar stays on screen; in a log, a last line unless it was just printed."""
        if self._closed:
            return
        self._closed = True
        if self.quiet:
            return
        if self._tqdm is not None:
            self._tqdm.close()
        elif (self.n, self._total) != self._last_shown or not self._printed:
            self._line()

    # ------------------------------------------------------------------- protocol
    def __iter__(self) -> Iterator[Any]:
        if self.iterable is None:
            raise TypeError("progress: built from a total, not an iterable")
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -------------------------------------------------------------------- helpers
    def _bucket(self) -> int:
        if self._total <= 0 or self.every_percent <= 0:
            return 0
        return int(100.0 * self.n / self._total // self.every_percent)

    def _line(self) -> None:
        elapsed = self._clock() - self._t0
        unit = self.unit if self.n == 1 or not self.unit.isalpha() else f"{self.unit}s"
        count = f"{self.n}/{self._total} {unit}" if self._total > 0 else f"{self.n} {unit}"
        pct = f" ({100.0 * self.n / self._total:.0f}%)" if self._total > 0 else ""
        note = f" [{self._postfix}]" if self._postfix else ""
        head = f"{self.desc}: " if self.desc else ""
        try:
            print(f"{head}{count}{pct}, {elapsed:.1f} s{note}", file=self.stream, flush=True)
        except (OSError, ValueError):  # a closed or broken log must not end the work
            pass
        self._last_shown, self._printed = (self.n, self._total), True


def progress(iterable_or_total: Iterable[Any] | int | None = None, desc: str = "", *, unit: str = "item",
             stream: TextIO | None = None, quiet: bool = False, **kw: Any) -> Progress:
    """A :class:`Progress` over an iterable or for a count (``int``; ``None`` or ``0``: unknown yet).

    ``stream`` defaults to ``sys.stderr``; ``quiet=True`` shows nothing.  Further keywords:
    ``initial``, ``every_percent`` (default 10), ``every_seconds`` (default 10), ``bar``
    (force the tqdm bar on or off instead of asking the stream whether it is a terminal).
    """
    if isinstance(iterable_or_total, bool):
        raise ValueError("progress: expected an iterable or a count, got a bool")
    if iterable_or_total is None or isinstance(iterable_or_total, int):
        return Progress(None, iterable_or_total, desc, unit=unit, stream=stream, quiet=quiet, **kw)
    return Progress(iterable_or_total, None, desc, unit=unit, stream=stream, quiet=quiet, **kw)


__all__ = ["Progress", "is_terminal", "progress"]


#: the active reporter (``None``: rounds are not reported)
_REPORTER: ContextVar[Any] = ContextVar("scp_progress", default=None)


def report_round(iteration: int, merit: float, violation: float, *, step: str = "round", value: str = "merit") -> None:
    """Called by a solver after each round (SCP) or iteration (SLSQP: ``step="iteration"``, ``value="objective"``);
    a no-op unless a reporter is active."""
    rep = _REPORTER.get()
    if rep is not None:
        rep.round(iteration, merit, violation, step=step, value=value)


class Reporter:
    """Round reports on ``stream``: a tqdm bar on a terminal, plain lines otherwise (see the module)."""

    def __init__(self, stream: Any = None, *, delay: float = 2.0, every: float = 1.0, bar: bool | None = None):
        self.stream = sys.stderr if stream is None else stream
        self.delay, self.every = float(delay), float(every)
        self.bar_wanted = is_terminal(self.stream) if bar is None else bool(bar)
        self.t0 = time.perf_counter()
        self.last_line = -float("inf")
        self.run, self.prev_it, self.rounds = 1, 0, 0
        self.pending: str | None = None
        self.bar: Any = None

    def round(self, iteration: int, merit: float, violation: float, *, step: str = "round", value: str = "merit") -> None:
        if iteration <= self.prev_it:
            self.run += 1  # a restart or the next class: the round count starts again
        self.prev_it = iteration
        self.rounds += 1
        now = time.perf_counter()
        elapsed = now - self.t0
        where = f"run {self.run} {step} {iteration}" if self.run > 1 else f"{step} {iteration}"
        text = f"{where}: {value} {_num(merit, '.6g')}, violation {_num(violation, '.1e')}"
        if elapsed < self.delay:
            return
        if self.bar_wanted:
            self._bar_update(text)
        elif now - self.last_line >= self.every:
            self._line(f"{text}, elapsed {elapsed:.1f} s")
            self.last_line = now
            self.pending = None
        else:
            self.pending = f"{text}, elapsed {elapsed:.1f} s"

    def _bar_update(self, text: str) -> None:
        if self.bar is None:  # the package's one progress display (a tqdm bar here: a terminal)
            self.bar = Progress(None, None, "scp", unit="round", stream=self.stream, bar=True, initial=self.rounds - 1)
        self.bar.set_postfix_str(text)
        self.bar.update(1)

    def _line(self, text: str) -> None:
        try:
            print(f"scp-planner: {text}", file=self.stream, flush=True)
        except (OSError, ValueError):  # stderr gone: progress is not worth failing the solve for
            pass

    def close(self) -> None:
        """Finish the bar, or print the last round not yet printed."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        elif self.pending is not None:
            self._line(self.pending)
            self.pending = None


def _num(v: Any, spec: str) -> str:
    try:
        return format(float(v), spec)
    except (TypeError, ValueError):
        return "n/a"


@contextlib.contextmanager
def reporting(stream: Any = None, *, delay: float = 2.0, every: float = 1.0, bar: bool | None = None) -> Iterator[Reporter]:
    """Report the SCP rounds run inside the block (see :class:`Reporter` for the arguments)."""
    rep = Reporter(stream, delay=delay, every=every, bar=bar)
    token = _REPORTER.set(rep)
    try:
        yield rep
    finally:
        _REPORTER.reset(token)
        rep.close()


__all__ = ["Reporter", "report_round", "reporting"]
