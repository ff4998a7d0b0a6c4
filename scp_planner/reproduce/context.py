"""Shared state of one reproduction run: a solve cache, a progress bar, the record.

Every experiment script asks :meth:`Context.solve` for its results, so a full
``scp-planner reproduce`` run solves each (problem, method, guess) once even
when several tables, figures and the report use it.
"""

from __future__ import annotations

import sys
import time
import warnings
from dataclasses import dataclass, field
from typing import Any

from scp_planner.api import solve
from scp_planner.model.problem import Problem
from scp_planner.progress import progress as progress_display
from scp_planner.verify.result import Result


@dataclass
class Context:
    """Cache, progress bar and run record shared by the experiment stages.

    Parameters
    ----------
    progress : bool
        Show progress on stderr (a bar on a terminal, plain lines in a log).
    options : dict
        Per-method solver options, e.g. ``{"scp": {"solver": "CLARABEL"}}``.
    """

    progress: bool = True
    options: dict[str, dict] = field(default_factory=dict)
    results: dict[str, Result] = field(default_factory=dict)
    labels: dict[str, dict] = field(default_factory=dict)
    stages: list[dict] = field(default_factory=list)
    analysis: dict[str, Any] = field(default_factory=dict)
    requests: int = 0  # solve requests, cache hits included (the progress bar counts these)
    _bar: Any = None
    _t0: float = field(default_factory=time.perf_counter)

    # ---------------------------------------------------------------- progress
    def expect(self, n: int, what: str = "") -> None:
        """Announce ``n`` more solves (grows the progress bar's total)."""
        if not self.progress:
            return
        if self._bar is None:
            self._bar = progress_display(0, "reproduce", unit="solve", stream=sys.stderr)
        self._bar.total += n
        if what:
            self._bar.set_postfix_str(what)
        self._bar.refresh()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.total = self._bar.n  # bisection lengths are estimated up front
            self._bar.refresh()
            self._bar.close()
            self._bar = None

    # ------------------------------------------------------------------- solve
    @staticmethod
    def key(problem: Problem, method: str, guess: str) -> str:
        return f"{method}|{guess}|{problem.to_json(sort_keys=True)}"

    def solve(self, problem: Problem, method: str, guess: str = "sine", **label: Any) -> Result:
        """Solve once (cached) and remember the result for the run record."""
        k = self.key(problem, method, guess)
        self.requests += 1
        if k not in self.results:
            opts = dict(self.options.get(method, {}))
            opts["guess"] = guess
            with warnings.catch_warnings():
                # solver chatter (e.g. CVXPY "solution may be inaccurate"): the status says what matters
                warnings.simplefilter("ignore")
                self.results[k] = solve(problem, method=method, **opts)
            self.labels[k] = {"method": method, "guess": guess, **label}
            if self._bar is not None:
                self._bar.update(1)
        else:
            if self._bar is not None:
                self._bar.update(1)
            if label and not self.labels[k].get("table"):
                self.labels[k].update(label)
        return self.results[k]

    # ------------------------------------------------------------------ record
    def stage(self, name: str, source: str, outputs: list[str], seconds: float) -> None:
        self.stages.append({"name": name, "source": source, "outputs": outputs, "seconds": seconds})

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self._t0
