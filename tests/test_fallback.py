"""The shortest-path fallback of solve_scp and the audit's relative KKT scale."""

import numpy as np
import pytest

from scp_planner import Problem, api
from scp_planner.geometry.guesses import shortest_path_guess
from scp_planner.lab.global_bench import random_scene
from scp_planner.model.scenarios import scenario
from scp_planner.nlp.program import NLP
from scp_planner.reference.slsqp import solve_slsqp
from scp_planner.scp.restarts import solve_scp
from scp_planner.verify.audit import audit, gradient_scale


@pytest.mark.parametrize("index", [4, 23, 27])
def test_fallback_turns_a_failed_sine_start_into_a_certified_point(index):
    pb = random_scene(np.random.default_rng([0, index]))  # feasible scenes where the sine start fails
    first = solve_scp(pb, fallback=False)
    assert first.status.value in ("infeasible", "iteration_limit", "not_converged")
    assert "certificate" not in first.info  # a local failure, not a proof
    res = api.solve(pb)
    assert res.status.value == "converged"
    fb = res.info["fallback"]
    assert fb["first_status"] == first.status.value and fb["status"] == "converged"
    a = audit(res)
    assert a["feasible"] and a["kkt_ok"] and not a["false_success"]
    # the point is a real local minimum: SLSQP started there does not find anything lower
    ref = solve_slsqp(pb, guess=res.trajectory)
    assert ref.objective >= res.objective - 1e-6 * (1 + abs(res.objective))
    # the times count both runs (the benchmark's solver column had only the returned run's): the first run's
    # rounds are not in the returned history, but their solver time is in info
    own = sum(h["subproblem_solve_time_s"] for h in res.history)
    assert fb["first_iterations"] >= 1 and res.info["solver_time_s"] > own * (1 + 1e-9)
    assert res.info["subproblem_wall_time_s"] >= res.info["solver_time_s"]
    assert res.info["rounds_all_runs"] == fb["first_iterations"] + res.iterations


def test_no_fallback_for_arrays_certificates_or_when_off():
    pb = random_scene(np.random.default_rng([0, 4]))
    g = shortest_path_guess(pb)
    assert g.shape == (pb.steps + 1, 2)
    # every waypoint of the guess is outside every keep-out disk
    nlp = NLP(pb)
    assert np.max(nlp.ineq(pb.pack(g))[nlp.T:][nlp.checks.alpha == 0], initial=-1) < 0
    bad = np.linspace(pb.start, pb.goal, pb.steps + 1)
    r = solve_scp(pb, guess=bad, max_iterations=2)  # a given array is used as it is
    assert "fallback" not in r.info
    cert = solve_scp(scenario("baseline", "tables2-5", v_max=2.4))
    assert cert.status.value == "infeasible" and "certificate" in cert.info and "fallback" not in cert.info
    off = solve_scp(pb, fallback=False)
    assert "fallback" not in off.info


def test_audit_gradient_scale_matches_the_nlp_gradient():
    rng = np.random.default_rng(7)
    for T, beta in ((1, 0.5), (2, 0.3), (9, 0.0), (30, 1000.0)):
        pb = scenario("baseline", "tables2-5", steps=T, beta=beta)
        P = rng.normal(size=(T + 1, 2)) * 3
        ref = max(1.0, float(np.max(np.abs(NLP(pb).gradient(pb.pack(P))))))
        assert gradient_scale(pb, P) == pytest.approx(ref, rel=1e-12)


def test_fallback_option_is_validated_and_has_a_cli_switch(tmp_path, capsys):
    from scp_planner.cli.main import main

    pb = random_scene(np.random.default_rng([0, 4]))
    with pytest.raises(ValueError, match="fallback"):
        api.solve(pb, fallback="yes")
    path = tmp_path / "pb.json"
    path.write_text(pb.to_json())
    out = tmp_path / "r.json"
    code = main(["solve", str(path), "--no-fallback", "--out", str(out)])
    assert code == 1  # the sine start alone ends locally infeasible on this scene
    code = main(["solve", str(path), "--out", str(out)])
    assert code == 0
    assert main(["solve", str(path), "--method", "slsqp", "--no-fallback"]) == 2
    assert "--no-fallback: only applies" in capsys.readouterr().err


def test_continuous_mode_restarts_from_the_sampled_relaxation():
    # soak scene 779: continuous checks, a large moving disk; from the sine (and from the shortest path) SCP
    # ends uncertified at violation ~0.17.  The sampled relaxation's solution restarts it to a certified point.
    from scp_planner.lab.soak import case_seed, random_problem

    pb, _ = random_problem(np.random.default_rng(case_seed(0, 779)))
    assert pb.collision.mode == "continuous" and any(o.moving for o in pb.obstacles)
    first = solve_scp(pb, fallback=False)
    assert first.status.value != "converged"
    res = solve_scp(pb)
    assert res.status.value == "converged"
    note = res.info["sampled_start"]
    assert note["relaxation_status"] == "converged" and note["status"] == "converged"
    # every earlier restart is still reported, and the time of every run is counted
    assert res.info["fallback"]["status"] != "converged" and res.info["straight_start"]["status"] != "converged"
    assert res.solve_time >= note["time_s"] + res.info["straight_start"]["time_s"]
    a = audit(res)
    assert a["feasible"] and a["kkt_ok"] and not a["false_success"]
    # independent check of the continuous constraint: every segment's closest approach to every moving disk
    P, T = res.trajectory, pb.steps
    for o in pb.obstacles:
        c0, v = np.asarray(o.center), np.asarray(o.velocity)
        for t in range(T):
            s = np.linspace(0.0, 1.0, 401)
            p = (1 - s)[:, None] * P[t] + s[:, None] * P[t + 1]
            c = c0 + (t + s)[:, None] * v
            assert np.min(np.hypot(*(p - c).T)) >= o.radius + pb.collision.margin - 1e-7


def test_no_sampled_restart_outside_continuous_mode_or_when_off():
    pb = random_scene(np.random.default_rng([0, 3]))
    assert pb.collision.mode != "continuous"
    assert "sampled_start" not in solve_scp(pb).info
    from scp_planner.lab.soak import case_seed, random_problem

    pc, _ = random_problem(np.random.default_rng(case_seed(0, 779)))
    assert "sampled_start" not in solve_scp(pc, fallback=False).info


S349 = {"start": [0.0, 0.0], "goal": [10.0, 0.0], "steps": 4, "beta": 0.0, "v_max": 2.625,
        "obstacles": [{"center": [2.508547368402264, 0.2795864395930998], "radius": 0.9753502447954472,
                       "velocity": [0.0, -3.6878881697009094]},
                      {"center": [2.237633468531791, 0.6973043141950512], "radius": 0.8433835716676892,
                       "velocity": [0.0, -4.669055222080498]},
                      {"center": [2.444966586904442, 1.5728749459203923], "radius": 1.0118740718227746,
                       "velocity": [0.0, -2.8098913874327263]}],
        "collision": {"mode": "sampled", "points_per_segment": 2, "margin": 0.0}}
OVERLAP = {"start": [0, 0], "goal": [10, 0], "steps": 6, "beta": 0.1, "v_max": 1.6833333333333333,
           "obstacles": [{"center": [5, 0.9995], "radius": 1}, {"center": [5, -0.9995], "radius": 1}],
           "collision": {"mode": "waypoints"}}


@pytest.mark.parametrize("d", [S349, OVERLAP], ids=["moving-disks", "overlap-stepped-over"])
def test_straight_line_start_after_the_shortest_path_fallback(d):
    """Found by an adversarial sweep: feasible scenes that SCP called (locally) infeasible from the sine and
    from the shortest path (three moving disks crossing the line: no static disk, so no shortest path; two
    overlapping disks whose overlap the waypoints can step over, while T v_max is too short to go round)."""
    pb = Problem.from_dict(d)
    first = solve_scp(pb, fallback=False)
    assert first.status.value == "infeasible" and "certificate" not in first.info
    res = api.solve(pb)
    assert res.status.value == "converged"
    assert res.info["straight_start"]["status"] == "converged"
    a = audit(res)  # independent feasibility and KKT check of the returned point
    assert a["feasible"] and a["kkt_ok"] and not a["false_success"]
    ref = solve_slsqp(pb, guess=res.trajectory)
    assert ref.objective >= res.objective - 1e-6 * (1 + abs(res.objective))


# found by the fourth adversarial sweep: two moving disks' scene (continuous mode, T = 2) that the sine, the
# shortest path, the straight line and the sampled relaxation all leave locally infeasible; it is feasible
MOVING_T2 = {"start": [0.0, 0.0], "goal": [8.814587582068519, -6.3009248175679655], "steps": 2, "beta": 0.1,
             "v_max": 7.053778909750466, "collision": {"mode": "continuous", "points_per_segment": 0, "margin": 0.1},
             "obstacles": [
                 {"center": [5.3832308123179375, -3.3491809734870768], "radius": 0.3745629511363137,
                  "velocity": [-0.7402095374937365, 1.2537073277763058]},
                 {"center": [2.1502437074552563, -3.809543445996317], "radius": 0.6395779916042894,
                  "velocity": [-0.43798807560230063, -0.20689292471224427]},
                 {"center": [3.9594492451073635, -1.6681951350565662], "radius": 0.684638183374772,
                  "velocity": [-0.06463918515716598, -0.027329919259176834]},
                 {"center": [3.34714150125132, -3.9183545907257717], "radius": 2.052401443030547,
                  "velocity": [-0.149171279637665, 0.07184893040224091]}]}


def test_seeded_random_starts_after_every_other_start():
    from independent import assert_feasible_independently

    p = Problem.from_dict(MOVING_T2)
    res = api.solve(p)
    assert res.status.value == "converged", res.message
    assert_feasible_independently(res)
    note = res.info["random_starts"]
    assert note["first_status"] == "infeasible" and note["tried"][-1]["status"] == "converged"
    assert "random start" in res.message
    for key in ("straight_start", "sampled_start"):  # the chain ran first (no static disk: no shortest path)
        assert key in res.info
    again = api.solve(p)  # seeded: the same answer
    assert again.objective == res.objective and np.array_equal(again.trajectory, res.trajectory)


def test_random_starts_only_for_named_guesses_small_problems_and_with_fallback():
    from scp_planner.scp import restarts as scp

    p = Problem.from_dict(MOVING_T2)
    assert "random_starts" not in api.solve(p, fallback=False).info
    off = api.solve(p, random_starts=False)
    assert off.status.value != "converged" and "random_starts" not in off.info and "sampled_start" in off.info
    with pytest.raises(ValueError, match="random_starts"):
        api.solve(p, random_starts="yes")
    from scp_planner.geometry.guesses import straight_guess

    arr = api.solve(p, guess=straight_guess(p))  # an array is used as it is: no restarts of any kind
    assert arr.status.value != "converged" and not any(k in arr.info for k in ("fallback", "random_starts"))
    G = scp.random_start_guess(p, 0)
    assert np.array_equal(G[0], p.start) and np.array_equal(G[-1], p.goal)
    assert np.array_equal(G, scp.random_start_guess(p, 0)) and not np.array_equal(G, scp.random_start_guess(p, 1))
    assert scp.random_starts_affordable(p) and not scp.random_starts_affordable(p, "OSQP")
    for steps in (scp.RANDOM_START_MAX_STEPS + 1, scp.RANDOM_START_MAX_SIZE // 4 + 1):
        assert not scp.random_starts_affordable(Problem.from_dict({**MOVING_T2, "steps": steps}))


def test_random_starts_run_without_the_fallback_solvers(monkeypatch):
    # a last-ditch start whose subproblems Clarabel cannot solve is not worth SCS's rounds (measured: the baseline
    # translated by 1e9 took 60 s with them, 5.5 s without); the earlier starts keep the whole solver chain
    from scp_planner.scp import restarts as scp

    calls = []
    original = scp.loop.run_scp

    def spy(problem, guess, settings, **kw):
        calls.append(kw.get("solver_fallbacks", True))
        return original(problem, guess, settings, **kw)

    monkeypatch.setattr(scp.loop, "run_scp", spy)
    res = api.solve(Problem.from_dict(MOVING_T2))
    n_random = len(res.info["random_starts"]["tried"])
    assert n_random >= 1 and calls[-n_random:] == [False] * n_random
    assert all(calls[:-n_random])


# the sixth adversarial sweep's scene: three moving disks, T = 12; every SCP start (sine, shortest path, straight
# line, four random starts, every homotopy class) ends locally infeasible or at the iteration limit, SLSQP from
# the sine converges
MOVING_SLSQP = {
    "start": [0.0, 0.0], "goal": [10.0, -1.7323329482819951], "steps": 12, "beta": 1.0, "v_max": 2.5364900829478993,
    "obstacles": [
        {"center": [4.818291527491286, -1.3829551378431901], "radius": 1.4755068728839393,
         "velocity": [0.0751822576264572, 0.08151262545941107]},
        {"center": [3.1308656836618147, -0.11681156619856156], "radius": 0.7995022391816311,
         "velocity": [-0.014550374623834114, -0.0950013510674343]},
        {"center": [1.8531804117649993, -3.2420249333298794], "radius": 1.4190921224594069,
         "velocity": [0.3764126846073962, 0.5088541627190991]}],
    "collision": {"mode": "sampled", "points_per_segment": 3, "margin": 0.0}}


@pytest.mark.slow
def test_slsqp_start_last_in_the_chain_and_in_the_global_search():
    from independent import assert_feasible_independently

    from scp_planner.scp import restarts as scp

    p = Problem.from_dict(MOVING_SLSQP)
    ref = solve_slsqp(p)
    assert ref.status.value == "converged" and ref.objective == pytest.approx(9.532388, rel=1e-6)
    res = api.solve(p)
    assert res.status.value == "converged", res.message
    assert_feasible_independently(res)
    assert res.objective == pytest.approx(ref.objective, rel=1e-7)
    note = res.info["slsqp_start"]
    assert note["slsqp_status"] == "converged" and note["status"] == "converged"
    assert res.info["random_starts"]["status"] == "none converged"  # it ran last, after everything else
    assert "SLSQP's point" in res.message
    g = api.solve(p, global_search=True)
    assert g.status.value == "converged" and g.objective == pytest.approx(ref.objective, rel=1e-7)
    assert any(r["source"] == "SLSQP point" and r["status"] == "converged" for r in g.info["classes"])
    off = api.solve(p, random_starts=False)  # the last-ditch starts are off together
    assert "slsqp_start" not in off.info and off.status.value != "converged"
    assert scp.slsqp_start_affordable(p)
    assert not scp.slsqp_start_affordable(Problem.from_dict({**MOVING_SLSQP, "steps": scp.SLSQP_START_MAX_STEPS + 1}))


def test_slsqp_iterates_do_not_depend_on_blas_threads():
    """The reference solve pins BLAS to one thread (scp_planner.reference.blas): on this scene two OpenBLAS threads gave
    J = 1.8e10 (not converged, 124 iterations) and one thread the certified 9.5324 (136) without the pin."""
    from threadpoolctl import threadpool_info, threadpool_limits

    p = Problem.from_dict(MOVING_SLSQP)
    runs = []
    for n in (1, 2):
        with threadpool_limits(limits=n, user_api="blas"):
            runs.append(solve_slsqp(p))
            # restored after the solve (scipy's and numpy's OpenBLAS; other BLAS builds may stay single-threaded)
            assert all(i["num_threads"] == n for i in threadpool_info() if "scipy_openblas" in i["filepath"])
    assert runs[0].iterations == runs[1].iterations and np.array_equal(runs[0].trajectory, runs[1].trajectory)
    assert runs[1].status.value == "converged"
