"""Progress of long SCP runs: one report per round (round, merit, violation, elapsed) on stderr.

Library calls stay silent: the SCP loop reports a round only while a reporter is active, and only
``with reporting():`` (what ``scp-planner solve`` does unless ``--quiet``) makes one active.  A reporter waits
``delay`` seconds before its first report, so short runs print nothing; on a terminal it is a tqdm bar
(updated in place), otherwise -- piped, a log file -- plain lines, at most one per ``every`` seconds (no
carriage returns in logs).  With restarts or a global search the loop runs several times; a report names
the run when the round count starts again.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Iterator
from contextvars import ContextVar
from typing import Any

from scp_planner.progress import Progress, is_terminal

#: the active reporter (``None``: rounds are not reported)
_REPORTER: ContextVar[Any] = ContextVar("scp_progress", default=None)


def report_round(iteration: int, merit: float, violation: float) -> None:
    """Called by the SCP loop after each round; a no-op unless a reporter is active."""
    rep = _REPORTER.get()
    if rep is not None:
        rep.round(iteration, merit, violation)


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

    def round(self, iteration: int, merit: float, violation: float) -> None:
        if iteration <= self.prev_it:
            self.run += 1  # a restart or the next class: the round count starts again
        self.prev_it = iteration
        self.rounds += 1
        now = time.perf_counter()
        elapsed = now - self.t0
        where = f"run {self.run} round {iteration}" if self.run > 1 else f"round {iteration}"
        text = f"{where}: merit {_num(merit, '.6g')}, violation {_num(violation, '.1e')}"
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
