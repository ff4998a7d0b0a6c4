"""One result type for every method."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from scp_planner.model.problem import Problem
from scp_planner.verify.kkt import KKTReport


class Status(str, Enum):
    """Outcome of a solve.  ``CONVERGED`` is only used for points that pass the
    independent feasibility and KKT checks at the tolerances stated in the result."""

    CONVERGED = "converged"
    INFEASIBLE = "infeasible"
    ITERATION_LIMIT = "iteration_limit"
    NOT_CONVERGED = "not_converged"
    SOLVER_ERROR = "solver_error"

    def __str__(self) -> str:  # pragma: no cover - trivial
        return self.value


#: statuses whose trajectory is no answer at all (a guess, or the point of a problem shown infeasible): reports
#: (JSON, :meth:`Result.summary`, sweep tables) give NaN for its objective, metrics and KKT residuals
NO_ITERATE = frozenset({Status.INFEASIBLE, Status.SOLVER_ERROR})


def exit_code(status: Status | str) -> int:
    """CLI exit code of a status: 0 converged, 1 any other result."""
    return 0 if Status(status) == Status.CONVERGED else 1


def demoted_message(message: str, why: str) -> str:
    """The message of a ``converged`` claim the independent check rejected: it starts with what the
    result *is* (never with the method's "converged: ..."), then says why and what the method reported."""
    return f"not converged: rejected by the independent check: {why} (the method reported: {message})"


def jsonable(x: Any) -> Any:
    """``x`` as plain JSON types: numpy scalars and arrays to Python, enums to their value, inf/nan to ``None``
    (strict JSON has no inf)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    if isinstance(x, Enum):
        return x.value
    return x


@dataclass
class Result:
    """Outcome of :func:`scp_planner.solve`.

    Attributes
    ----------
    method : str
        ``'slsqp'`` or ``'scp'`` (or another registered method).
    status : Status
        See :class:`Status`.
    message : str
        Human-readable explanation of the status.
    objective : float
        ``J(z)`` at the returned trajectory (NaN when there is none).
    trajectory : ndarray, shape (T+1, 2) -- a team: (R, T+1, 2)
        Returned waypoints (the last iterate when not converged).
    metrics : dict
        :func:`scp_planner.verify.metrics.compute_metrics` of the trajectory.
    kkt : KKTReport or None
        Certificate with the method's own multipliers when it has them, else estimated; for a
        ``converged`` result, the better (smaller ``max_residual``) of that and ``kkt_estimate``
        (``kkt.multiplier_source`` says which).
    kkt_estimate : KKTReport or None
        Certificate with independently estimated multipliers.
    iterations : int
        Outer iterations (SLSQP: major iterations).
    solve_time : float
        Wall time in seconds.
    history : list of dict
        Per-iteration records (documented by each method).
    tolerances : dict
        The tolerances the status was judged against.
    info : dict
        Method-specific details (solver, settings, approximation notes, certificates).
    problem : Problem
        The problem that was solved.

    ``success`` is ``status == converged``; ``exit_code`` is the CLI's (0 converged, else 1).

    scipy's names (:class:`scipy.optimize.OptimizeResult`) mean the same here: ``x`` is the flat decision
    vector ``problem.pack(trajectory)`` (``[x_0..x_T, y_0..y_T]``, what ``scipy.optimize.minimize`` on
    :class:`~scp_planner.nlp.program.NLP` works on; ``trajectory`` is the same point as waypoints), ``fun``
    the objective there, ``nit`` the iterations, ``success`` and ``message`` as above.  ``status`` stays a
    :class:`Status` (scipy's is an integer code).  ``solve_time_s`` is ``solve_time`` under its JSON name.

    ``has_iterate`` is False for ``infeasible`` and ``solver_error``: the trajectory is then no answer (the
    guess, or a point of a problem shown infeasible), and the reports -- :meth:`to_dict` (JSON ``null``),
    :meth:`summary`, sweep tables -- give NaN for its objective, metrics and KKT residuals.  The attributes
    keep the point's own numbers.  ``iteration_limit`` and ``not_converged`` keep theirs everywhere: they
    are of the last iterate, and the status says what it is.
    """

    method: str
    status: Status
    message: str
    objective: float
    trajectory: np.ndarray
    metrics: dict
    kkt: KKTReport | None
    iterations: int
    solve_time: float
    problem: Problem
    kkt_estimate: KKTReport | None = None
    history: list[dict] = field(default_factory=list)
    tolerances: dict = field(default_factory=dict)
    info: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        return self.status == Status.CONVERGED

    @property
    def exit_code(self) -> int:
        return exit_code(self.status)

    @property
    def has_iterate(self) -> bool:
        """False when the trajectory is no answer (``infeasible``, ``solver_error``): see the class notes."""
        return self.status not in NO_ITERATE

    @property
    def x(self) -> np.ndarray:
        """scipy's name: the flat decision vector ``problem.pack(trajectory)``."""
        return self.problem.pack(self.trajectory)

    @property
    def fun(self) -> float:
        """scipy's name for :attr:`objective`."""
        return self.objective

    @property
    def nit(self) -> int:
        """scipy's name for :attr:`iterations`."""
        return self.iterations

    @property
    def solve_time_s(self) -> float:
        """:attr:`solve_time` (seconds) under the name the JSON and the tables use."""
        return self.solve_time

    #: the JSON key of :attr:`trajectory` (a team's result says ``trajectories``)
    trajectory_key = "trajectory"

    def to_dict(self) -> dict:
        """JSON-ready dict (the result schema).

        Without an iterate (:attr:`has_iterate`) the objective, every metric and the KKT reports are ``null``.
        Each multiplier list is written once: when ``kkt`` and ``kkt_estimate`` hold the same multipliers,
        ``kkt_estimate`` has the residuals only and ``"multipliers": "as kkt"``.
        """
        it = self.has_iterate
        kkt = self.kkt.to_dict() if self.kkt and it else None
        est = self.kkt_estimate.to_dict() if self.kkt_estimate and it else None
        if kkt is not None and est is not None and _same_multipliers(self.kkt, self.kkt_estimate):
            del est["lam"], est["mu"]
            est["multipliers"] = "as kkt"
        d = {
            "method": self.method,
            "status": self.status.value,
            "success": self.success,
            "message": self.message,
            "objective": self.objective if it else None,
            self.trajectory_key: self.trajectory,
            "metrics": self.metrics if it else blank_metrics(self.metrics),
            "kkt": kkt,
            "kkt_estimate": est,
            "iterations": self.iterations,
            "solve_time_s": self.solve_time,
            "history": self.history,
            "tolerances": self.tolerances,
            "info": self.info,
            "problem": self.problem.to_dict(),
        }
        return jsonable(d)

    def to_json(self, **kw: Any) -> str:
        return json.dumps(self.to_dict(), **kw)

    def summary(self) -> str:
        """A few lines for humans."""
        m = self.metrics
        k = self.kkt

        def f(v: Any, fmt: str = ".6g") -> str:
            return "n/a" if v is None else format(v, fmt)

        lines = [f"method {self.method}: {self.status.value} -- {self.message}"]
        if not self.has_iterate:  # the guess's numbers would read as a result: none are printed
            lines.append(f"  no solution ({self.status.value}): no objective or metrics")
        else:
            if not self.success:  # the numbers below are of a trajectory that is no solution: say which
                what = "the initial guess (no iteration ran)" if self.iterations == 0 else "the last iterate"
                lines.append(f"  not a solution: the numbers below are of {what}")
            lines += [
                f"  objective {f(self.objective, '.10g')}   path {f(m.get('path_length'), '.6f')} m   "
                f"peak accel {f(m.get('peak_acceleration'), '.4f')}   max speed {f(m.get('max_speed'), '.4f')}",
                f"  clearance: waypoints {f(m.get('min_clearance_waypoints'), '.4f')}  checked "
                f"{f(m.get('min_clearance_checked'), '.4f')}  continuous {f(m.get('min_clearance_continuous'), '.4f')} m",
            ]
            if k is not None:
                lines.append(kkt_line(k))
        lines.append(f"  iterations {self.iterations}   time {self.solve_time * 1e3:.1f} ms")
        return "\n".join(lines)

    @property
    def reported_objective(self) -> float:
        """:attr:`objective`, or NaN without an iterate (what reports print)."""
        return self.objective if self.has_iterate else float("nan")

    def __repr__(self) -> str:
        return (
            f"Result(method={self.method!r}, status={self.status.value!r}, objective={self.reported_objective:.10g}, "
            f"iterations={self.iterations})"
        )


def kkt_line(k: KKTReport) -> str:
    """The summary's KKT line."""
    return (f"  KKT: stationarity {k.stationarity:.2e}  primal {k.primal_feasibility:.2e}  "
            f"dual {k.dual_feasibility:.2e}  compl {k.complementarity:.2e}  ({k.multiplier_source})")


#: metric keys that are the problem's parameters, not numbers of the trajectory (kept when blanked)
_PARAMETER_KEYS = frozenset({"separation"})


def blank_metrics(metrics: Any) -> Any:
    """``metrics`` with every number of the trajectory replaced by ``None`` (the keys and nesting kept)."""
    if isinstance(metrics, dict):
        return {k: (v if k in _PARAMETER_KEYS else blank_metrics(v)) for k, v in metrics.items()}
    if isinstance(metrics, list) and metrics and all(isinstance(v, dict) for v in metrics):
        return [blank_metrics(v) for v in metrics]  # a team's per-robot metrics
    return None


def _same_multipliers(a: KKTReport, b: KKTReport) -> bool:
    """The two reports hold the same multipliers (often they are one report: the estimate was the better)."""
    return a is b or (np.array_equal(a.lam, b.lam, equal_nan=True) and np.array_equal(a.mu, b.mu, equal_nan=True))
