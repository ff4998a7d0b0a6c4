"""The process-level cache of compiled subproblem layouts (scp_planner.scp.subproblem).

A cache hit must change nothing but the time: the same problem gives the
bit-for-bit same iterates, and a *different* problem of the same structure
(other start, goal, v_max, obstacle position) gives the same answer as a
fresh compile.  Timings are never asserted here.
"""

from __future__ import annotations

import numpy as np
import pytest

from scp_planner import Collision, Obstacle, Problem, scenario
from scp_planner.geometry.guesses import initial_guess
from scp_planner.nlp.program import NLP
from scp_planner.scp import layout as convex
from scp_planner.scp.layout import clear_layout_cache, layout_cache_size, layout_key
from scp_planner.scp.restarts import solve_scp
from scp_planner.scp.subproblem import ConvexSubproblem


@pytest.fixture(autouse=True)
def _empty_cache():
    clear_layout_cache()
    yield
    clear_layout_cache()


def _moving_continuous() -> Problem:
    return Problem(start=(0.0, 0.0), goal=(10.0, 10.0), steps=8, beta=0.1, v_max=3.0,
                   obstacles=(Obstacle(center=(5.0, 3.0), radius=1.5, velocity=(0.0, 0.5)),),
                   collision=Collision(mode="continuous"))


CASES = {
    "baseline-clarabel": (lambda: scenario("baseline", "table1"), "CLARABEL"),
    "two-obstacles-osqp": (lambda: scenario("two-obstacles", "tables2-5", steps=10), "OSQP"),
    "moving-continuous-clarabel": (_moving_continuous, "CLARABEL"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_cache_hit_reproduces_the_cold_solve(case):
    make, solver = CASES[case]
    pb = make()
    cold = solve_scp(pb, solver=solver)
    warm = solve_scp(pb, solver=solver)
    assert cold.info["model_cache_hit"] is False and warm.info["model_cache_hit"] is True
    assert cold.status.value == "converged", cold.message
    assert warm.status == cold.status and warm.iterations == cold.iterations
    assert abs(warm.objective - cold.objective) <= 1e-12 * max(1.0, abs(cold.objective))
    assert np.max(np.abs(np.asarray(warm.trajectory) - np.asarray(cold.trajectory))) <= 1e-12
    for a, b in zip(cold.history, warm.history):
        assert abs(a["objective"] - b["objective"]) <= 1e-12 * max(1.0, abs(a["objective"]))
    for r in (cold, warm):
        assert isinstance(r.info["model_build_time_s"], float) and r.info["model_build_time_s"] >= 0.0


def _variants(solver: str) -> list[Problem]:
    """Same structure (steps, beta, one obstacle, sampled checks), different numbers."""
    col = Collision(mode="sampled", points_per_segment=3)
    return [
        Problem(start=(0.0, 0.0), goal=(10.0, 10.0), steps=10, beta=0.1, v_max=2.5,
                obstacles=(Obstacle(center=(5.0, 5.0), radius=2.0),), collision=col),
        Problem(start=(-1.0, 2.0), goal=(9.0, 7.0), steps=10, beta=0.1, v_max=1.8,
                obstacles=(Obstacle(center=(4.0, 4.0), radius=1.5),), collision=col),
        Problem(start=(0.0, 0.0), goal=(6.0, 0.0), steps=10, beta=0.1, v_max=0.9,
                obstacles=(Obstacle(center=(3.0, 0.3), radius=1.0),), collision=col),
    ]


@pytest.mark.parametrize("solver", ["CLARABEL", "OSQP"])
def test_same_structure_different_numbers_solve_correctly_through_the_cache(solver):
    pbs = _variants(solver)
    assert len({layout_key(NLP(p), solver == "OSQP", 16) for p in pbs}) == 1
    cached = [solve_scp(p, solver=solver) for p in pbs]
    assert [r.info["model_cache_hit"] for r in cached] == [False, True, True]
    old = convex.set_layout_cache_limit(0)  # every solve compiles its own layout
    try:
        fresh = [solve_scp(p, solver=solver) for p in pbs]
    finally:
        convex.set_layout_cache_limit(old)
    assert not any(r.info["model_cache_hit"] for r in fresh) and layout_cache_size() == 0
    objs = set()
    for a, b in zip(cached, fresh):
        assert a.status.value == "converged" and b.status.value == "converged", (a.message, b.message)
        assert abs(a.objective - b.objective) <= 1e-9 * max(1.0, abs(b.objective))
        assert a.kkt.primal_feasibility <= 1e-9
        objs.add(round(a.objective, 6))
    assert len(objs) == len(pbs)  # genuinely different problems, not one answer three times


def test_subproblem_through_cache_equals_uncached_and_the_shared_layout_is_read_only():
    pbs = _variants("CLARABEL")
    first = ConvexSubproblem(NLP(pbs[0]))
    assert not first.cache_hit
    speed_active = 0
    for pb in pbs[1:]:
        nlp = NLP(pb)
        hit, own = ConvexSubproblem(nlp), ConvexSubproblem(nlp, cache=False)
        assert hit.cache_hit and not own.cache_hit
        z = pb.pack(initial_guess(pb))
        for sub in (hit, own):
            sub.update(z, 0.5, 1e3)
        a, b = hit.solve(), own.solve()
        # and both equal the model posed with this problem's real numbers, solved by problem.solve()
        # (CVXPY's own Clarabel call stops less tightly: 1e-4 here, a wrongly bound start, goal or
        # v_max would move the solution by O(0.1) or more)
        c = hit.solve_cvxpy("CLARABEL", dict(hit.options))
        assert a.ok and b.ok and c.ok
        assert abs(a.model_value - b.model_value) <= 1e-9 * max(1.0, abs(b.model_value))
        assert np.max(np.abs(a.z - b.z)) <= 1e-7
        assert abs(a.model_value - c.model_value) <= 1e-7 * max(1.0, abs(c.model_value))
        assert np.max(np.abs(a.z - c.z)) <= 1e-4
        assert np.max(np.abs(a.dual_spd - c.dual_spd)) <= 1e-4 * (1 + np.max(c.dual_spd))
        speed_active += int(np.max(c.dual_spd) > 1.0)
    assert speed_active >= 1  # the bound v_max matters in at least one of these subproblems
    # rounds write only the subproblem's own copies; the cached arrays refuse writes
    shared = next(iter(convex.LAYOUT_CACHE.values()))
    assert shared.A.data is not first.layout.A_data and shared.b is not first.layout.b
    with pytest.raises(ValueError):
        shared.A.data[0] = 1.0
    with pytest.raises(ValueError):
        shared.b[0] = 1.0


def test_structure_changes_miss_and_the_cache_is_bounded():
    base = scenario("baseline", "table1")
    ConvexSubproblem(NLP(base))
    others = [
        scenario("baseline", "table1", steps=7),  # T
        scenario("baseline", "table1", beta=0.2),  # the cost matrix
        scenario("two-obstacles", "table1"),  # keep-out rows
        scenario("baseline", "tables2-5"),  # collision model (sampled points)
    ]
    for pb in others:
        assert not ConvexSubproblem(NLP(pb)).cache_hit
    assert not ConvexSubproblem(NLP(base), solver="OSQP").cache_hit  # the QP form is its own layout
    assert not ConvexSubproblem(NLP(base), solver="OSQP", polygon_sides=8).cache_hit
    assert ConvexSubproblem(NLP(base)).cache_hit
    assert layout_cache_size() == 7
    old = convex.set_layout_cache_limit(2)
    try:
        ConvexSubproblem(NLP(scenario("baseline", "table1", steps=9)))
        assert layout_cache_size() == 2
        # least recently used went first: base (just used) survives only until two newer entries
        assert ConvexSubproblem(NLP(scenario("baseline", "table1", steps=9))).cache_hit
        assert ConvexSubproblem(NLP(base)).cache_hit
        assert not ConvexSubproblem(NLP(others[0])).cache_hit
    finally:
        convex.set_layout_cache_limit(old)
    with pytest.raises(ValueError, match="^n:"):
        convex.set_layout_cache_limit(-1)


@pytest.mark.parametrize("solver", ["CLARABEL", "OSQP"])
def test_canonicalization_backend_changes_no_answer(solver):
    """The compile uses CVXPY's SciPy canonicalization backend (faster); CVXPY's default backend must
    give the same subproblem solution, to solver precision, on a scene with keep-out rows, screening
    and several obstacles."""
    from scp_planner.lab.scenes import make_scene

    assert convex.CANON_BACKEND == "SCIPY"  # every supported CVXPY (>= 1.5) has it
    pb, _ = make_scene(25, 10, seed=3)
    nlp = NLP(pb)
    z = pb.pack(initial_guess(pb, "sine"))
    sols = []
    for backend in (convex.CANON_BACKEND, None):
        sub = ConvexSubproblem(nlp, solver=solver, cache=False, canon_backend=backend)
        assert sub.layout is not None
        sub.update(z, 0.3, 100.0)
        sol = sub.solve()
        assert sol.ok, sol.status
        sols.append(sol)
    a, b = sols
    tol = 1e-7 if solver == "CLARABEL" else 1e-5
    assert np.max(np.abs(a.z - b.z)) <= tol
    assert abs(a.model_value - b.model_value) <= tol * (1 + abs(a.model_value))
