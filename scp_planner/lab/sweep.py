"""Parameter sweeps: many solves, one :class:`pandas.DataFrame` row per case.

A sweep is either a *grid* over scenario parameters applied to a base problem
(every combination, last key varying fastest) or an explicit list of cases::

    >>> from scp_planner.lab.sweep import sweep
    >>> df = sweep({"beta": [0.01, 0.1, 1.0], "steps": [6, 8]}, base="baseline",
    ...            preset="tables2-5", workers=2)                     # doctest: +SKIP

Cases run on local processes by default (:class:`~concurrent.futures.ProcessPoolExecutor`);
any :class:`concurrent.futures.Executor` is accepted, e.g. a Dask cluster's
``distributed.Client(address).get_executor()``.  Rows come back in case order
whatever order the cases finish in, and a case that raises is recorded in its
own row (``status='error'``, ``error`` = the exception text); the others are kept.
With ``out=`` each row is written to a file as it finishes, and ``resume=True`` solves only
the cases missing from it (:mod:`scp_planner.lab.sweep_record`).

Grid keys (:data:`GRID_KEYS`): ``beta``, ``steps``, ``v_max``, ``margin``,
``points_per_segment``, ``collision_mode`` (problem parameters), ``scenario``,
``preset`` (the base, when it is a named scenario) and ``method``.
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import os
import sys
import time
import traceback
from collections.abc import Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace
from typing import Any

import numpy as np

from scp_planner import api
from scp_planner.lab.sweep_record import SweepRecord, jsonable
from scp_planner.methods import canonical_method, method_options
from scp_planner.model.problem import Problem
from scp_planner.model.scenarios import DEFAULT_PRESET, PRESETS, SCENARIOS, scenario
from scp_planner.progress import progress as progress_display
from scp_planner.validation import check_scp_options, check_slsqp_options

#: problem parameters a grid may vary, with their types
PROBLEM_KEYS: dict[str, type] = {
    "beta": float,
    "steps": int,
    "v_max": float,
    "margin": float,
    "points_per_segment": int,
    "collision_mode": str,
}
#: every key a grid (or a case dict) may hold
GRID_KEYS: dict[str, type] = {**PROBLEM_KEYS, "scenario": str, "preset": str, "method": str}
#: columns that depend on the machine's speed (everything else is reproducible)
TIMING_COLUMNS = ("solve_time_s", "case_wall_time_s")

_METRIC_KEYS = (
    "path_length", "peak_acceleration", "sum_acceleration", "max_speed", "max_speed_violation",
    "min_clearance_waypoints", "min_clearance_checked", "min_clearance_continuous", "step_cost", "accel_cost",
)


def grid_cases(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every combination of ``grid`` (key order kept, last key varying fastest).

    Raises
    ------
    ValueError
        Unknown key, or a key with no values.
    """
    if not isinstance(grid, Mapping) or not grid:
        raise ValueError("grid: expected a non-empty mapping of parameter -> list of values")
    keys = list(grid)
    values = []
    for k in keys:
        _check_key(k, "grid")
        v = grid[k]
        if isinstance(v, (str, bytes)) or not isinstance(v, Iterable):
            v = [v]
        v = list(v)
        if not v:
            raise ValueError(f"grid: {k}: no values")
        values.append(v)
    return [dict(zip(keys, combo)) for combo in itertools.product(*values)]


def _check_key(k: Any, where: str) -> None:
    if k not in GRID_KEYS:
        raise ValueError(f"{where}: {k}: unknown parameter (allowed: {', '.join(GRID_KEYS)})")


def apply_params(base: Problem, params: Mapping[str, Any]) -> Problem:
    """``base`` with the problem parameters of ``params`` replaced (validated)."""
    changes = {k: params[k] for k in ("beta", "steps", "v_max") if k in params}
    col = {}
    if "margin" in params:
        col["margin"] = params["margin"]
    if "points_per_segment" in params:
        col["points_per_segment"] = params["points_per_segment"]
    if "collision_mode" in params:
        col["mode"] = params["collision_mode"]
    if col:
        changes["collision"] = replace(base.collision, **col)
    return base.with_(**changes) if changes else base


def _base_problem(base: Problem | str, preset: str | None, params: Mapping[str, Any]) -> Problem:
    if isinstance(base, Problem):
        if "scenario" in params or "preset" in params or preset is not None:
            raise ValueError("scenario, preset: only apply when the base is a named scenario")
        return base
    return scenario(params.get("scenario", base), params.get("preset", preset or DEFAULT_PRESET))


def _case_problem(case: dict[str, Any]) -> Problem:
    """The problem of one case (``ValueError`` naming the field for a bad grid value)."""
    params = case["params"]
    if case.get("problem") is not None:
        pb = case["problem"]
        pb = pb if isinstance(pb, Problem) else Problem.from_dict(pb)
    else:
        pb = _base_problem(case["base"], case["preset"], params)
    return apply_params(pb, params)


def run_case(case: dict[str, Any]) -> dict[str, Any]:
    """Solve one case and return its row (never raises: errors go into the row).

    ``case`` holds ``index``, ``params`` (grid values), ``method``, ``options``
    and either ``problem`` (a :class:`Problem` or its dict) or ``base``/``preset``.
    Module-level so that process pools and Dask workers can pickle it.
    """
    t0 = time.perf_counter()
    params = dict(case["params"])
    row: dict[str, Any] = {"case": case["index"], **params}
    method = params.get("method", case["method"])
    row["method"] = method
    try:
        pb = _case_problem(case)
        row.update(_problem_columns(pb))
        res = api.solve(pb, method=method, **case["options"])
        row.update(_result_columns(res))
        row["error"] = ""
    except Exception as exc:  # one failing case must not lose the others
        row.update({"status": "error", "success": False, "message": f"{type(exc).__name__}: {exc}",
                    "error": "".join(traceback.format_exception_only(type(exc), exc)).strip()})
    row["case_wall_time_s"] = time.perf_counter() - t0
    return row


def _problem_columns(pb: Problem) -> dict[str, Any]:
    return {
        "p_beta": pb.beta, "p_steps": pb.steps, "p_v_max": pb.v_max, "p_margin": pb.collision.margin,
        "p_collision_mode": pb.collision.mode, "p_points_per_segment": pb.collision.points_per_segment,
        "p_n_obstacles": len(pb.obstacles),
    }


def _result_columns(res: Any) -> dict[str, Any]:
    """One result's columns; a result without an iterate (infeasible, solver error) gets NaN for its objective,
    metrics and KKT residuals: the guess's numbers are no result."""
    it = res.has_iterate
    nan = float("nan")
    d: dict[str, Any] = {
        "status": res.status.value, "success": bool(res.success), "message": res.message,
        "objective": float(res.objective) if it else nan,
    }
    for k in _METRIC_KEYS:
        v = res.metrics.get(k)
        d[k] = nan if v is None or not it else float(v)
    for prefix, rep in (("kkt", res.kkt), ("kkt_est", res.kkt_estimate)):
        for name in ("stationarity", "primal_feasibility", "dual_feasibility", "complementarity", "max_residual"):
            d[f"{prefix}_{name}"] = float(getattr(rep, name)) if rep is not None and it else nan
    d["kkt_multipliers"] = res.kkt.multiplier_source if res.kkt is not None and it else ""
    d["n_active"] = len(res.kkt.active_set) if res.kkt is not None and it else 0
    d["iterations"] = int(res.iterations)
    d["solve_time_s"] = float(res.solve_time)
    return d


def _check_options(method: str, options: Mapping[str, Any]) -> dict[str, Any]:
    """Validate the options as :func:`scp_planner.solve` would (``global_search=True`` included: then the
    search's own options too); returns the local method's options (the ones its value checks apply to)."""
    options = dict(options)
    gs = options.pop("global_search", False)
    if not isinstance(gs, (bool, np.bool_)):
        raise ValueError(f"global_search: expected True or False, got {gs!r}")
    if gs:
        from scp_planner.search.global_search import check_global_options  # heavy (loads cvxpy): only when asked

        return check_global_options(method, options)
    allowed = method_options(method)
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise ValueError(f"{unknown[0]}: unknown option for method {method!r} (allowed: {', '.join(sorted(allowed))})")
    return options


def build_cases(
    problems_or_grid: Mapping[str, Sequence[Any]] | Sequence[Problem | Mapping[str, Any]],
    *,
    method: str = "scp",
    base: Problem | str = "baseline",
    preset: str | None = None,
    options: Mapping[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """The case list of :func:`sweep` (validated before anything is solved)."""
    options = dict(options or {})
    _check_base(base, preset)
    entries = _entries(problems_or_grid)
    cases = []
    methods = set()
    for i, e in enumerate(entries):
        case = _entry_case(i, e, method=method, options=options, base=base, preset=preset)
        methods.add(case["params"].get("method", method))
        cases.append(case)
    local = {m: _check_options(m, options) for m in sorted(methods)}
    _check_case_values(cases, local)
    return cases


def _check_base(base: Any, preset: str | None) -> None:
    if isinstance(base, str) and base not in SCENARIOS:
        raise ValueError(f"base: unknown scenario {base!r} (choose from {', '.join(SCENARIOS)})")
    if not isinstance(base, (str, Problem)):
        raise ValueError(f"base: expected a Problem or a scenario name, got {type(base).__name__}")
    if preset is not None and preset not in PRESETS:
        raise ValueError(f"preset: unknown name {preset!r} (choose from {', '.join(PRESETS)})")


def _entries(problems_or_grid: Any) -> list[Any]:
    """The grid's combinations, or the explicit list's items."""
    if isinstance(problems_or_grid, Mapping):
        return grid_cases(problems_or_grid)
    if isinstance(problems_or_grid, Sequence) and not isinstance(problems_or_grid, (str, bytes)):
        entries = list(problems_or_grid)
        if not entries:
            raise ValueError("problems: empty list")
        return entries
    raise ValueError("problems_or_grid: expected a grid mapping or a list of problems")


def _entry_case(i: int, e: Any, *, method: str, options: dict[str, Any], base: Problem | str,
                preset: str | None) -> dict[str, Any]:
    """Case ``i`` of the list (its keys, names and method checked)."""
    if isinstance(e, Problem):
        params: dict[str, Any] = {}
        problem: Any = e
    elif isinstance(e, Mapping):
        for k in e:
            _check_key(k, f"cases[{i}]")
        params, problem = dict(e), None
    else:
        raise ValueError(f"cases[{i}]: expected a Problem or a dict of parameters, got {type(e).__name__}")
    for k in ("scenario", "preset"):
        allowed = SCENARIOS if k == "scenario" else PRESETS
        if k in params and params[k] not in allowed:
            raise ValueError(f"{k}: unknown name {params[k]!r} (choose from {', '.join(allowed)})")
    method = canonical_method(method)
    if "method" in params:
        params["method"] = canonical_method(params["method"])  # any case, as for solve()
    return {"index": i, "params": params, "method": method, "options": options,
            "problem": problem, "base": base, "preset": preset}


def _check_case_values(cases: list[dict[str, Any]], local: dict[str, dict[str, Any]]) -> None:
    """Every case's problem and the options' values: a bad grid value (beta = -1, steps = 0) or option value
    (max_iterations = 0) is bad input, not a failed case."""
    checked: set[tuple] = set()
    for c in cases:
        try:
            pb = _case_problem(c)
        except ValueError as exc:
            raise ValueError(f"{exc} (sweep case {c['index']}: {c['params'] or 'the base problem'})") from None
        m = c["params"].get("method", c["method"])
        key = (m, pb.steps)  # what an option's validity can depend on (an array guess's shape)
        if key not in checked:
            try:
                (check_scp_options if m == "scp" else check_slsqp_options)(pb, local[m])
            except ValueError as exc:
                raise ValueError(f"{exc} (sweep case {c['index']}: {c['params'] or 'the base problem'})") from None
            checked.add(key)


def sweep(
    problems_or_grid: Mapping[str, Sequence[Any]] | Sequence[Problem | Mapping[str, Any]],
    method: str = "scp", executor: Executor | None = None, workers: int | None = None, progress: bool = True,
    *, base: Problem | str = "baseline", preset: str | None = None, out: str | os.PathLike | None = None,
    resume: bool = False, retries: int = 2, **solve_options: Any,
) -> Any:
    """Solve every case of a grid or list and return one row per case (a ``pandas.DataFrame`` in case order).

    ``problems_or_grid`` is a grid ``{"beta": [...], "steps": [...]}`` over :data:`GRID_KEYS` applied to ``base``
    (a :class:`Problem` or a scenario name, with ``preset``), or a list of :class:`Problem` objects or dicts of grid
    keys.  ``method`` is every case's (a ``method`` grid key overrides it); ``solve_options`` go to
    :func:`scp_planner.solve` for every case (validated first).

    Where: ``executor`` (e.g. ``distributed.Client(...).get_executor()``; used, not shut down), else a local
    process pool of ``workers`` (default ``min(cpu count, cases)``; ``1``: this process).  ``progress``: on
    stderr (a bar on a terminal, plain lines in a log).

    ``out``: write the rows there as they finish (CSV; JSON lines for a ``.jsonl`` name), each flushed at once,
    with the sweep's definition in ``out + '.sweep.json'``; when all are done the file is rewritten in case
    order, so a killed sweep loses only the cases in flight.  ``resume``: keep the rows already in ``out`` and
    solve only the missing ones (a record of a different sweep is a ``ValueError`` naming what differs).
    ``retries``: more submissions of a case whose worker fails (not of a solve that raises: that is its row's
    ``error``); a case that fails every attempt gets an ``error`` row.

    The columns: ``case``, the grid parameters, ``method``, the solved problem's parameters (``p_*``),
    ``status``, ``success``, ``message``, ``objective``, the metrics, KKT residuals (``kkt_*``; ``kkt_est_*``
    estimated), ``n_active``, ``iterations``, ``solve_time_s``, ``case_wall_time_s`` and ``error``.  A bad grid,
    base, preset, method or option is a ``ValueError`` before anything is solved.
    """
    import pandas as pd  # slow to import: only when a sweep runs

    _check_runner(workers, executor)
    _check_record_args(out, resume, retries)
    cases = build_cases(problems_or_grid, method=method, base=base, preset=preset, options=solve_options)
    record = _open_record(out, resume, cases, method=method, base=base, preset=preset, options=solve_options)
    rows: list[dict[str, Any] | None] = [None] * len(cases)
    for r in record.rows if record is not None else ():
        rows[r["case"]] = r
    _solve_missing(cases, rows, record, executor, workers, retries, progress)
    df = _frame(pd, rows)
    if record is not None:
        record.finish(df, rows)  # type: ignore[arg-type]
    return df


def _solve_missing(cases: list[dict], rows: list, record: Any, executor: Any, workers: Any, retries: int,
                   progress: bool) -> None:
    """Solve the cases without a row, each row stored (and written to ``record``) as it finishes."""
    todo = [c for c in cases if rows[c["index"]] is None]
    bar = progress_display(len(cases), "sweep", unit="case", stream=sys.stderr, quiet=not progress,
                           initial=len(cases) - len(todo))
    try:
        with contextlib.closing(_finished_rows(todo, executor, workers, retries)) as finished:
            for row in finished:
                rows[row["case"]] = row
                if record is not None:
                    record.write(row)
                bar.update(1)
    finally:
        bar.close()
        if record is not None:
            record.close()


def _check_runner(workers: Any, executor: Any) -> None:
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ValueError(f"workers: must be a positive integer, got {workers!r}")
    if executor is not None and not isinstance(executor, Executor):
        raise ValueError(f"executor: expected a concurrent.futures.Executor, got {type(executor).__name__}")


def _finished_rows(cases: list[dict[str, Any]], executor: Executor | None, workers: int | None,
                   retries: int) -> Iterator[dict[str, Any]]:
    """Every case's row as it finishes: in this process, or on ``executor`` / a local process pool.

    A future that fails (the worker died, the task could not be pickled) is submitted again, at most
    ``retries`` times; then the case gets an ``error`` row.  A broken local pool is replaced.
    """
    if executor is None and (workers == 1 or len(cases) == 1):
        for c in cases:
            yield run_case(c)
        return
    if not cases:
        return
    own = executor is None
    size = workers or min(os.cpu_count() or 1, len(cases))
    ex = ProcessPoolExecutor(max_workers=size) if own else executor
    attempts = dict.fromkeys((c["index"] for c in cases), 0)
    pending: dict[Future, dict[str, Any]] = {}

    def submit(c: dict[str, Any]) -> None:
        nonlocal ex
        attempts[c["index"]] += 1
        task = {**c, "attempt": attempts[c["index"]]}  # a new task, not Dask's cached (failed) one of equal args
        try:
            pending[ex.submit(run_case, task)] = c
        except BrokenProcessPool:
            if not own:
                raise
            ex.shutdown(wait=False, cancel_futures=True)
            ex = ProcessPoolExecutor(max_workers=size)
            pending[ex.submit(run_case, task)] = c

    try:
        for c in cases:
            submit(c)
        while pending:
            done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
            for fut in done:
                c = pending.pop(fut)
                exc = fut.exception()
                if exc is None:
                    yield fut.result()
                elif attempts[c["index"]] <= retries:
                    submit(c)
                else:
                    yield _failed_row(c, exc, attempts[c["index"]])
    finally:
        if own:
            ex.shutdown(wait=True, cancel_futures=True)


def _failed_row(case: dict[str, Any], exc: BaseException, attempts: int = 1) -> dict[str, Any]:
    text = "".join(traceback.format_exception_only(type(exc), exc)).strip()
    tries = f" (worker failed on all {attempts} attempts)" if attempts > 1 else ""
    return {"case": case["index"], **case["params"], "method": case["params"].get("method", case["method"]),
            "status": "error", "success": False, "message": f"{type(exc).__name__}: {exc}{tries}", "error": text}


def _frame(pd: Any, rows: list[dict[str, Any] | None]) -> Any:
    df = pd.DataFrame(rows)
    order = ["case", *[k for k in GRID_KEYS if k in df.columns and k != "method"], "method"]
    rest = [c for c in df.columns if c not in order and c != "error"]
    cols = order + rest + (["error"] if "error" in df.columns else [])
    df = df[cols]
    if "error" in df.columns:
        df["error"] = df["error"].fillna("")
    return df.reset_index(drop=True)


# ------------------------------------------------------------------------------------ the record on disk
#: every column a row may hold after ``case``, the grid parameters and ``method``, in row order, with its type
ROW_COLUMNS: dict[str, type] = {
    "p_beta": float, "p_steps": int, "p_v_max": float, "p_margin": float, "p_collision_mode": str,
    "p_points_per_segment": int, "p_n_obstacles": int,
    "status": str, "success": bool, "message": str, "objective": float, **dict.fromkeys(_METRIC_KEYS, float),
    **{f"{p}_{n}": float for p in ("kkt", "kkt_est")
       for n in ("stationarity", "primal_feasibility", "dual_feasibility", "complementarity", "max_residual")},
    "kkt_multipliers": str, "n_active": int, "iterations": int, "solve_time_s": float, "error": str,
    "case_wall_time_s": float,
}


def _check_record_args(out: Any, resume: Any, retries: Any) -> None:
    if out is not None and (not isinstance(out, (str, os.PathLike)) or not str(out).strip()):
        raise ValueError(f"out: expected a file name, got {out!r}")
    if out is not None and os.path.isdir(out):
        raise ValueError(f"out: {str(out)!r} is a directory (give a file name)")
    if not isinstance(resume, (bool, np.bool_)):
        raise ValueError(f"resume: expected True or False, got {resume!r}")
    if resume and out is None:
        raise ValueError("resume: needs out (the file of the sweep to resume)")
    if isinstance(retries, bool) or not isinstance(retries, (int, np.integer)) or not 0 <= retries <= 100:
        raise ValueError(f"retries: must be an integer in [0, 100], got {retries!r}")


def _open_record(out: Any, resume: bool, cases: list[dict[str, Any]], **definition: Any) -> SweepRecord | None:
    """The rows file of a sweep writing to ``out`` (its finished rows checked against ``cases``)."""
    if out is None:
        return None
    params = [k for k in GRID_KEYS if any(k in c["params"] for c in cases)]
    columns = {"case": int, **{k: GRID_KEYS[k] for k in params if k != "method"}, "method": str, **ROW_COLUMNS}
    try:
        record = SweepRecord(os.fspath(out), sweep_definition(cases, **definition), columns, params=params,
                             resume=resume)
    except OSError as exc:
        raise ValueError(f"out: cannot write {os.fspath(out)!r} ({exc.strerror or exc})") from None
    by_case: dict[int, dict[str, Any]] = {}
    for r in record.rows:
        i = r.get("case")
        if not isinstance(i, int) or not 0 <= i < len(cases):
            record.close()
            raise ValueError(f"resume: {os.fspath(out)!r} holds a row for case {i!r}, not one of this sweep's")
        want = cases[i]["params"]
        if any(r.get(k) != v for k, v in want.items()):
            record.close()
            raise ValueError(f"resume: {os.fspath(out)!r}: the row of case {i} has other parameters than the "
                             f"sweep's case {i} ({want})")
        by_case.setdefault(i, r)  # a case written twice: the first row stands
    record.rows = list(by_case.values())
    return record


def sweep_definition(cases: list[dict[str, Any]], *, method: str, base: Any, preset: str | None,
                     options: Mapping[str, Any]) -> dict[str, Any]:
    """What makes two sweeps the same (stored beside the rows, compared on resume): the method, base,
    preset, options and every case's parameters (an explicit problem by its content's hash)."""
    return {
        "method": method, "base": _problem_id(base), "preset": preset, "options": jsonable(dict(options)),
        "cases": [{"params": jsonable(c["params"]), **({"problem": _problem_id(c["problem"])}
                                                        if c.get("problem") is not None else {})}
                  for c in cases],
    }


def _problem_id(pb: Any) -> Any:
    if isinstance(pb, str):
        return pb
    pb = pb if isinstance(pb, Problem) else Problem.from_dict(pb)
    return "sha256:" + hashlib.sha256(pb.to_json(sort_keys=True).encode()).hexdigest()[:16]


def comparable(df: Any) -> Any:
    """``df`` without the timing columns (what two runs of one sweep must agree on)."""
    return df.drop(columns=[c for c in TIMING_COLUMNS if c in df.columns])


__all__ = ["GRID_KEYS", "PROBLEM_KEYS", "ROW_COLUMNS", "TIMING_COLUMNS", "apply_params", "build_cases",
           "comparable", "grid_cases", "run_case", "sweep", "sweep_definition"]
