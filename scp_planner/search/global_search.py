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
from dataclasses import replace
from typing import Any

import numpy as np

from scp_planner.geometry.guesses import shortest_path_guess, sine_guess, straight_guess
from scp_planner.geometry.homotopy import guess_from_class, k_shortest_classes, obstacle_disks, trajectory_label
from scp_planner.geometry.tangent import bound_disks
from scp_planner.methods import local_solve, method_options
from scp_planner.model.problem import Problem
from scp_planner.scp.restarts import late_start_guesses
from scp_planner.verify.bounds import certificate_message, infeasibility_certificate, lower_bound
from scp_planner.verify.result import Result, Status

#: the largest class cap a caller may ask for (each class costs a k-shortest-path extraction and up to two
#: local solves; a cap of 10^6 ran for minutes without a word)
MAX_CLASSES = 1000


def check_max_classes(max_classes) -> int | None:
    """``max_classes`` as an int (None stays None), or ``ValueError`` naming the field."""
    if max_classes is None:
        return None
    from scp_planner.validation import integer_in

    integer_in("max_classes", max_classes, 0, MAX_CLASSES)
    return int(max_classes)


def default_max_classes(n_obstacles: int) -> int:
    """Class cap: ``min(16, 2 + 2 n)``."""
    return int(min(16, 2 + 2 * n_obstacles))


def _solve_one(problem: Problem, method: str, guess: np.ndarray, options: dict) -> Result:

    return local_solve(problem, method=method, guess=guess, **options)


def _certificate_result(problem: Problem, method: str, cert: dict, elapsed: float) -> Result:
    from scp_planner.nlp.program import NLP
    from scp_planner.verify.finalize import finalize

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
    from scp_planner.validation import boolean, integer_in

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
        Processes for the local solves (1 = serial, which also prunes best; more
        pays only when single solves take longer than a process start-up, ~1 s).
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
    workers = int(workers)
    t0 = time.perf_counter()
    cert = infeasibility_certificate(problem)
    if cert is not None:
        return _certificate_result(problem, method, cert, time.perf_counter() - t0)
    K = default_max_classes(len(problem.obstacles)) if max_classes is None else max_classes
    T, vmax = problem.steps, problem.v_max
    lb = lower_bound(problem)
    disks = bound_disks(problem)
    classes, stats = k_shortest_classes(problem, disks, K, max_pops=max_pops) if K > 0 else ([], {"pops": 0})
    t_enum = time.perf_counter() - t0

    cands = class_candidates(problem, disks, classes, K, max_pops=max_pops, lb_length=lb["length"])
    n_class_cands = len(cands)
    if extra_guesses:
        extra = [("straight", straight_guess(problem)), ("sine", sine_guess(problem))]
        if n_class_cands == 0:  # the class enumeration ran out of budget (many obstacles): plain Dijkstra still finds the shortest path
            P = shortest_path_guess(problem)
            if P is not None:
                extra.insert(0, ("shortest path", P))
        for name, P in extra:
            cands.append({"source": name, "guess_label": trajectory_label(problem, P), "class_length": None,
                          "class_lower_bound": None, "bound_length": None, "guess": P})

    rows: list[dict] = []
    results: list[Result] = []
    best: Result | None = None

    def consider(cand: dict, res: Result | None, note: str, t: float) -> None:
        nonlocal best
        row = {k: cand[k] for k in ("source", "guess_label", "class_length", "class_lower_bound")}
        if cand.get("bound_length") is not None:
            row["class_bound_length"] = cand["bound_length"]
        if res is None:
            row.update({"label": None, "status": "pruned", "objective": None, "path_length": None, "time_s": 0.0,
                        "note": note})
        else:
            row.update({"label": trajectory_label(problem, res.trajectory), "status": res.status.value,
                        "objective": res.objective, "path_length": res.metrics["path_length"], "time_s": t,
                        "iterations": res.iterations, "note": note})
            results.append(res)
            if res.status == Status.CONVERGED and (best is None or best.status != Status.CONVERGED
                                                   or res.objective < best.objective):
                best = res
            elif best is None or (best.status != Status.CONVERGED and _worse(best, res)):
                best = res
        rows.append(row)

    class_solves = 0
    cap = 2 * K

    def prune_reason(cand: dict) -> str | None:
        Lc = cand["bound_length"]
        if Lc is None:
            return None
        if cand.get("full_disk") and cand["class_length"] > T * vmax * (1 + 1e-12):
            return (f"skipped (heuristic): full-disk path {cand['class_length']:.6g} > T*v_max = {T * vmax:.6g}, "
                    "its guess breaks the speed limit")
        if Lc > T * vmax * (1 + 1e-12):
            return f"cannot be feasible: L_c = {Lc:.6g} > T*v_max = {T * vmax:.6g}"
        if best is not None and best.status == Status.CONVERGED and Lc**2 / T >= best.objective:
            return f"cannot beat best: L_c^2/T = {Lc**2 / T:.6g} >= {best.objective:.6g}"
        if class_solves >= cap:
            return f"work cap: {cap} class solves done (2 * max_classes)"
        return None

    seen: list[np.ndarray] = []

    def duplicate(P: np.ndarray) -> bool:
        for Q in seen:
            if np.max(np.abs(P - Q)) <= 1e-9:
                return True
        seen.append(P)
        return False

    def admit(cand: dict) -> bool:
        """Prune or count the solve of ``cand`` (a pruned one gets its table row here)."""
        nonlocal class_solves
        why = prune_reason(cand)
        if why is None and duplicate(cand["guess"]):
            why = "duplicate guess"
        if why is not None:
            consider(cand, None, why, 0.0)
            return False
        class_solves += cand["bound_length"] is not None
        return True

    def retries(cand: dict) -> list[dict]:
        return [{**cand, "source": f"{cand['source']} ({name})", "guess": P, "retry_note": note}
                for name, P, note in cand.get("retries", [])]

    if workers == 1:
        for cand in cands:
            for attempt in [cand, *retries(cand)]:
                if not admit(attempt):
                    break  # a retry has the first guess's class bound: pruned too
                ts = time.perf_counter()
                res = _solve_one(problem, method, attempt["guess"], options)
                note = attempt.get("retry_note", "")
                if refine and _promising_unfinished(res, best):
                    # SCP's linear tail (e.g. continuous mode sliding along a circle): refine the iterate
                    res2 = refine_point(problem, res, method)
                    note = f"{note}{'; ' if note else ''}{res.status.value} after {res.iterations} iterations; refined: {res2.message}"
                    res = res2
                consider(attempt, res, note, time.perf_counter() - ts)
                if res.status == Status.CONVERGED:
                    break
    else:
        with ProcessPoolExecutor(max_workers=workers) as ex:
            level = [{**c, "pending": retries(c)} for c in cands]
            while level:  # first guesses, then the retries of the classes that did not converge
                failed = []
                for i in range(0, len(level), workers):
                    live = [c for c in level[i : i + workers] if admit(c)]
                    futs = [(c, ex.submit(_solve_one, problem, method, c["guess"], options)) for c in live]
                    for c, f in futs:
                        res = f.result()
                        consider(c, res, c.get("retry_note", ""), res.solve_time)
                        if res.status != Status.CONVERGED and c.get("pending"):
                            failed.append(c)
                level = []
                for c in failed:
                    nxt = c["pending"][0]
                    level.append({**nxt, "pending": c["pending"][1:]})

    if best is None or best.status != Status.CONVERGED:
        # no class certified a point: the starts of the plain solve's restart chain that the search has not
        # run (the class guesses, the sine and the straight line are arrays here, so they got no restarts):
        # in continuous mode the sampled relaxation's solution, then the seeded random starts -- so that the
        # search is never worse than solve() (found by the fourth adversarial sweep: a continuous-mode T = 2
        # scene the plain solve certifies through the relaxation, every class locally infeasible)
        for cand in _late_starts(problem, method, options,
                                 lambda: any(r.status == Status.INFEASIBLE and "certificate" not in r.info for r in results)):
            ts = time.perf_counter()
            res = _solve_one(problem, method, cand["guess"], options)
            consider(cand, res, cand["note"], time.perf_counter() - ts)
            if res.status == Status.CONVERGED:
                break
    if best is None:  # every candidate pruned (no extra guesses) and no late start: the straight line's solve
        best = _solve_one(problem, method, straight_guess(problem), options)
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
        "search": {"max_classes": K, "cap_rule": "min(16, 2 + 2*n_obstacles) unless given", "classes_found": len(classes),
                   "class_candidates": n_class_cands,
                   "local_solves": n_solved, "enumeration_time_s": t_enum, "workers": workers, **stats},
    })
    metrics = dict(best.metrics)
    metrics.update({"lower_bound": LB, "gap": gap})
    msg = best.message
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
    T = problem.steps
    bidx = [d.index for d in disks]
    n_static = sum(1 for o in problem.obstacles if not o.moving)
    if len(disks) == len(problem.obstacles):
        coarse = classes  # every obstacle has a bound disk: the class labels are already the coarse ones
    else:
        lc = np.array([d.center for d in disks], dtype=float).reshape(-1, 2)
        coarse = k_shortest_classes(problem, disks, max(K, 1), max_pops=max_pops, label_centers=lc)[0] if disks else []

    def bound_length(sides: tuple[int, ...]) -> float:
        want = tuple(sides[i] for i in bidx)
        for c in coarse:
            if c.sides == want:
                return max(c.length, lb_length)
        # not among the classes found: Dijkstra finds them shortest first, so it is no shorter than the last one
        return max(coarse[-1].length, lb_length) if coarse else lb_length

    unwedge_note = ("retry: the first guess had a waypoint wedged between overlapping disks; "
                    "here it sits at the nearest point outside their union")

    def candidate(source: str, c, Lb: float) -> dict:
        P = guess_from_class(problem, c)
        Pu = guess_from_class(problem, c, unwedge=True)
        tries = [("un-wedged", Pu, unwedge_note)] if np.max(np.abs(Pu - P)) > 1e-12 else []
        return {"source": source, "guess_label": c.label, "class_length": c.length, "class_lower_bound": Lb**2 / T,
                "bound_length": Lb, "guess": P, "retries": tries}

    cands = [candidate(f"tangent-graph #{i + 1}", c, bound_length(c.sides)) for i, c in enumerate(classes)]
    if problem.collision.mode != "continuous" and len(disks) < n_static and K > 0:
        # some bound disk vanished: its obstacle's sides are only told apart by the full disks
        fclasses, _ = k_shortest_classes(problem, obstacle_disks(problem), K, max_pops=max_pops)
        by_label = {c["guess_label"]: c for c in cands}
        for i, c in enumerate(fclasses):
            if any(a not in (0, 1) for a in c.sides):
                continue  # loops around an obstacle: no new side arrangement, only a longer path
            cand = {**candidate(f"obstacle-graph #{i + 1}", c, bound_length(c.sides)), "full_disk": True}
            if c.label in by_label:  # same class: its full-disk path is one more retry
                prim = by_label[c.label]
                if not any(name.startswith("full-disk") for name, _, _ in prim["retries"]):
                    prim["retries"].append(("full-disk path", cand["guess"],
                                            "retry: the same class along the full keep-out disks"))
            else:
                by_label[c.label] = cand
                cands.append(cand)
        cands.sort(key=lambda c: c["class_length"])
    return cands


def refine_point(problem: Problem, res: Result, method: str = "scp") -> Result:
    """Finish an unfinished local solve: SLSQP (BFGS curvature) from its iterate, then the
    active-set Newton polish of :mod:`scp_planner.scp.polish`; the point is certified
    independently by :func:`~scp_planner.verify.finalize.finalize` (``converged`` only if it
    passes at feasibility 1e-9 and KKT 1e-8).  Returns ``res`` when that fails."""
    from scp_planner.nlp.program import NLP
    from scp_planner.scp.polish import polish
    from scp_planner.verify.finalize import finalize
    from scp_planner.verify.kkt import estimate_multipliers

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
        yield {"source": source, "guess_label": trajectory_label(problem, P), "class_length": None,
               "class_lower_bound": None, "bound_length": None, "guess": P, "note": note}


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
