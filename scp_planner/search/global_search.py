"""Global search over homotopy classes, with a certified lower bound and gap.

:func:`global_solve` (``solve(..., global_search=True)``, CLI ``solve --global``):

1. Certificates first: if ``T v_max < |goal - start|`` or ``T v_max < L`` (shortest
   collision-free path, :mod:`scp_planner.verify.bounds`) the result is ``infeasible``
   with ``info['certificate']`` and no solver runs.
2. Candidate guesses: the ``K`` shortest distinct homotopy classes of the tangent
   graph (:mod:`scp_planner.geometry.homotopy`), each resampled to ``T + 1`` waypoints, plus
   the paper's sine guess and the straight line (and, when the enumeration ran out of
   budget before any class, the shortest path by plain Dijkstra).
   In waypoints/sampled modes the bound disks are shrunk; when one vanishes
   (``v_max`` large against its radius) the tangent graph cannot tell the sides of
   that obstacle apart, so the ``K`` shortest classes of the *full* keep-out disks are
   candidates too (:func:`class_candidates`); one whose full-disk path is longer
   than ``T v_max`` is skipped (a heuristic, noted as such in the table: its guess
   breaks the speed limit).
3. Each class is solved with the local method, shortest guess path first.  A class
   is *pruned* (never solved) when ``L_c`` -- a certified lower bound on the length
   of any feasible path with the class's winding around the bound disks -- exceeds
   ``T v_max`` (it cannot be feasible) or ``L_c^2 / T`` is not below the best
   certified objective so far (it cannot beat it).  A class whose solve does not
   converge is retried (at most twice): from its guess with wedged waypoints (a
   waypoint pushed out of one disk into an overlapping one, where SCP stalls at a
   locally infeasible point) moved to the nearest point outside the union of the
   disks, then from the full-disk path of the same class.
4. The best ``converged`` (certified KKT) result is returned; its status is that
   result's status, so a global result is ``converged`` only when the best point
   is a certified KKT point.  ``info`` carries ``homotopy_class``, the table
   ``classes`` (every class tried or pruned), ``lower_bound`` = ``L^2 / T`` and the
   relative ``gap`` = ``(J - lower_bound) / J``.

Bounded work: ``K = max_classes`` (default ``min(16, 2 + 2 n)`` for ``n``
obstacles: linear in ``n``, at most 16, instead of the ``2^n`` side
assignments), each class enumeration stops after ``max_pops`` Dijkstra
pops, and at most ``2 K`` class solves (first guesses and retries together)
plus the 2 extra guesses run, whatever the number of obstacles.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from scp_planner.geometry.guesses import shortest_path_guess, sine_guess, straight_guess
from scp_planner.geometry.homotopy import guess_from_class, k_shortest_classes, obstacle_disks, trajectory_label
from scp_planner.geometry.tangent import bound_disks
from scp_planner.methods import local_solve, method_options
from scp_planner.model.budget import check_scp_memory, check_slsqp_memory, slsqp_fits
from scp_planner.model.problem import Problem
from scp_planner.nlp.program import NLP
from scp_planner.scp.polish import polish
from scp_planner.scp.restarts import late_start_guesses
from scp_planner.validation import boolean, integer_in
from scp_planner.verify.bounds import certificate_message, infeasibility_certificate, lower_bound
from scp_planner.verify.finalize import finalize
from scp_planner.verify.kkt import estimate_multipliers
from scp_planner.verify.result import Result, Status

#: the largest class cap a caller may ask for (each class costs a k-shortest-path extraction and up to two
#: local solves)
MAX_CLASSES = 1000


def check_max_classes(max_classes) -> int | None:
    """``max_classes`` as an int (None stays None), or ``ValueError`` naming the field."""
    if max_classes is None:
        return None
    integer_in("max_classes", max_classes, 0, MAX_CLASSES)
    return int(max_classes)


def default_max_classes(n_obstacles: int) -> int:
    """Class cap: ``min(16, 2 + 2 n)``."""
    return int(min(16, 2 + 2 * n_obstacles))


def _solve_one(problem: Problem, method: str, guess: np.ndarray, options: dict) -> Result:

    return local_solve(problem, method=method, guess=guess, **options)


def _certificate_result(problem: Problem, method: str, cert: dict, elapsed: float) -> Result:
    z = problem.pack(straight_guess(problem))
    msg = certificate_message(cert).replace("infeasible (certified)", f"infeasible (certified, {cert['kind']})", 1)
    res = finalize(problem, NLP(problem), z, method=method, raw_status=Status.INFEASIBLE, message=msg,
                   iterations=0, elapsed=elapsed, history=[], feas_tol=1e-9, kkt_tol=1e-8,
                   info={"global_search": True, "certificate": cert, "classes": [], "homotopy_class": None,
                         "lower_bound": math.inf, "gap": None})
    res.metrics.update({"lower_bound": math.inf, "gap": None})  # no feasible point: the bound is +inf
    return res


#: the global search's own options (the others go to the local method)
GLOBAL_OPTIONS = ("max_classes", "workers", "max_pops", "extra_guesses", "refine")


def _check_local_options(method: str, options: dict) -> None:
    """``ValueError`` naming an option that neither the search nor its local ``method`` takes (the message lists
    both, without ``guess``, which the search sets itself)."""

    local = method_options(method) - {"guess"}
    unknown = sorted(set(options) - local)
    if unknown:
        raise ValueError(f"{unknown[0]}: unknown option for the global search with method {method!r} (search options: "
                         f"{', '.join(GLOBAL_OPTIONS)}; {method} options: {', '.join(sorted(local))})")


def check_global_options(method: str, options: dict) -> dict:
    """Validate the options of a global search with local ``method`` (the search's own, in
    :data:`GLOBAL_OPTIONS`, and the local method's, without ``guess``) without solving anything; returns
    the local method's options.  :func:`global_solve` and :func:`scp_planner.lab.sweep.sweep` both use it."""
    options = dict(options)
    if "guess" in options:
        raise ValueError("guess: not allowed with global_search (the search generates its guesses)")
    own = {k: options.pop(k) for k in GLOBAL_OPTIONS if k in options}
    _check_local_options(method, options)
    check_max_classes(own.get("max_classes"))
    integer_in("workers", own.get("workers", 1), 1, 1024)
    integer_in("max_pops", own.get("max_pops", 50_000), 1, 10**9)
    boolean("extra_guesses", own.get("extra_guesses", True))
    boolean("refine", own.get("refine", True))
    return options


def global_solve(
    problem: Problem,
    method: str = "scp",
    *,
    max_classes: int | None = None,
    workers: int = 1,
    max_pops: int = 50_000,
    extra_guesses: bool = True,
    refine: bool = True,
    **options: Any,
) -> Result:
    """Solve every promising homotopy class and return the best certified point.

    Parameters
    ----------
    problem : Problem
    method : str
        Local method for each class (``'scp'`` or ``'slsqp'``).
    max_classes : int, optional
        Cap ``K`` on tangent-graph classes (default :func:`default_max_classes`).
    workers : int
        Processes for the local solves (1 = serial, which also prunes best).  With more, candidates are still
        solved here until the solves so far say the rest is long enough to pay the processes' start-up
        (:func:`processes_pay`); ``info['search']['parallel_from_candidate']`` says where the processes took
        over (None: never).
    max_pops : int
        Dijkstra budget of the class enumeration.
    extra_guesses : bool
        Also solve from the paper's sine guess and the straight line.
    refine : bool
        A class that stops at the iteration limit (nearly feasible, objective
        better than the best so far) is refined by :func:`refine_point` (serial mode).
    **options
        Passed to the local method (``guess`` is not allowed: the search makes them).

    Returns
    -------
    Result
        The best result (its own status); ``info`` holds ``homotopy_class``,
        ``classes``, ``lower_bound``, ``gap``, ``search``; ``metrics`` also
        gets ``lower_bound`` and ``gap``.
    """
    check_global_options(method, {**options, "max_classes": max_classes, "workers": workers, "max_pops": max_pops,
                                  "extra_guesses": extra_guesses, "refine": refine})
    max_classes = check_max_classes(max_classes)
    # before the class enumeration: every local solve is of this size
    (check_slsqp_memory if method == "slsqp" else check_scp_memory)(problem, options.get("memory_limit"))
    workers = int(workers)
    t0 = time.perf_counter()
    cert = infeasibility_certificate(problem)
    if cert is not None:
        return _certificate_result(problem, method, cert, time.perf_counter() - t0)
    K = default_max_classes(len(problem.obstacles)) if max_classes is None else max_classes
    lb, cands, enum = _candidates(problem, K, max_pops, extra_guesses, workers, t0)
    search = _Search(problem, method, options, K, refine)
    search.run(cands, workers)
    enum.stats["parallel_from_candidate"] = search.parallel_from  # None: every candidate solved in this process
    search.finish()
    return _global_result(problem, search, lb, enum, t0)


#: a worker process's start-up (importing the package and CVXPY, compiling its first layout), seconds
PROCESS_START_S = 1.5


def processes_pay(mean_solve_s: float, remaining: int, workers: int) -> bool:
    """Whether ``workers`` processes finish ``remaining`` solves of ``mean_solve_s`` each sooner than this process
    alone, counting each worker's start-up (:data:`PROCESS_START_S`)."""
    return remaining * mean_solve_s > PROCESS_START_S + remaining * mean_solve_s / workers


def _candidates(problem: Problem, K: int, max_pops: int, extra_guesses: bool, workers: int,
                t0: float) -> tuple[dict, list[dict], _Enumeration]:
    """The certified lower bound and the candidates: the classes (:func:`class_candidates`), then the extra guesses."""
    lb = lower_bound(problem)
    disks = bound_disks(problem)
    classes, stats = k_shortest_classes(problem, disks, K, max_pops=max_pops) if K > 0 else ([], {"pops": 0})
    t_enum = time.perf_counter() - t0

    cands = class_candidates(problem, disks, classes, K, max_pops=max_pops, lb_length=lb["length"])
    enum = _Enumeration(K, len(classes), len(cands), t_enum, workers, stats)
    if extra_guesses:
        cands += _extra_candidates(problem, no_class_candidate=not cands)
    return lb, cands, enum


def _plain_candidate(problem: Problem, source: str, P: np.ndarray) -> dict:
    """A candidate that is no tangent-graph class: no class length and no bound (pruned only as a duplicate)."""
    return {"source": source, "guess_label": trajectory_label(problem, P), "class_length": None,
            "class_lower_bound": None, "bound_length": None, "guess": P}


def _extra_candidates(problem: Problem, no_class_candidate: bool) -> list[dict]:
    """The straight line and the sine (and the plain shortest path when no class came out)."""
    extra = [("straight", straight_guess(problem)), ("sine", sine_guess(problem))]
    if no_class_candidate:  # the class enumeration ran out of budget (many obstacles): plain Dijkstra still finds the shortest path
        P = shortest_path_guess(problem)
        if P is not None:
            extra.insert(0, ("shortest path", P))
    return [_plain_candidate(problem, name, P) for name, P in extra]


def _retries(cand: dict) -> list[dict]:
    """The retry attempts of ``cand`` as candidates of their own, in order."""
    return [{**cand, "source": f"{cand['source']} ({name})", "guess": P, "retry_note": note}
            for name, P, note in cand.get("retries", [])]


class _Search:
    """The state one search shares between its steps: the class table, every result, the best result
    so far (pruning reads it) and the count of class solves (the work cap)."""

    def __init__(self, problem: Problem, method: str, options: dict, K: int, refine: bool) -> None:
        self.problem, self.method, self.options, self.refine = problem, method, options, refine
        self.T, self.vmax = problem.steps, problem.v_max
        self.cap = 2 * K
        self.rows: list[dict] = []
        self.results: list[Result] = []
        self.best: Result | None = None
        self.class_solves = 0
        self.seen: list[np.ndarray] = []

    def consider(self, cand: dict, res: Result | None, note: str, t: float) -> None:
        """Add the table row of ``cand`` (``res`` None: pruned) and keep the best result."""
        row = {k: cand[k] for k in ("source", "guess_label", "class_length", "class_lower_bound")}
        if cand.get("bound_length") is not None:
            row["class_bound_length"] = cand["bound_length"]
        if res is None:
            row.update({"label": None, "status": "pruned", "objective": None, "path_length": None, "time_s": 0.0,
                        "note": note})
        else:
            row.update({"label": trajectory_label(self.problem, res.trajectory), "status": res.status.value,
                        "objective": res.objective, "path_length": res.metrics["path_length"], "time_s": t,
                        "iterations": res.iterations, "note": note})
            self.results.append(res)
            best = self.best
            if res.status == Status.CONVERGED and (best is None or best.status != Status.CONVERGED
                                                   or res.objective < best.objective):
                self.best = res
            elif best is None or (best.status != Status.CONVERGED and _worse(best, res)):
                self.best = res
        self.rows.append(row)

    def prune_reason(self, cand: dict) -> str | None:
        """Why ``cand`` need not be solved (its table note), or None."""
        Lc = cand["bound_length"]
        if Lc is None:
            return None
        T, vmax, best = self.T, self.vmax, self.best
        if cand.get("full_disk") and cand["class_length"] > T * vmax * (1 + 1e-12):
            return (f"skipped (heuristic): full-disk path {cand['class_length']:.6g} > T*v_max = {T * vmax:.6g}, "
                    "its guess breaks the speed limit")
        if Lc > T * vmax * (1 + 1e-12):
            return f"cannot be feasible: L_c = {Lc:.6g} > T*v_max = {T * vmax:.6g}"
        if best is not None and best.status == Status.CONVERGED and Lc**2 / T >= best.objective:
            return f"cannot beat best: L_c^2/T = {Lc**2 / T:.6g} >= {best.objective:.6g}"
        if self.class_solves >= self.cap:
            return f"work cap: {self.cap} class solves done (2 * max_classes)"
        return None

    def duplicate(self, P: np.ndarray) -> bool:
        """True when guess ``P`` was solved before (else it is remembered)."""
        for Q in self.seen:
            if np.max(np.abs(P - Q)) <= 1e-9:
                return True
        self.seen.append(P)
        return False

    def admit(self, cand: dict) -> bool:
        """Prune or count the solve of ``cand`` (a pruned one gets its table row here)."""
        why = self.prune_reason(cand)
        if why is None and self.duplicate(cand["guess"]):
            why = "duplicate guess"
        if why is not None:
            self.consider(cand, None, why, 0.0)
            return False
        self.class_solves += cand["bound_length"] is not None
        return True

    def run(self, cands: list[dict], workers: int) -> None:
        """Solve the candidates: serially (pruning against the latest best) and, with ``workers > 1``, the rest by
        processes once the serial solves so far say the rest is long enough to pay their start-up."""
        self.parallel_from = None
        spent = 0.0
        for i, cand in enumerate(cands):
            if workers > 1 and i and processes_pay(spent / i, len(cands) - i, workers):
                self.parallel_from = i
                self._run_parallel(cands[i:], workers)
                return
            ts = time.perf_counter()
            self._run_serial([cand])
            spent += time.perf_counter() - ts

    def _run_serial(self, cands: list[dict]) -> None:
        for cand in cands:
            for attempt in [cand, *_retries(cand)]:
                if not self.admit(attempt):
                    break  # a retry has the first guess's class bound: pruned too
                if self._solve_attempt(attempt).status == Status.CONVERGED:
                    break

    def _solve_attempt(self, attempt: dict) -> Result:
        """Solve one attempt (refining a promising unfinished result) and record it."""
        ts = time.perf_counter()
        res = _solve_one(self.problem, self.method, attempt["guess"], self.options)
        note = attempt.get("retry_note", "")
        if self.refine and _promising_unfinished(res, self.best):
            # SCP's linear tail (e.g. continuous mode sliding along a circle): refine the iterate
            res2 = refine_point(self.problem, res, self.method)
            note = f"{note}{'; ' if note else ''}{res.status.value} after {res.iterations} iterations; refined: {res2.message}"
            res = res2
        self.consider(attempt, res, note, time.perf_counter() - ts)
        return res

    def _run_parallel(self, cands: list[dict], workers: int) -> None:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            level = [{**c, "pending": _retries(c)} for c in cands]
            while level:  # first guesses, then the retries of the classes that did not converge
                failed = []
                for i in range(0, len(level), workers):
                    failed += self._solve_batch(ex, level[i : i + workers])
                level = [{**c["pending"][0], "pending": c["pending"][1:]} for c in failed]

    def _solve_batch(self, ex: ProcessPoolExecutor, batch: list[dict]) -> list[dict]:
        """Admit and solve one batch at once; returns the unconverged ones that have retries left."""
        live = [c for c in batch if self.admit(c)]
        futs = [(c, ex.submit(_solve_one, self.problem, self.method, c["guess"], self.options)) for c in live]
        failed = []
        for c, f in futs:
            res = f.result()
            self.consider(c, res, c.get("retry_note", ""), res.solve_time)
            if res.status != Status.CONVERGED and c.get("pending"):
                failed.append(c)
        return failed

    def finish(self) -> None:
        """Without a certified point, the plain solve's late restarts; without any result, the straight line."""
        if self.best is None or self.best.status != Status.CONVERGED:
            # no class certified a point: the plain solve's restarts not run here (array guesses get none), so
            # that the search is never worse than solve()
            for cand in _late_starts(self.problem, self.method, self.options, self._locally_infeasible):
                ts = time.perf_counter()
                res = _solve_one(self.problem, self.method, cand["guess"], self.options)
                self.consider(cand, res, cand["note"], time.perf_counter() - ts)
                if res.status == Status.CONVERGED:
                    break
        if self.best is None:  # every candidate pruned (no extra guesses) and no late start: the straight line's solve
            self.best = _solve_one(self.problem, self.method, straight_guess(self.problem), self.options)

    def _locally_infeasible(self) -> bool:
        return any(r.status == Status.INFEASIBLE and "certificate" not in r.info for r in self.results)


@dataclass
class _Enumeration:
    """What the class enumeration did, for ``info['search']``."""

    max_classes: int
    classes_found: int
    class_candidates: int
    time_s: float
    workers: int
    stats: dict

    def info(self, local_solves: int) -> dict:
        return {"max_classes": self.max_classes, "cap_rule": "min(16, 2 + 2*n_obstacles) unless given",
                "classes_found": self.classes_found, "class_candidates": self.class_candidates,
                "local_solves": local_solves, "enumeration_time_s": self.time_s, "workers": self.workers, **self.stats}


def _global_result(problem: Problem, search: _Search, lb: dict, enum: _Enumeration, t0: float) -> Result:
    """The best result with the search's table, lower bound and gap in ``info``, ``metrics`` and message."""
    best, rows = search.best, search.rows
    elapsed = time.perf_counter() - t0
    LB = lb["lower_bound"]
    J = best.objective
    gap = (J - LB) / max(abs(J), 1e-300) if best.status == Status.CONVERGED else None
    label = trajectory_label(problem, best.trajectory)
    n_solved = sum(1 for r in rows if r["status"] != "pruned")
    info = dict(best.info)
    info.update({
        "global_search": True,
        "homotopy_class": label,
        "classes": rows,
        "lower_bound": LB,
        "lower_bound_length": lb["length"],
        "lower_bound_statement": lb["statement"],
        "gap": gap,
        "search": enum.info(n_solved),
    })
    metrics = dict(best.metrics)
    metrics.update({"lower_bound": LB, "gap": gap})
    if best.status == Status.CONVERGED:
        msg = (f"global search: best of {n_solved} local solves, class {label}; {best.message}; "
               f"lower bound {LB:.6g}, gap {gap:.3%}")
    else:
        msg = f"global search: no class gave a certified KKT point (best: {best.status.value}); {best.message}"
    return replace(best, info=info, metrics=metrics, message=msg, solve_time=elapsed)


def class_candidates(
    problem: Problem, disks: list, classes: list, K: int, *, max_pops: int = 50_000, lb_length: float = 0.0
) -> list[dict]:
    """Class guesses of the search, shortest guess path first.

    * the ``K`` classes of the bound disks (``classes``);
    * in waypoints/sampled modes when a bound disk vanished (``v_max`` large against
      its radius), also the ``K`` shortest classes of the full keep-out disks
      (:func:`~scp_planner.geometry.homotopy.obstacle_disks`): their paths are collision-free
      for every collision model and they tell apart the sides of obstacles whose
      bound disk vanished (classes that loop around an obstacle are left out: they
      add no side arrangement).  A full-disk class with the label of a bound class
      becomes one of that candidate's ``retries``.

    ``retries`` are solved, in order, only while the class's solves do not converge:
    the guess with wedged waypoints moved to the nearest point outside the union of
    the disks (:func:`~scp_planner.geometry.homotopy.guess_from_class` ``unwedge=True``), then
    the full-disk path of the same class.

    Each candidate carries ``bound_length``: a certified lower bound on the length of
    any feasible trajectory with the candidate's winding around the *bound* disks
    (the only windings every feasible polyline keeps): the length of that class in
    the tangent graph of the bound disks labelled by their own centres, or, when that
    class is not among the first ``K`` found, the length of the last one found
    (Dijkstra finds classes shortest first).  ``lb_length`` (the global shortest path)
    is the fallback.
    """
    n_static = sum(1 for o in problem.obstacles if not o.moving)
    bounds = _ClassBounds(problem, disks, classes, K, max_pops, lb_length)
    cands = [_class_candidate(problem, f"tangent-graph #{i + 1}", c, bounds.length(c.sides))
             for i, c in enumerate(classes)]
    if problem.collision.mode != "continuous" and len(disks) < n_static and K > 0:
        # some bound disk vanished: its obstacle's sides are only told apart by the full disks
        _add_full_disk_candidates(problem, cands, K, max_pops, bounds)
        cands.sort(key=lambda c: c["class_length"])
    return cands


class _ClassBounds:
    """``bound_length`` of a class by its sides (see :func:`class_candidates`): the classes of the bound
    disks labelled by their own centres, found shortest first."""

    def __init__(self, problem: Problem, disks: list, classes: list, K: int, max_pops: int, lb_length: float) -> None:
        self.bidx = [d.index for d in disks]
        self.lb_length = lb_length
        if len(disks) == len(problem.obstacles):
            self.coarse = classes  # every obstacle has a bound disk: the class labels are already the coarse ones
        else:
            lc = np.array([d.center for d in disks], dtype=float).reshape(-1, 2)
            self.coarse = (k_shortest_classes(problem, disks, max(K, 1), max_pops=max_pops, label_centers=lc)[0]
                           if disks else [])

    def length(self, sides: tuple[int, ...]) -> float:
        want = tuple(sides[i] for i in self.bidx)
        for c in self.coarse:
            if c.sides == want:
                return max(c.length, self.lb_length)
        # not among the classes found: Dijkstra finds them shortest first, so it is no shorter than the last one
        return max(self.coarse[-1].length, self.lb_length) if self.coarse else self.lb_length


_UNWEDGE_NOTE = ("retry: the first guess had a waypoint wedged between overlapping disks; "
                 "here it sits at the nearest point outside their union")


def _class_candidate(problem: Problem, source: str, c, Lb: float) -> dict:
    """The candidate of class ``c`` with bound length ``Lb``; its un-wedged guess is a retry when it differs."""
    P = guess_from_class(problem, c)
    Pu = guess_from_class(problem, c, unwedge=True)
    tries = [("un-wedged", Pu, _UNWEDGE_NOTE)] if np.max(np.abs(Pu - P)) > 1e-12 else []
    return {"source": source, "guess_label": c.label, "class_length": c.length, "class_lower_bound": Lb**2 / problem.steps,
            "bound_length": Lb, "guess": P, "retries": tries}


def _add_full_disk_candidates(problem: Problem, cands: list[dict], K: int, max_pops: int, bounds: _ClassBounds) -> None:
    """Append the full-disk classes to ``cands``; one with the label of a candidate becomes its retry."""
    fclasses, _ = k_shortest_classes(problem, obstacle_disks(problem), K, max_pops=max_pops)
    by_label = {c["guess_label"]: c for c in cands}
    for i, c in enumerate(fclasses):
        if any(a not in (0, 1) for a in c.sides):
            continue  # loops around an obstacle: no new side arrangement, only a longer path
        cand = {**_class_candidate(problem, f"obstacle-graph #{i + 1}", c, bounds.length(c.sides)), "full_disk": True}
        if c.label in by_label:  # same class: its full-disk path is one more retry
            prim = by_label[c.label]
            if not any(name.startswith("full-disk") for name, _, _ in prim["retries"]):
                prim["retries"].append(("full-disk path", cand["guess"],
                                        "retry: the same class along the full keep-out disks"))
        else:
            by_label[c.label] = cand
            cands.append(cand)


def refine_point(problem: Problem, res: Result, method: str = "scp") -> Result:
    """Finish an unfinished local solve: SLSQP (BFGS curvature) from its iterate, then the
    active-set Newton polish of :mod:`scp_planner.scp.polish`; the point is certified
    independently by :func:`~scp_planner.verify.finalize.finalize` (``converged`` only if it
    passes at feasibility 1e-9 and KKT 1e-8).  Returns ``res`` when that fails."""
    if not slsqp_fits(problem):  # SLSQP's dense work arrays would not fit the memory budget
        return res
    t0 = time.perf_counter()
    r = local_solve(problem, method="slsqp", guess=res.trajectory, maxiter=500)
    nlp = NLP(problem)
    z = problem.pack(r.trajectory)
    lam, mu = estimate_multipliers(nlp, z, active_tol=1e-7)
    act = np.flatnonzero(nlp.ineq(z) >= -1e-7)
    dist = float(np.hypot(problem.goal[0] - problem.start[0], problem.goal[1] - problem.start[1]))
    out = polish(nlp, z, lam, mu, active=act, max_move=0.1 * max(dist, 1.0))
    if not out.ok:
        return res
    fin = finalize(problem, nlp, out.z, method=method, raw_status=Status.CONVERGED,
                   message=f"SLSQP ({r.iterations} it) + active-set Newton polish ({out.newton_steps} steps)",
                   iterations=res.iterations + r.iterations, elapsed=res.solve_time + time.perf_counter() - t0,
                   history=res.history, feas_tol=1e-9, kkt_tol=1e-8, info=dict(res.info), lam=out.lam, mu=out.mu)
    if fin.status != Status.CONVERGED:
        return res
    fin.info["refined"] = "SLSQP from the SCP iterate, then active-set Newton polish; certified independently"
    return fin


def _late_starts(problem: Problem, method: str, options: dict, locally_infeasible=lambda: False):
    """The plain solve's last restarts (:func:`scp_planner.scp.restarts.late_start_guesses`) as search candidates,
    each made only when needed; ``locally_infeasible()`` says whether some candidate so far ended locally
    infeasible without a certificate."""

    def solve_relaxed(relaxed: Problem) -> Result:
        # with its own restart chain but no random starts, as in the plain solve's chain (those run after it)
        return local_solve(relaxed, method=method, **({**options, "random_starts": False} if method == "scp" else options))

    for source, P, note in late_start_guesses(problem, method, options, solve_relaxed, locally_infeasible):
        yield {**_plain_candidate(problem, source, P), "note": note}


def _promising_unfinished(res: Result, best: Result | None) -> bool:
    """An iteration-limit result with small violation whose objective could beat the best."""
    if res.status != Status.ITERATION_LIMIT or res.kkt_estimate.primal_feasibility > 1e-3:
        return False
    return best is None or best.status != Status.CONVERGED or res.objective < best.objective


def _worse(a: Result, b: Result) -> bool:
    """Among unconverged results prefer the smaller violation, then objective."""
    va, vb = a.kkt_estimate.primal_feasibility, b.kkt_estimate.primal_feasibility
    if not math.isclose(va, vb, rel_tol=0, abs_tol=1e-12):
        return vb < va
    return b.objective < a.objective


__all__ = ["global_solve", "default_max_classes"]
