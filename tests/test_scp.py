"""SCP: matches the SLSQP reference, certified KKT points, honest statuses, convergence behaviour."""

import numpy as np
import pytest

from scp_planner import Collision, Obstacle, Problem, certify, scenario, solve
from scp_planner.nlp.program import NLP

CASES = [(p, b) for p in ("table1", "paper-text", "tables2-5") for b in (0.01, 0.1, 1.0)]


@pytest.mark.parametrize("preset, beta", CASES)
def test_scp_matches_or_beats_slsqp_with_certificate(preset, beta):
    p = scenario("baseline", preset, beta=beta)
    ref = solve(p, method="slsqp")
    res = solve(p, method="scp")
    assert res.status.value == "converged", res.message
    assert res.objective <= ref.objective * (1 + 1e-7)
    assert res.kkt.primal_feasibility <= 1e-9
    # independent check: multipliers estimated by bounded least squares, not the solver's
    indep = certify(NLP(p), p.pack(res.trajectory))
    assert indep.stationarity <= 1e-8
    assert indep.complementarity <= 1e-8
    assert res.kkt.stationarity <= 1e-8  # with the solver's own (mapped / polished) multipliers


@pytest.mark.parametrize("beta", [0.01, 0.1, 1.0])
def test_osqp_qp_form_is_feasible_and_close(beta):
    p = scenario("baseline", "tables2-5", beta=beta)
    soc = solve(p, method="scp")
    qp = solve(p, method="scp", solver="OSQP")
    assert qp.kkt_estimate.primal_feasibility <= 1e-9
    assert qp.metrics["max_speed"] <= p.v_max + 1e-9
    assert abs(qp.objective - soc.objective) <= 1e-3 * abs(soc.objective)
    assert "16-gon" in qp.info["approximation"] and "QP" in qp.info["form"]


def test_accepted_steps_never_raise_the_merit():
    for name in ("baseline", "two-obstacles", "offset"):
        res = solve(scenario(name, "tables2-5", steps=12), method="scp")
        for h in res.history:
            if h["accepted"]:
                assert h["merit"] <= h["merit_before"] + 1e-9 * (1 + abs(h["merit_before"]))


def test_rejection_shrinks_the_trust_radius():
    # continuous mode linearizes at the closest point, which is not conservative: with a huge
    # initial box some full steps over-shoot and must be rejected.
    obs = (Obstacle((8.1159, 8.4723), 0.8578), Obstacle((5.5722, 3.5750), 1.0943), Obstacle((3.7033, 4.1330), 1.3903))
    p = Problem((0, 0), (10, 10), steps=10, beta=0.1, v_max=4.0, obstacles=obs, collision=Collision("continuous", 0, 0.0))
    res = solve(p, method="scp", trust_radius=50.0)
    rejected = [h for h in res.history if not h["accepted"]]
    assert rejected, "expected at least one rejected step"
    for h in rejected:
        nxt = [g for g in res.history if g["iteration"] == h["iteration"] + 1]
        if nxt:
            assert nxt[0]["trust_radius"] < h["trust_radius"]
    assert res.status.value == "converged"
    assert res.metrics["min_clearance_continuous"] >= -1e-9


def test_a_rejected_short_step_shrinks_the_box_to_the_step():
    # a step held far inside the box (by the curvature term) and rejected: the next box is half that
    # step (at most x1000 below the box), not half the box -- one rejection instead of a run of them
    from scp_planner.lab.scenes import make_scene
    from scp_planner.nlp.program import NLP
    from scp_planner.scp.loop import obstacle_free_radius as _obstacle_free_radius

    pb, _ = make_scene(6, 50, seed=0)
    nlp = NLP(pb)
    res = solve(pb, method="scp", guess="shortest", store_iterates=True)
    assert res.status.value == "converged"
    hist = res.history
    checked = 0
    for k, h in enumerate(hist[:-1]):
        pred = h["predicted"]
        if h["accepted"] or pred is None or pred <= 1e-12 * (1 + abs(h["merit_before"])):
            continue
        z = pb.pack(np.asarray(hist[k - 1]["iterate"])) if k else None  # the (unchanged) iterate
        free = _obstacle_free_radius(nlp, z) if z is not None else np.inf
        cap = 0.5 * max(h["step_inf"], 1e-3 * h["trust_radius"])
        assert hist[k + 1]["trust_radius"] <= max(cap, free) * (1 + 1e-12)
        checked += 1
    assert checked >= 1
    # no run of rejections whose steps all stay far inside the box
    run = 0
    for h in hist:
        run = run + 1 if (not h["accepted"] and h["step_inf"] < 0.25 * h["trust_radius"]) else 0
        assert run <= 2


def test_iteration_limit_is_never_converged():
    res = solve(scenario("baseline", "tables2-5"), method="scp", max_iterations=1)
    assert res.status.value == "iteration_limit"
    assert res.iterations == 1 and not res.success


def test_locally_infeasible_case():
    # the preset needs v_max >= ~2.4666; at 2.463 neither certificate applies (T v_max = 14.78 >
    # L = 14.76, the shortest path around the shrunk disk), so SCP must find the infeasibility itself
    # (at v_max = 2.4 the shortest-path certificate of issue 5 now answers without solving)
    res = solve(scenario("baseline", "tables2-5", v_max=2.463), method="scp")
    assert "certificate" not in res.info
    assert res.status.value == "infeasible"
    assert "locally infeasible" in res.message
    assert res.kkt.primal_feasibility > 1e-3


def test_straight_line_certificate():
    res = solve(scenario("baseline", "tables2-5", steps=4, v_max=3.0), method="scp")
    assert res.status.value == "infeasible"
    cert = res.info["certificate"]
    assert cert["reach"] == pytest.approx(12.0) and cert["distance"] == pytest.approx(np.hypot(10, 10))
    assert cert["reach"] < cert["distance"]


def test_history_fields_and_time_split():
    res = solve(scenario("baseline", "tables2-5"), method="scp")
    keys = {"iteration", "objective", "merit", "max_violation", "trust_radius", "ratio", "accepted",
            "penalty_weight", "subproblem_status", "subproblem_solve_time_s", "subproblem_wall_time_s", "wall_time_s"}
    for h in res.history:
        assert keys <= set(h)
    assert res.info["solver_time_s"] <= res.info["cvxpy_wall_time_s"] <= res.solve_time


def test_no_obstacles_is_one_convex_solve_exact():
    p = Problem((0, 0), (6, 3), steps=5, beta=0.5, v_max=3.0)
    res = solve(p, method="scp")
    assert res.status.value == "converged"
    assert np.allclose(res.trajectory, np.linspace((0, 0), (6, 3), 6), atol=1e-7)


def test_user_trajectory_warm_start():
    p = scenario("baseline", "tables2-5")
    first = solve(p, method="scp")
    again = solve(p, method="scp", guess=first.trajectory)
    assert again.status.value == "converged"
    assert again.iterations <= 2
    assert again.objective == pytest.approx(first.objective, rel=1e-10)


def test_other_installed_conic_solver_by_name():
    p = scenario("baseline", "tables2-5")
    res = solve(p, method="scp", solver="SCS")
    ref = solve(p, method="scp")
    assert res.status.value == "converged"  # the polish makes the low-accuracy solver exact
    assert res.objective == pytest.approx(ref.objective, rel=1e-7)


def test_unknown_solver_and_option_are_value_errors():
    p = scenario("baseline")
    with pytest.raises(ValueError, match="solver"):
        solve(p, method="scp", solver="NOPE")
    with pytest.raises(ValueError, match="tolerance"):
        solve(p, method="scp", tolerance=1e-3)
    with pytest.raises(ValueError, match="method"):
        solve(p, method="ipopt")


def test_verbose_prints_the_history_table_and_the_message(capsys):
    from scp_planner.scp.loop import format_history
    from scp_planner.scp.restarts import solve_scp

    res = solve_scp(scenario("baseline", "tables2-5"), verbose=True)
    out = capsys.readouterr().out
    assert format_history(res.history) in out and res.message in out
    assert len(res.history) >= 1


@pytest.mark.parametrize("index", [815, 798])
def test_large_beta_is_polished_to_the_relative_kkt_tolerance(index):
    # beta = 1000 gives cost-Hessian entries ~1e4, so rounding leaves KKT residuals ~1e-11: the Newton
    # polish must not demand 1e-12 absolute (it used to report "did not converge" and SCP ended
    # not_converged with stationarity 1e-7..1e-5 on these soak scenes)
    from scp_planner.lab.soak import case_seed, random_problem
    from scp_planner.reference.slsqp import solve_slsqp

    pb, _ = random_problem(np.random.default_rng(case_seed(0, index)))
    assert pb.beta == 1000.0
    res = solve(pb, method="scp", fallback=False)
    assert res.status.value == "converged", res.message
    assert res.kkt.stationarity <= 1e-8 * res.kkt.grad_scale and res.kkt.primal_feasibility <= 1e-9
    ref = solve_slsqp(pb, guess=res.trajectory)
    assert ref.objective >= res.objective - 1e-6 * (1 + abs(res.objective))


@pytest.mark.slow
def test_obstacle_free_long_horizon_converges_to_the_analytic_optimum():
    """Found by an adversarial sweep: without obstacles at T = 20000 Clarabel reports 'optimal_inaccurate'
    on the ill-conditioned cost (each round only halved the gap) and the Newton polish was refused as
    "moved too far" from the sine, so SCP ended at the iteration limit.  Without keep-out rows the problem
    is convex, so the polish may move as far as it needs: the optimum is the straight line at uniform
    speed, J = |goal - start|^2 / T."""
    T = 20000
    res = solve(Problem(start=(0, 0), goal=(10, 10), steps=T, v_max=3), method="scp")
    assert res.status.value == "converged"
    assert res.objective == pytest.approx(200.0 / T, rel=1e-9)
    assert res.iterations <= 3
    assert any("Newton polish" in (h.get("event") or "") for h in res.history)


def test_osqp_warm_start_across_rounds_changes_no_round_solution(monkeypatch):
    """OSQP starts each round from the last round's solution (mapped to the round's kept rows); the
    solution must be the cold solve's, also when the screened rows change between rounds."""
    from scp_planner.scp.subproblem import ConvexSubproblem

    p = scenario("two-obstacles", "tables2-5", steps=20)
    nlp = NLP(p)
    s = np.linspace(0.0, 1.0, nlp.N)
    z1 = np.concatenate([10 * s, 10 * s])  # the straight line through both disks
    z2 = z1 + 0.6 * np.concatenate([np.sin(np.pi * s), -np.sin(np.pi * s)])
    import osqp

    iters = []
    original = osqp.OSQP.solve

    def counting(self, *a, **k):
        res = original(self, *a, **k)
        iters.append(int(res.info.iter))
        return res

    monkeypatch.setattr(osqp.OSQP, "solve", counting)
    warm = ConvexSubproblem(nlp, solver="OSQP")
    warm.update(z1, 3.0, 100.0)
    first = warm.solve()
    kept1 = warm.data.keep.copy()
    warm.update(z2, 0.4, 100.0)
    assert warm.osqp_warm is not None and not np.array_equal(kept1, warm.data.keep)
    second = warm.solve()
    cold = ConvexSubproblem(nlp, solver="OSQP")
    cold.update(z2, 0.4, 100.0)
    ref = cold.solve()
    assert first.ok and second.ok and ref.ok
    assert np.max(np.abs(second.z - ref.z)) <= 1e-5
    assert abs(second.model_value - ref.model_value) <= 1e-6 * (1 + abs(ref.model_value))
    # the same round solved again from its own solution: the warm start must be used (and mapped right)
    again = warm.solve()
    assert again.ok and np.max(np.abs(again.z - ref.z)) <= 1e-5
    assert len(iters) == 4 and iters[3] < iters[2] / 4, iters  # warm re-solve vs the cold solve of that round
    assert iters[1] < iters[2], iters  # warm across a change of screened rows (mapped): fewer than cold
    assert warm.solve(options={"eps_abs": 1e-8}).ok and iters[4] >= iters[3], iters  # a retry starts cold


def test_coordinates_near_1e9_end_honestly_and_say_why():
    # found by the fourth adversarial sweep: translated by 1e9 the endpoints come back 1-2 ulp (2.4e-7) off, above
    # the absolute feas_tol; the run is not converged, and the message must not say the iterate is feasible only
    from dataclasses import replace

    p = scenario("baseline", "tables2-5")
    s = 1e9
    q = replace(p, start=(p.start[0] + s, p.start[1] + s), goal=(p.goal[0] + s, p.goal[1] + s),
                obstacles=tuple(replace(o, center=(o.center[0] + s, o.center[1] + s)) for o in p.obstacles))
    res = solve(q, fallback=False)  # one run (the restarts end the same way, in 60 s)
    assert res.status.value == "not_converged"
    assert res.kkt_estimate.primal_feasibility > 1e-9  # the endpoint residual the status is judged on
    assert "penalty cap" in res.message and "endpoints off by" in res.message
