"""Soak run: many seeded random scenes, every result audited independently.

Each case is a plain dict (``index``, ``seed``, ``methods``) handled by
:func:`run_case`, a small picklable function -- so the same cases can go through a
:class:`concurrent.futures.ProcessPoolExecutor` here or through any other sweep
runner.  A case never raises: an exception inside a solve becomes a row with
status ``exception`` (and is counted as a failure of the soak).

The scene of case ``i`` depends only on ``(seed, i)``, so results do not depend on
the number of workers or on the order in which cases finish.
"""

from __future__ import annotations

import csv
import math
import os
import time
import traceback
from collections import Counter
from collections.abc import Iterable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scp_planner import api
from scp_planner.model.problem import Obstacle, Problem
from scp_planner.verify.audit import audit

METHODS = ("scp", "slsqp")
_MODES = ("waypoints", "sampled", "continuous")
_BETAS = (0.0, 1e-3, 0.01, 0.1, 1.0, 10.0, 1e3)
#: v_max as a multiple of the straight-line speed |goal - start| / T (< 1 is infeasible)
_SPEED_FACTORS = (0.5, 0.9, 0.999, 1.01, 1.1, 1.5, 2.0, 3.0, 10.0)

CSV_FIELDS = (
    "index", "seed", "method", "status", "iterations", "objective", "solve_time_s", "steps", "obstacles",
    "moving", "mode", "points_per_segment", "margin", "beta", "v_max", "speed_factor", "viol_boundary",
    "viol_speed", "viol_keepout", "feasible", "kkt_ok", "false_success", "false_certificate", "certified",
    "message",
)


def random_problem(rng: np.random.Generator, *, max_obstacles: int = 8, max_steps: int = 40) -> tuple[Problem, float]:
    """A random valid scene and its speed factor.

    Start and goal uniform in [-10, 10]^2, T uniform in [2, ``max_steps``], 0..``max_obstacles``
    circles (radius 0.1..3, a quarter of them moving at up to 0.5 per step), every
    collision mode, beta and margin from fixed lists, ``v_max = factor * |goal - start| / T``
    with factor from 0.5 (certainly infeasible) to 10 (loose).  Obstacles that would
    contain the start (t=0) or the goal (t=T) are dropped.
    """
    start = rng.uniform(-10, 10, 2)
    goal = rng.uniform(-10, 10, 2)
    T = int(rng.integers(2, max_steps + 1))
    beta = float(rng.choice(_BETAS))
    mode = str(rng.choice(_MODES))
    k = int(rng.integers(1, 7)) if mode == "sampled" else 0
    margin = float(rng.choice((0.0, 0.05, 0.1, 0.3)))
    factor = float(rng.choice(_SPEED_FACTORS))
    dist = float(np.hypot(*(goal - start)))
    v_max = max(factor * dist / T, 1e-3)
    obstacles = []
    for _ in range(int(rng.integers(0, max_obstacles + 1))):
        c = rng.uniform(-10, 10, 2)
        r = float(rng.uniform(0.1, 3.0))
        vel = rng.uniform(-0.5, 0.5, 2) if rng.random() < 0.25 else np.zeros(2)
        if all(np.hypot(*(p - (c + vel * t))) >= r + margin + 1e-6 for p, t in ((start, 0.0), (goal, float(T)))):
            obstacles.append(Obstacle(center=tuple(c), radius=r, velocity=tuple(vel)))
    pb = Problem(start=tuple(start), goal=tuple(goal), steps=T, beta=beta, v_max=v_max, obstacles=tuple(obstacles),
                 collision={"mode": mode, "points_per_segment": k, "margin": margin})
    return pb, factor


def case_seed(seed: int, index: int) -> int:
    """The seed of case ``index`` of a soak seeded with ``seed`` (independent of worker count)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def run_case(case: dict) -> list[dict]:
    """Solve one seeded scene with each method and audit every result; never raises.

    Parameters
    ----------
    case : dict
        ``{"index": i, "seed": s, "methods": ["scp", "slsqp"]}`` (``seed`` is the case's own seed).

    Returns
    -------
    list of dict
        One row per method with the :data:`CSV_FIELDS`.
    """
    rows = []
    try:
        pb, factor = random_problem(np.random.default_rng(case["seed"]))
    except Exception as exc:  # a generator bug must show up as a row, not kill the soak
        return [{"index": case["index"], "seed": case["seed"], "method": m, "status": "exception",
                 "message": f"scene generation: {type(exc).__name__}: {exc}"} for m in case.get("methods", METHODS)]
    base = {
        "index": case["index"], "seed": case["seed"], "steps": pb.steps, "obstacles": len(pb.obstacles),
        "moving": sum(o.moving for o in pb.obstacles), "mode": pb.collision.mode,
        "points_per_segment": pb.collision.points_per_segment, "margin": pb.collision.margin, "beta": pb.beta,
        "v_max": pb.v_max, "speed_factor": factor,
    }
    for method in case.get("methods", METHODS):
        row = dict(base, method=method)
        t0 = time.perf_counter()
        try:
            res = api.solve(pb, method=method)
            row.update(audit(res))
            row.update({
                "status": res.status.value, "iterations": res.iterations, "objective": res.objective,
                "certified": "certificate" in res.info, "message": res.message[:200],
            })
        except Exception as exc:
            row.update({"status": "exception", "message": f"{type(exc).__name__}: {exc} | "
                        + traceback.format_exc(limit=3).replace("\n", " ")[-300:]})
        row["solve_time_s"] = time.perf_counter() - t0
        rows.append(row)
    return rows


@dataclass
class SoakSummary:
    """Counts of a soak run (see :func:`soak`)."""

    n: int
    seed: int
    rows: list[dict] = field(repr=False)
    wall_time_s: float = 0.0

    def counts(self, method: str) -> Counter:
        return Counter(r["status"] for r in self.rows if r["method"] == method)

    def failures(self) -> list[dict]:
        """Rows that fail the soak: exceptions, false successes, false certificates."""
        return [r for r in self.rows if r["status"] == "exception" or r.get("false_success") or r.get("false_certificate")]

    @property
    def ok(self) -> bool:
        return not self.failures()

    def table(self) -> str:
        """Status table per method, the failure counts and the SCP-vs-SLSQP comparison."""
        methods = sorted({r["method"] for r in self.rows}, key=lambda m: METHODS.index(m) if m in METHODS else 99)
        statuses = ["converged", "infeasible", "iteration_limit", "not_converged", "solver_error", "exception"]
        lines = [f"soak: {self.n} scenes, seed {self.seed}, {self.wall_time_s:.1f} s",
                 f"{'status':<18}" + "".join(f"{m:>10}" for m in methods)]
        for s in statuses:
            lines.append(f"{s:<18}" + "".join(f"{self.counts(m).get(s, 0):>10}" for m in methods))
        for label, key in (("false_success", "false_success"), ("false_certificate", "false_certificate")):
            lines.append(f"{label:<18}" + "".join(
                f"{sum(1 for r in self.rows if r['method'] == m and r.get(key)):>10}" for m in methods))
        lines.append(f"{'certified infeas.':<18}" + "".join(
            f"{sum(1 for r in self.rows if r['method'] == m and r.get('certified')):>10}" for m in methods))
        if {"scp", "slsqp"} <= set(methods):
            by = {}
            for r in self.rows:
                by.setdefault(r["index"], {})[r["method"]] = r
            both = [(d["scp"], d["slsqp"]) for d in by.values() if "scp" in d and "slsqp" in d
                    and d["scp"]["status"] == d["slsqp"]["status"] == "converged"]
            same = sum(1 for a, b in both if abs(a["objective"] - b["objective"]) <= 1e-6 * (1 + abs(b["objective"])))
            scp_better = sum(1 for a, b in both if a["objective"] < b["objective"] - 1e-6 * (1 + abs(b["objective"])))
            paired = [d for d in by.values() if "scp" in d and "slsqp" in d]
            only_scp = sum(1 for d in paired if d["scp"]["status"] == "converged" != d["slsqp"]["status"])
            only_sl = sum(1 for d in paired if d["slsqp"]["status"] == "converged" != d["scp"]["status"])
            lines.append(f"scenes solved by both methods: {len(paired)}")
            lines.append(f"both converged: {len(both)} (same objective to 1e-6: {same}, SCP lower: {scp_better}, "
                         f"SLSQP lower: {len(both) - same - scp_better}); only SCP converged: {only_scp}; "
                         f"only SLSQP converged: {only_sl}")
        t = {m: [r["solve_time_s"] for r in self.rows if r["method"] == m] for m in methods}
        lines.append("median solve time: " + ", ".join(f"{m} {1e3 * float(np.median(v)):.1f} ms" for m, v in t.items() if v))
        lines.append(f"failures (exceptions + false successes + false certificates): {len(self.failures())}")
        return "\n".join(lines)


def soak(n: int = 1000, seed: int = 0, *, workers: int = 1, methods: Sequence[str] = METHODS,
         out: str | None = None, progress: bool = False, slsqp_every: int = 1,
         executor: Executor | None = None) -> SoakSummary:
    """Solve ``n`` seeded random scenes with each method and audit every result.

    Parameters
    ----------
    n : int
        Number of scenes (1..1000000).
    seed : int
        Base seed; scene ``i`` uses :func:`case_seed` ``(seed, i)``.
    workers : int
        Processes (1 runs in this process).
    methods : sequence of str
        Any of ``'scp'``, ``'slsqp'``.
    out : str, optional
        Write one CSV row per (scene, method) here.
    progress : bool
        Print a progress line every 50 scenes.
    slsqp_every : int
        Run SLSQP (the slow dense reference) only on scenes whose index is a multiple of this.
    executor : concurrent.futures.Executor, optional
        Run the cases here instead (e.g. a Dask ``Client(...).get_executor()``, as for
        :func:`scp_planner.lab.sweep.sweep`); it is used, not shut down.

    Returns
    -------
    SoakSummary
    """
    methods = _check_soak_args(n, seed, workers, methods, slsqp_every, out)
    cases = [{"index": i, "seed": case_seed(seed, i),
              "methods": [m for m in methods if m != "slsqp" or i % slsqp_every == 0]} for i in range(int(n))]
    cases = [c for c in cases if c["methods"]]
    t0 = time.perf_counter()
    if executor is not None and not isinstance(executor, Executor):
        raise ValueError(f"executor: expected a concurrent.futures.Executor, got {type(executor).__name__}")
    rows = _collect(cases, int(workers), executor, progress, methods)
    summary = SoakSummary(n=int(n), seed=int(seed), rows=rows, wall_time_s=time.perf_counter() - t0)
    if out:
        write_csv(out, rows)
    return summary


def _check_soak_args(n: Any, seed: Any, workers: Any, methods: Sequence[str], slsqp_every: Any,
                     out: str | None) -> list[str]:
    """The arguments of :func:`soak` checked before anything is solved; returns ``methods`` as a list."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= 1_000_000:
        raise ValueError(f"n: must be an integer in [1, 1000000], got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: must be a non-negative integer, got {seed!r}")
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or not 1 <= workers <= 256:
        raise ValueError(f"workers: must be an integer in [1, 256], got {workers!r}")
    methods = list(methods)
    bad = [m for m in methods if m not in METHODS]
    if not methods or bad:
        raise ValueError(f"methods: choose from {', '.join(METHODS)}, got {methods!r}")
    if len(set(methods)) != len(methods):
        raise ValueError(f"methods: each method once, got {methods!r}")
    if isinstance(slsqp_every, bool) or not isinstance(slsqp_every, (int, np.integer)) or slsqp_every < 1:
        raise ValueError(f"slsqp_every: must be a positive integer, got {slsqp_every!r}")
    if out:  # a typo in the path must not cost the whole soak first
        d = os.path.dirname(os.path.abspath(out))
        if not os.path.isdir(d) or not os.access(d, os.W_OK):
            raise ValueError(f"out: directory {d!r} does not exist or is not writable")
    return methods


def _collect(cases: list[dict], workers: int, executor: Executor | None, progress: bool,
             methods: list[str]) -> list[dict]:
    """Every case's rows, sorted by scene and then by the order of ``methods``."""
    rows: list[dict] = []
    for j, case_rows in enumerate(_map(cases, workers, executor)):
        rows.extend(case_rows)
        if progress and (j + 1) % 50 == 0:
            print(f"  {j + 1}/{len(cases)} scenes", flush=True)
    rows.sort(key=lambda r: (r["index"], methods.index(r["method"]) if r["method"] in methods else 99))
    return rows


def _map(cases: list[dict], workers: int, executor: Executor | None = None) -> Iterable[list[dict]]:
    """Rows of every case, in completion order.  A worker that dies (native crash, killed)
    gives ``exception`` rows for its case instead of ending the soak."""
    if executor is None and workers == 1:
        yield from map(run_case, cases)
        return
    own = executor is None
    ex = ProcessPoolExecutor(max_workers=workers) if own else executor
    try:
        futures = {ex.submit(run_case, c): c for c in cases}
        for fut in as_completed(futures):
            c = futures[fut]
            try:
                yield fut.result()
            except Exception as exc:  # the worker itself failed
                yield [{"index": c["index"], "seed": c["seed"], "method": m, "status": "exception",
                        "solve_time_s": float("nan"), "message": f"worker failed: {type(exc).__name__}: {exc}"}
                       for m in c["methods"]]
    finally:
        if own:
            ex.shutdown(wait=True, cancel_futures=True)


def write_csv(path: str, rows: list[dict]) -> None:
    """One row per (scene, method); floats as repr so the file round-trips exactly."""
    try:
        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=CSV_FIELDS, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({k: (repr(v) if isinstance(v, float) and math.isfinite(v) else v) for k, v in r.items()})
    except OSError as exc:
        raise ValueError(f"--out: cannot write {path!r} ({exc.strerror or exc})") from None


_INT_FIELDS = {"index", "seed", "iterations", "steps", "obstacles", "moving", "points_per_segment"}
_FLOAT_FIELDS = {"objective", "solve_time_s", "margin", "beta", "v_max", "speed_factor", "viol_boundary", "viol_speed",
                 "viol_keepout"}
_BOOL_FIELDS = {"feasible", "kkt_ok", "false_success", "false_certificate", "certified"}


def read_csv(path: str) -> list[dict]:
    """Rows written by :func:`write_csv`, with their types restored."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            raw = list(csv.DictReader(fh))
    except OSError as exc:
        raise ValueError(f"csv: cannot read {path!r} ({exc.strerror or exc})") from None
    rows = []
    for r in raw:
        row: dict[str, Any] = {}
        for k, v in r.items():
            if v == "" or v is None:
                row[k] = None
            elif k in _INT_FIELDS:
                row[k] = int(v)
            elif k in _FLOAT_FIELDS:
                row[k] = float(v)
            elif k in _BOOL_FIELDS:
                row[k] = v == "True"
            else:
                row[k] = v
        rows.append(row)
    return rows


def summary_from_csv(paths: Sequence[str], seed: int = 0) -> SoakSummary:
    """One :class:`SoakSummary` over the rows of several soak CSVs (e.g. an SCP run and an SLSQP run)."""
    rows = [r for p in paths for r in read_csv(p)]
    return SoakSummary(n=len({r["index"] for r in rows}), seed=seed, rows=rows)
