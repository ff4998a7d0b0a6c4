"""One answer for behaviours the single-robot and team stacks used to decide differently, and the options rule."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from scp_planner import Problem, scenario, solve
from scp_planner.model.team import MultiProblem, Robot
from scp_planner.scp.loop import SCPSettings
from scp_planner.scp.restarts import solve_scp
from scp_planner.scp.subproblem import ConvexSubproblem
from scp_planner.scp.team_subproblem import MultiSubproblem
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
    if team:
        monkeypatch.setattr(MultiSubproblem, "solve", _stalling(MultiSubproblem.solve, lambda s: s.z_ref.value))
        res = solve_multi(_team(), guess="sine", fallback=False, penalty_max=1e3, polish_kkt=False)
    else:
        real_update = ConvexSubproblem.update

        def update(self, z_ref, *a, **k):
            self.test_z_ref = np.array(z_ref, dtype=float)
            return real_update(self, z_ref, *a, **k)

        monkeypatch.setattr(ConvexSubproblem, "update", update)
        monkeypatch.setattr(ConvexSubproblem, "solve", _stalling(ConvexSubproblem.solve, lambda s: s.test_z_ref))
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
