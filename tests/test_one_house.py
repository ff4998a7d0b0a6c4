"""One answer for behaviours the single-robot and team stacks used to decide differently, and the options rule."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from scp_planner import Collision, Problem, scenario, solve
from scp_planner.model.team import MultiProblem, Robot
from scp_planner.scp.loop import SCPSettings
from scp_planner.scp.restarts import solve_scp
from scp_planner.scp.subproblem import ConvexSubproblem
from scp_planner.teams import solve_multi
from scp_planner.verify.result import Status

SLACK = 1e-3  # a subproblem "solution" that keeps this slack on every row: the solver never gets feasible


def _open_field(steps: int = 6) -> Problem:
    return Problem(start=(0.0, 0.0), goal=(6.0, 1.0), steps=steps, v_max=3.0, beta=0.1, obstacles=())


def _team() -> MultiProblem:
    return MultiProblem(robots=(Robot((0.0, 0.0), (6.0, 0.0)), Robot((0.0, 3.0), (6.0, 3.0))), separation=1.0,
                        steps=6, v_max=3.0, beta=0.1)


def _stalling(real_solve, ref):
    """Wrap a subproblem's ``solve``: keep the real solution's shape, but stay at the iterate with slack left."""
    def solve(self, *a, **k):
        sol = real_solve(self, *a, **k)
        if not sol.ok:
            return sol
        z = np.array(ref(self), dtype=float)
        return replace(sol, z=z, s_spd=np.full_like(sol.s_spd, SLACK), model_value=sol.model_value)
    return solve


@pytest.mark.parametrize("team", [False, True])
def test_a_feasible_iterate_stalled_at_the_penalty_cap_is_not_converged_for_one_robot_and_a_team(monkeypatch, team):
    # the team stack used to call this 'infeasible' while one robot said 'not_converged': slack left by an
    # inaccurate subproblem at a feasible point proves nothing about feasibility
    # one subproblem class serves both: stall it at the reference point of each round
    real_update = ConvexSubproblem.update

    def update(self, z_ref, *a, **k):
        self.test_z_ref = np.array(z_ref, dtype=float)
        return real_update(self, z_ref, *a, **k)

    monkeypatch.setattr(ConvexSubproblem, "update", update)
    monkeypatch.setattr(ConvexSubproblem, "solve", _stalling(ConvexSubproblem.solve, lambda s: s.test_z_ref))
    if team:
        res = solve_multi(_team(), guess="sine", fallback=False, penalty_max=1e3, polish_kkt=False)
    else:
        res = solve(_open_field(), guess="sine", fallback=False, penalty_max=1e3, polish_kkt=False)
    assert res.status == Status.NOT_CONVERGED, res.message
    assert "stalled at the penalty cap" in res.message and "feasible iterate" in res.message
    assert res.kkt_estimate.primal_feasibility <= 1e-9


def test_a_team_result_with_a_non_finite_point_is_a_solver_error():
    # the team finalize had no non-finite guard: the certificate raised instead of the result saying so
    from scp_planner.nlp.team import MultiNLP
    from scp_planner.verify.finalize import finalize as finalize_multi

    mp = _team()
    nlp = MultiNLP(mp)
    z = mp.pack(np.array([np.linspace(rb.start, rb.goal, mp.steps + 1) for rb in mp.robots]))
    z[3] = np.nan
    res = finalize_multi(mp, nlp, z, method="scp", raw_status=Status.CONVERGED, message="converged", iterations=1,
                         elapsed=0.0, history=[], feas_tol=1e-9, kkt_tol=1e-8, info={})
    assert res.status == Status.SOLVER_ERROR and "not finite" in res.message


def test_the_team_recheck_names_a_separation_the_plan_breaks():
    # each robot's speeds and clearances and the pair separation, from the metrics (code apart from the NLP)
    from scp_planner.verify.team_result import multi_metrics, team_cross_check

    apart = replace(_team(), separation=2.5)
    close = MultiProblem(robots=(Robot((0.0, 0.0), (6.0, 3.0)), Robot((0.0, 3.0), (6.0, 0.0))), separation=2.5,
                         steps=6, v_max=3.0, beta=0.1)
    for p, expect in ((apart, None), (close, "separation")):
        P = np.array([np.linspace(rb.start, rb.goal, p.steps + 1) for rb in p.robots])
        got = team_cross_check(p, multi_metrics(p, P), 1e-9)
        assert (got is None) if expect is None else (expect in got), got
    fast = replace(_team(), v_max=0.9)  # 6 m in 6 steps needs 1.0 per step
    P = np.array([np.linspace(rb.start, rb.goal, fast.steps + 1) for rb in fast.robots])
    assert "robot 0: independent speed check" in team_cross_check(fast, multi_metrics(fast, P), 1e-9)


def test_settings_and_a_settings_keyword_conflict_loudly():
    p = scenario("baseline")
    with pytest.raises(ValueError, match=r"^max_iterations: given together with settings="):
        solve(p, settings=SCPSettings(), max_iterations=1)
    with pytest.raises(ValueError, match=r"^kkt_tol: given together with settings="):
        solve(p, settings=SCPSettings(), kkt_tol=1e-8)  # even at its default value: solve() sees it was passed
    with pytest.raises(ValueError, match=r"^polish_kkt: given together with settings=.*settings\.polish"):
        solve_scp(p, settings=SCPSettings(), polish_kkt=False)
    capped = solve(p, settings=SCPSettings(max_iterations=1), fallback=False)
    assert capped.iterations == 1 and capped.status == Status.ITERATION_LIMIT
    same = solve(p, settings=SCPSettings())
    plain = solve(p)
    assert same.status == plain.status and same.objective == plain.objective and same.iterations == plain.iterations


def test_every_program_meets_the_written_interface_and_declares_its_layout():
    # consumers read programs through nlp.interface.Program, never by type: the capabilities are declared
    from scp_planner.nlp.interface import Program
    from scp_planner.nlp.program import NLP
    from scp_planner.nlp.team import MultiNLP

    one, team = NLP(scenario("baseline")), MultiNLP(_team())
    for prog in (one, team):
        assert isinstance(prog, Program)
        z = np.zeros(prog.n)
        rows = np.arange(prog.m)
        r, c, v = prog.ineq_jac_triplets(z + 0.1, rows)
        G = prog.ineq_jac(z + 0.1).toarray()
        dense = np.zeros((rows.size, prog.n))
        np.add.at(dense, (r, c), v)
        assert np.allclose(dense, G, rtol=0, atol=1e-12)
    assert one.robot_layout and not team.robot_layout and not team.convex
    assert not one.convex and NLP(_open_field()).convex


def test_solve_takes_a_team_as_it_takes_one_robot():
    from scp_planner.model.team import multi_scenario

    mp = multi_scenario("swap", steps=8)
    via_solve, direct = solve(mp), solve_multi(mp)
    assert via_solve.status == direct.status == Status.CONVERGED
    assert via_solve.objective == direct.objective and via_solve.iterations == direct.iterations
    assert solve(mp, method="slsqp", maxiter=3).method == "slsqp"
    with pytest.raises(ValueError, match="^global_search: not available for a team"):
        solve(mp, global_search=True)
    with pytest.raises(ValueError, match="^method: unknown"):
        solve(mp, method="ipopt")


def test_the_solve_command_takes_a_team_scenario_as_solve_multi_does(tmp_path, capsys):
    import json

    from scp_planner.cli.main import main

    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["solve", "--scenario", "swap", "--steps", "8", "--out", str(a)]) == 0
    assert main(["solve-multi", "--scenario", "swap", "--steps", "8", "--out", str(b)]) == 0
    ra, rb = json.loads(a.read_text()), json.loads(b.read_text())
    assert ra["status"] == rb["status"] == "converged" and ra["objective"] == rb["objective"]
    assert len(ra["trajectories"]) == 2
    assert main(["solve", "--scenario", "swap", "--preset", "table1"]) == 2
    assert "--preset: only applies to a single-robot --scenario" in capsys.readouterr().err


def test_review_fixes_settings_rule_and_team_entry_errors():
    p = scenario("baseline")
    # by value: a keyword equal to its default is not a conflict when solve_scp is called directly
    assert solve_scp(p, settings=SCPSettings(), penalty=100, max_iterations=np.int64(100)).status == Status.CONVERGED
    with pytest.raises(ValueError, match="^settings: expected an SCPSettings"):
        solve(p, settings="bad", penalty=5.0)  # the bad settings object is named first
    from scp_planner.model.team import multi_scenario

    mp = multi_scenario("swap", steps=6)
    with pytest.raises(ValueError, match="^method: unknown"):
        solve(mp, method=[1])
    assert solve(mp, global_search=np.False_).status == Status.CONVERGED
    with pytest.raises(ValueError, match="^ftol: must be a positive finite number"):
        solve(mp, method="slsqp", ftol=10**400)
    with pytest.raises(ValueError, match="^fallback: must be True or False"):
        solve(mp, fallback=1)


def _crossing_team(n_robots: int, seed: int) -> MultiProblem:
    """Robots on a circle going to the antipodal point among 3 seeded disks (every path crosses the middle)."""
    from scp_planner import Obstacle

    rng = np.random.default_rng([7, n_robots, seed])
    c = np.array([5.0, 5.0])
    ang = rng.uniform(0, 2 * np.pi) + np.pi * np.arange(n_robots) / n_robots + rng.uniform(-0.15, 0.15, n_robots)
    u = np.stack([np.cos(ang), np.sin(ang)], 1)
    ends = np.vstack([c + 5 * u, c - 5 * u])
    obs = []
    while len(obs) < 3:
        ctr, r = c + rng.uniform(-2.5, 2.5, 2), float(rng.uniform(0.5, 1.2))
        if np.all(np.linalg.norm(ends - ctr, axis=1) > r + 1.0):
            obs.append(Obstacle((float(ctr[0]), float(ctr[1])), r))
    return MultiProblem(robots=tuple(Robot(tuple(c + 5 * v), tuple(c - 5 * v)) for v in u), separation=1.0,
                        steps=12, beta=0.1, v_max=2.5, obstacles=tuple(obs), collision=Collision("sampled", 2, 0.1))


@pytest.mark.parametrize("n_robots,seed", [(2, 0), (2, 1), (3, 0), (3, 1)])
def test_a_team_takes_the_direct_path_the_layout_cache_and_osqp(n_robots, seed):
    # one subproblem for one robot or a team: the team's rounds are solved on the compiled data (no
    # problem.solve), a second team of the same structure reuses the compiled layout, and OSQP (the speed cone
    # as an inscribed polygon) reaches a certified point the independent check accepts
    from scp_planner.scp.layout import clear_layout_cache

    mp = _crossing_team(n_robots, seed)
    clear_layout_cache()
    first = solve_multi(mp, fallback=False)
    assert first.history and all(h["subproblem_path"] == "direct" for h in first.history)
    assert first.info["model_cache_hit"] is False
    moved = mp.with_(robots=tuple(Robot((r.start[0] + 0.5, r.start[1]), (r.goal[0] + 0.5, r.goal[1])) for r in mp.robots))
    again = solve_multi(moved, fallback=False)
    assert again.info["model_cache_hit"] is True
    osqp = solve_multi(mp, solver="OSQP", fallback=False)
    assert osqp.info["form"].startswith("QP") and osqp.history[0]["solver"] == "OSQP"
    for res in (first, osqp):
        if res.status == Status.CONVERGED:
            _check_team_plan(mp, res.trajectory)
    assert first.status == Status.CONVERGED or osqp.status == Status.CONVERGED


def _check_team_plan(mp: MultiProblem, X: np.ndarray, tol: float = 1e-7) -> None:
    """Speeds, clearances and separations of a team plan ``(R, T+1, 2)`` at every checked point, written apart
    from the package."""
    k = mp.collision.points_per_segment
    fr = np.arange(k + 2) / (k + 1)  # both ends and the sampled points of every segment
    P = X[:, :-1, None, :] * (1 - fr)[None, None, :, None] + X[:, 1:, None, :] * fr[None, None, :, None]
    assert np.all(np.linalg.norm(np.diff(X, axis=1), axis=2) <= mp.v_max + tol)
    for o in mp.obstacles:
        assert np.all(np.linalg.norm(P - np.asarray(o.center), axis=3) >= o.radius + mp.collision.margin - tol)
    for a in range(len(X)):
        for b in range(a + 1, len(X)):
            assert np.all(np.linalg.norm(P[a] - P[b], axis=2) >= mp.separation - tol)


def test_a_team_takes_the_settings_by_the_one_rule():
    # the team's SCP had its own keyword list (no settings=, no polygon_sides); now the one settings rule
    mp = _team()
    with pytest.raises(ValueError, match=r"^max_iterations: given together with settings="):
        solve_multi(mp, settings=SCPSettings(), max_iterations=1)
    with pytest.raises(ValueError, match=r"^second_order: unknown option"):  # no curvature term for a team yet
        solve_multi(mp, second_order=False)
    capped = solve_multi(mp, settings=SCPSettings(max_iterations=1), fallback=False)
    assert capped.status == Status.ITERATION_LIMIT and capped.iterations == 1
    coarse = solve_multi(mp, solver="OSQP", polygon_sides=8, fallback=False)
    assert "8-gon" in coarse.info["approximation"]


def test_a_team_validates_its_options_as_one_robot_does():
    # review findings: the team skipped the one robot's option checks (a bad solver option fell back to SCS
    # every round and said converged; a bool-ish polish flag, an oversize polygon or an edited settings object
    # went through), and the tail rules a team's polish does not read were silently ignored
    mp = _team()
    bad = [("polish_kkt", dict(polish_kkt="yes")), ("polygon_sides", dict(solver="OSQP", polygon_sides=5000)),
           ("max_iterations", dict(max_iterations=10**9)), ("solver_options", dict(solver_options={"bogus_opt": 1}))]
    for field, kw in bad:
        with pytest.raises(ValueError, match=f"^{field}:"):
            solve_multi(mp, **kw)
    s = SCPSettings()
    s.feas_tol = -1.0  # edited after construction: re-validated before solving
    with pytest.raises(ValueError, match="^feas_tol"):
        solve_multi(mp, settings=s)
    from scp_planner.scp.loop import TailRules

    with pytest.raises(ValueError, match="^settings.tail_rules"):
        solve_multi(mp, settings=SCPSettings(tail_rules=TailRules(significant=0.0)))


def test_the_team_size_refusal_counts_the_polygon_form():
    # OSQP's speed rows are polygon_sides half-planes each: the estimate counts them (it counted one cone)
    from scp_planner.scp.team_loop import check_multi_scp_size

    two = MultiProblem(robots=(Robot((0, 0), (10, 0)), Robot((10, 0.5), (0, 0.5))), separation=1.0, steps=60000,
                       beta=0.1, v_max=30.0 / 60000, collision=Collision("waypoints", 0, 0.0))
    check_multi_scp_size(two)  # cones: about 0.6 GB
    with pytest.raises(ValueError, match="would need about"):
        check_multi_scp_size(two, polygon_sides=64)  # 64-gons: about 5 GB
