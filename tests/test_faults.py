"""Solver faults by injection: failed, raising, inaccurate or lying subproblem solvers
and a misbehaving scipy SLSQP.  The solve must never crash, must end in ``solver_error``
(or a recovered ``converged`` that passes the independent check), and must record
what happened in the history."""

from __future__ import annotations

from pathlib import Path

import clarabel
import cvxpy as cp
import numpy as np
import pytest
from independent import assert_feasible_independently

import scp_planner.scp.subproblem as convex
from scp_planner import api
from scp_planner.model import scenarios
from scp_planner.scp.subproblem import ConvexSubproblem, SubproblemSolution
from scp_planner.verify.result import Status

BASE = scenarios.scenario("baseline", "tables2-5")


def _failed(name: str = "CLARABEL", status: str = "solver_error") -> SubproblemSolution:
    return SubproblemSolution(False, status, None, None, None, np.nan, None, None, 0.0, 0.0, name)


def _events(res) -> str:
    return " | ".join(str(h.get("event", "")) for h in res.history)


# ----------------------------------------------------------------------------- SCP: subproblem level
def test_every_subproblem_fails_gives_solver_error_with_events(monkeypatch):
    calls = []

    def always_fail(self, solver=None, options=None, **kw):
        calls.append((solver or self.solver, options, kw.get("objective_scale", 1.0)))
        return _failed(solver or self.solver)

    monkeypatch.setattr(ConvexSubproblem, "solve", always_fail)
    res = api.solve(BASE)
    assert res.status == Status.SOLVER_ERROR
    ev = _events(res)
    assert "retrying with relaxed settings" in ev
    assert "falling back to SCS" in ev  # SCS is installed next to Clarabel
    assert "all solvers failed" in ev
    # the primary was tried three times (default, relaxed, relaxed with the objective divided by the penalty
    # weight's multiple of the gradient scale), then each fallback once
    assert calls[0] == ("CLARABEL", None, 1.0) and calls[1][0] == "CLARABEL" and calls[1][1] and calls[1][2] == 1.0
    assert calls[2][0] == "CLARABEL" and calls[2][1] == calls[1][1] and calls[2][2] == pytest.approx(100.0)
    assert "retrying with the objective scaled by 1/1.0e+02" in ev
    assert [c[0] for c in calls[3:]] == ["SCS"]
    assert res.exit_code == 1
    assert np.all(np.isfinite(res.trajectory))


def test_first_attempt_fails_then_relaxed_retry_recovers(monkeypatch):
    original = ConvexSubproblem.solve
    state = {"n": 0}

    def flaky(self, solver=None, options=None, **kw):
        state["n"] += 1
        if options is None and solver is None:  # every first attempt of a round fails
            return _failed(self.solver, "optimal_inaccurate_garbage")
        return original(self, solver=solver, options=options)

    monkeypatch.setattr(ConvexSubproblem, "solve", flaky)
    res = api.solve(BASE)
    assert res.status == Status.CONVERGED
    assert_feasible_independently(res)
    assert "retrying with relaxed settings" in _events(res)
    ref = api.solve(BASE, method="slsqp")
    assert abs(res.objective - ref.objective) <= 1e-6 * abs(ref.objective)


def test_failed_attempts_count_in_the_round_and_solver_times(monkeypatch):
    """A failed attempt's solver time is spent time: the round's times are the sums over its attempts."""
    original = ConvexSubproblem.solve

    def slow_failure_first(self, solver=None, options=None, **kw):
        if options is None and solver is None:
            out = _failed(self.solver)
            out.solve_time, out.wall_time = 0.25, 0.5  # what a first try that hit its iteration limit cost
            return out
        return original(self, solver=solver, options=options, **kw)

    monkeypatch.setattr(ConvexSubproblem, "solve", slow_failure_first)
    res = api.solve(BASE)
    assert res.status == Status.CONVERGED
    rounds = [h for h in res.history if "subproblem_solve_time_s" in h]
    assert rounds and all(h["subproblem_solve_time_s"] >= 0.25 for h in rounds)
    assert all(h["subproblem_wall_time_s"] >= 0.5 for h in rounds)
    total = sum(h["subproblem_solve_time_s"] for h in rounds)
    assert res.info["solver_time_s"] == pytest.approx(total, rel=1e-12)
    assert res.info["solver_time_s"] >= 0.25 * len(rounds)


def test_primary_solver_dead_fallback_recovers(monkeypatch):
    original = ConvexSubproblem.solve

    def clarabel_dead(self, solver=None, options=None, **kw):
        if (solver or self.solver) == "CLARABEL":
            return _failed("CLARABEL")
        return original(self, solver=solver, options=options)

    monkeypatch.setattr(ConvexSubproblem, "solve", clarabel_dead)
    res = api.solve(BASE, max_iterations=60)
    ev = _events(res)
    assert "falling back to SCS" in ev
    # SCS is a first-order solver: either it carries the solve to a certified point or the status says it did not
    if res.status == Status.CONVERGED:
        assert_feasible_independently(res)
    else:
        assert res.status in (Status.NOT_CONVERGED, Status.ITERATION_LIMIT, Status.SOLVER_ERROR)
    assert all(h["solver"] in ("CLARABEL", "SCS") for h in res.history)


@pytest.mark.parametrize("exc", [cp.error.SolverError("boom"), RuntimeError("segfault-ish"), TypeError("bad arg"),
                                 ZeroDivisionError("div"), MemoryError("oom"), KeyError("k")])
def test_cvxpy_solve_raising_never_crashes(monkeypatch, exc):
    def raising(self, *a, **k):
        raise exc

    # both paths: Clarabel called directly on the compiled data, and problem.solve (fallbacks)
    monkeypatch.setattr(cp.Problem, "solve", raising)
    monkeypatch.setattr(clarabel, "DefaultSolver", lambda *a, **k: raising(None))
    res = api.solve(BASE)
    assert res.status == Status.SOLVER_ERROR
    ev = _events(res)
    assert "all solvers failed" in ev and type(exc).__name__ in ev


def test_cvxpy_reports_infeasible_subproblem_status(monkeypatch):
    # a solver that claims the (always feasible, slack-penalized) subproblem is infeasible is a fault
    def lie(self, *a, **k):
        self._status = cp.INFEASIBLE
        return np.inf

    class LyingClarabel:
        def __init__(self, *a, **k):
            pass

        def solve(self):
            class R:
                status, solve_time, x, z = "PrimalInfeasible", 0.0, np.zeros(0), np.zeros(0)

            return R()

    monkeypatch.setattr(cp.Problem, "solve", lie)
    monkeypatch.setattr(clarabel, "DefaultSolver", LyingClarabel)
    res = api.solve(BASE)
    assert res.status == Status.SOLVER_ERROR
    assert "all solvers failed" in _events(res)


@pytest.mark.parametrize("kind", ["nan_point", "inf_model", "nan_duals"])
def test_garbage_subproblem_values_never_crash_or_converge_falsely(monkeypatch, kind):
    original = ConvexSubproblem.solve

    def garbage(self, solver=None, options=None, **kw):
        sol = original(self, solver=solver, options=options)
        if not sol.ok:
            return sol
        if kind == "nan_point":
            sol.z = np.full_like(sol.z, np.nan)
        elif kind == "inf_model":
            sol.model_value = -np.inf
        else:
            sol.dual_obs = np.full_like(sol.dual_obs, np.nan)
            sol.dual_spd = np.full_like(sol.dual_spd, np.nan)
        return sol

    monkeypatch.setattr(ConvexSubproblem, "solve", garbage)
    res = api.solve(BASE, max_iterations=30)
    assert np.all(np.isfinite(res.trajectory))
    if res.status == Status.CONVERGED:
        assert_feasible_independently(res)


def test_lying_subproblem_finite_garbage_is_never_a_false_success(monkeypatch):
    """The subproblem returns 'optimal' with a random point through the obstacle and a tiny model value."""
    rng = np.random.default_rng(0)

    def liar(self, solver=None, options=None, **kw):
        n = self.nlp.N
        z = np.concatenate([np.linspace(0, 10, n), np.linspace(0, 10, n)]) + rng.normal(0, 0.01, 2 * n)
        z[0] = z[n] = 0.0
        z[n - 1] = z[2 * n - 1] = 10.0
        m = self.nlp.checks.size
        return SubproblemSolution(True, "optimal", z, np.zeros(m), np.zeros(self.nlp.T), -1e9,
                                  np.zeros(m), np.zeros(self.nlp.T), 0.0, 0.0, self.solver)

    monkeypatch.setattr(ConvexSubproblem, "solve", liar)
    res = api.solve(BASE, max_iterations=20)
    assert res.status != Status.CONVERGED
    assert np.all(np.isfinite(res.trajectory))


def test_osqp_qp_form_faults_fall_back_to_clarabel(monkeypatch):
    original = ConvexSubproblem.solve

    def osqp_dead(self, solver=None, options=None, **kw):
        if (solver or self.solver) == "OSQP":
            return _failed("OSQP", "solver_error")
        return original(self, solver=solver, options=options)

    monkeypatch.setattr(ConvexSubproblem, "solve", osqp_dead)
    res = api.solve(BASE, solver="OSQP")
    assert "falling back to CLARABEL" in _events(res)
    if res.status == Status.CONVERGED:
        assert_feasible_independently(res)


def test_convex_wrapper_maps_exceptions_to_a_failed_solution(monkeypatch):
    from scp_planner.nlp.program import NLP

    sub = ConvexSubproblem(NLP(BASE))
    sub.update(BASE.pack(np.linspace(BASE.start, BASE.goal, BASE.steps + 1)), 1.0, 1e3)

    def raising(self, *a, **k):
        raise RuntimeError("native solver crashed")

    monkeypatch.setattr(convex.cp.Problem, "solve", raising)
    monkeypatch.setattr(clarabel, "DefaultSolver", lambda *a, **k: raising(None))
    for solver in ("CLARABEL", "SCS"):  # direct path and problem.solve path
        sol = sub.solve(solver=solver)
        assert not sol.ok and "RuntimeError" in sol.status, solver


# ----------------------------------------------------------------------------- SLSQP
@pytest.mark.parametrize("exc", [ValueError("x"), RuntimeError("y"), np.linalg.LinAlgError("z"), TypeError("t"),
                                 OverflowError("o")])
def test_slsqp_minimize_raising_gives_solver_error(monkeypatch, exc):
    def raising(*a, **k):
        raise exc

    monkeypatch.setattr("scp_planner.reference.slsqp.minimize", raising)
    res = api.solve(BASE, method="slsqp")
    assert res.status == Status.SOLVER_ERROR
    assert type(exc).__name__ in res.message
    assert any("SLSQP raised" in str(h.get("event", "")) for h in res.history)
    assert np.all(np.isfinite(res.trajectory))


class _FakeResult:
    def __init__(self, x, status=0, success=True, message="Optimization terminated successfully", nit=3):
        self.x, self.status, self.success, self.message, self.nit = x, status, success, message, nit


@pytest.mark.parametrize("what", ["nan", "inf", "wrong_shape", "none"])
def test_slsqp_returning_non_finite_or_broken_point(monkeypatch, what):
    def fake(fun, z0, *a, **k):
        x = {"nan": np.full_like(z0, np.nan), "inf": np.full_like(z0, np.inf),
             "wrong_shape": np.zeros(3), "none": None}[what]
        return _FakeResult(x)

    monkeypatch.setattr("scp_planner.reference.slsqp.minimize", fake)
    res = api.solve(BASE, method="slsqp")
    assert res.status == Status.SOLVER_ERROR
    assert any("non-finite" in str(h.get("event", "")) for h in res.history)


def test_slsqp_claiming_success_at_an_infeasible_point_is_demoted(monkeypatch):
    def fake(fun, z0, *a, **k):
        n = z0.size // 2
        z = np.concatenate([np.linspace(0, 10, n), np.linspace(0, 10, n)])  # straight through the obstacle
        return _FakeResult(z)

    monkeypatch.setattr("scp_planner.reference.slsqp.minimize", fake)
    res = api.solve(BASE, method="slsqp")
    assert res.status == Status.NOT_CONVERGED
    assert "rejected" in res.message
    # the message says what the result is first, never the method's own "converged"/"terminated successfully"
    assert res.message.startswith("not converged: rejected by the independent check: ") and "clearance" in res.message
    assert res.message.endswith("(the method reported: SLSQP: Optimization terminated successfully)")


def test_slsqp_claiming_success_at_a_feasible_non_kkt_point_is_demoted(monkeypatch):
    def fake(fun, z0, *a, **k):
        return _FakeResult(z0.copy())  # the sine guess: feasible here, but not stationary

    monkeypatch.setattr("scp_planner.reference.slsqp.minimize", fake)
    res = api.solve(BASE.with_(v_max=5.0), method="slsqp")  # v_max 5: the guess's steps (<= 3.3) are feasible
    assert res.metrics["min_clearance_checked"] >= 0.1 and res.metrics["max_speed"] <= 5.0
    assert res.status == Status.NOT_CONVERGED
    assert "KKT" in res.message


def test_slsqp_odd_status_codes(monkeypatch):
    for code, expect in [(None, Status.SOLVER_ERROR), ("x", Status.SOLVER_ERROR), (7, Status.SOLVER_ERROR),
                         (9, Status.ITERATION_LIMIT)]:
        monkeypatch.setattr("scp_planner.reference.slsqp.minimize", lambda fun, z0, *a, c=code, **k: _FakeResult(z0, status=c))
        assert api.solve(BASE, method="slsqp").status == expect


def test_slsqp_mode_4_is_not_called_infeasible(monkeypatch):
    """'Inequality constraints incompatible' is a local failure: v_max = 1e300 is trivially feasible."""
    monkeypatch.setattr("scp_planner.reference.slsqp.minimize", lambda fun, z0, *a, **k: _FakeResult(
        z0, status=4, success=False, message="Inequality constraints incompatible"))
    res = api.solve(BASE, method="slsqp")
    assert res.status == Status.NOT_CONVERGED and "not a proof" in res.message


def test_multi_robot_slsqp_mode_4_is_not_called_infeasible(monkeypatch):
    """The same for the stacked multi-robot SLSQP (found by the fourth adversarial sweep: a feasible 3-robot
    scene was reported 'infeasible -- SLSQP: Inequality constraints incompatible')."""
    from scp_planner.model.team import MultiProblem, Robot
    from scp_planner.teams import solve_multi

    mp = MultiProblem(robots=(Robot((0, 0), (10, 10)), Robot((10, 0), (0, 10))), steps=10, separation=1.0,
                      v_max=3.0, obstacles=())
    monkeypatch.setattr("scp_planner.reference.slsqp.minimize", lambda fun, z0, *a, **k: _FakeResult(
        z0, status=4, success=False, message="Inequality constraints incompatible"))
    res = solve_multi(mp, method="slsqp")
    assert res.status == Status.NOT_CONVERGED and "not a proof" in res.message


def test_slsqp_uses_the_straight_line_certificate():
    res = api.solve(scenarios.scenario(steps=4, v_max=3.0), method="slsqp")
    assert res.status == Status.INFEASIBLE and res.info["certificate"]["reach"] == 12.0 and res.iterations == 0


def test_no_scaled_retry_off_the_direct_path(monkeypatch):
    # the objective scale applies only where the solver is called on the compiled data: with SCS (problem.solve)
    # the "scaled" retry would be the same solve again, so it is not attempted (found by the review)
    calls = []

    def always_fail(self, solver=None, options=None, **kw):
        calls.append((solver or self.solver, kw.get("objective_scale", 1.0)))
        return _failed(solver or self.solver)

    monkeypatch.setattr(ConvexSubproblem, "solve", always_fail)
    res = api.solve(BASE, solver="SCS")
    assert res.status == Status.SOLVER_ERROR
    assert all(scale == 1.0 for _, scale in calls) and "objective scaled" not in _events(res)


def test_objective_scaling_gives_the_same_subproblem_solution():
    # objective_scale hands Clarabel the objective divided by it: the same minimiser, the duals multiplied back
    from scp_planner.geometry.guesses import initial_guess
    from scp_planner.nlp.program import NLP

    nlp = NLP(BASE)
    sub = ConvexSubproblem(nlp)
    z = BASE.pack(initial_guess(BASE, "straight"))
    sub.update(z, 1.0, 1e4)
    a, b = sub.solve(), sub.solve(objective_scale=1e4)
    assert a.ok and b.ok
    # Clarabel's absolute gap tolerance now applies to an objective 1e4 x smaller: agreement to ~1e-10 x 1e4
    assert np.max(np.abs(a.z - b.z)) <= 1e-5
    assert abs(a.model_value - b.model_value) <= 1e-6 * (1 + abs(a.model_value))
    assert np.max(np.abs(a.dual_obs - b.dual_obs)) <= 1e-4 * (1 + np.max(a.dual_obs))


def test_a_huge_penalty_weight_is_retried_scaled_not_re_posed_for_scs():
    # found by the third adversarial sweep: a T = 4 wall of 126 small disks whose checked points can step over
    # it. From the shortest-path start the penalty reaches its cap (3.1e8) and Clarabel calls every subproblem
    # dual infeasible; each round then re-posed the model for SCS (~0.7 s a round, 9.4 s for the run; 54 s with
    # 251 disks). The same objective divided by the weight is well scaled: Clarabel solves it, no SCS.
    from scp_planner.geometry.guesses import shortest_path_guess
    from scp_planner.model.problem import Problem
    from scp_planner.scp.restarts import solve_scp

    pb = Problem.load(str(Path(__file__).parent / "data" / "hopwall_126.json"))
    res = solve_scp(pb, guess=shortest_path_guess(pb), fallback=False)
    ev = _events(res)
    assert "retrying with the objective scaled" in ev
    assert "falling back to" not in ev
    assert res.status in (Status.INFEASIBLE, Status.CONVERGED, Status.NOT_CONVERGED)  # an honest ending
    full = api.solve(pb)  # with the restarts: the straight-line start steps over the wall
    assert full.status == Status.CONVERGED
    assert full.objective == pytest.approx(25.000983076923, rel=1e-9)
