"""Several robots planned together: separation, limits, KKT, and the one-at-a-time baseline.

Feasibility is re-checked here from the returned trajectories alone (no library code).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from scp_planner import Collision
from scp_planner.model.team import MultiProblem, multi_scenario
from scp_planner.nlp.team import MultiNLP
from scp_planner.teams import solve_multi
from scp_planner.verify.kkt import certify

FEAS = 1e-7
KKT = 1e-8


def _check_times(T: int, col: Collision) -> np.ndarray:
    t = list(range(T + 1))
    if col.mode == "sampled":
        k = col.points_per_segment
        t += [i + j / (k + 1) for i in range(T) for j in range(1, k + 1)]
    return np.array(sorted(t), dtype=float)


def _at(P: np.ndarray, t: np.ndarray) -> np.ndarray:
    s = np.arange(len(P))
    return np.stack([np.interp(t, s, P[:, 0]), np.interp(t, s, P[:, 1])], axis=1)


def _segment_pair_min(Pa: np.ndarray, Pb: np.ndarray) -> float:
    best = np.inf
    for i in range(len(Pa) - 1):
        w = Pa[i] - Pb[i]
        e = (Pa[i + 1] - Pa[i]) - (Pb[i + 1] - Pb[i])
        ss = [0.0, 1.0] + ([min(1.0, max(0.0, -(w @ e) / (e @ e)))] if e @ e > 0 else [])
        best = min(best, min(np.linalg.norm(w + s * e) for s in ss))
    return best


def assert_multi_feasible(mp: MultiProblem, trajs: np.ndarray, tol: float = FEAS) -> float:
    """Endpoints, each robot's speed limit, keep-out and pairwise separation at every checked
    time (plus the exact segment-pair closest approach in continuous mode).  Returns the
    smallest pair distance at the checked times."""
    trajs = np.asarray(trajs, dtype=float)
    t = _check_times(mp.steps, mp.collision)
    for r, rob in enumerate(mp.robots):
        P = trajs[r]
        assert np.abs(P[0] - rob.start).max() <= tol and np.abs(P[-1] - rob.goal).max() <= tol
        v = mp.v_max if rob.v_max is None else rob.v_max
        assert np.linalg.norm(np.diff(P, axis=0), axis=1).max() <= v + tol, f"robot {r} speed"
        for o in mp.obstacles:
            c = np.array(o.center) + t[:, None] * np.array(o.velocity)
            assert np.linalg.norm(_at(P, t) - c, axis=1).min() >= o.radius + mp.collision.margin - tol
    best = np.inf
    for a in range(len(mp.robots)):
        for b in range(a + 1, len(mp.robots)):
            d = np.linalg.norm(_at(trajs[a], t) - _at(trajs[b], t), axis=1).min()
            if mp.collision.mode == "continuous":
                d = min(d, _segment_pair_min(trajs[a], trajs[b]))
            best = min(best, d)
            assert d >= mp.separation - tol, f"robots {a},{b} {d:.6g} m apart < {mp.separation}"
    return best


# ---------------------------------------------------------------- the 3-robot scene
@pytest.mark.parametrize("mode", [pytest.param("sampled", marks=pytest.mark.slow), "continuous"])
def test_three_robots_converge_separated_and_one_at_a_time_collides(mode):
    mp = multi_scenario("swap3", collision=Collision(mode=mode, points_per_segment=4, margin=0.1))
    assert mp.n_robots == 3
    res = solve_multi(mp, method="scp")
    assert res.success, res.message
    assert res.kkt.stationarity <= KKT and res.kkt.complementarity <= KKT and res.kkt.dual_feasibility <= KKT
    assert res.kkt.primal_feasibility <= 1e-9
    d_joint = assert_multi_feasible(mp, res.trajectories)
    # separation is what shapes the joint plan: at least one pair sits on the limit
    assert d_joint == pytest.approx(mp.separation, abs=1e-7)
    assert any(lbl.startswith("separation") for lbl in res.kkt.active_set)
    # the certificate is reproducible from the trajectories alone
    nlp = MultiNLP(mp)
    assert certify(nlp, mp.pack(res.trajectories)).stationarity <= 1e-6
    # one robot at a time: every robot is optimal alone, but together they collide
    ind = solve_multi(mp, method="independent")
    assert all(r["status"] == "converged" for r in ind.info["robots"])
    assert ind.status.value == "not_converged" and "separation" in ind.message
    t = _check_times(mp.steps, mp.collision)
    P = ind.trajectories
    d_ind = min(np.linalg.norm(_at(P[a], t) - _at(P[b], t), axis=1).min() for a in range(3) for b in range(a + 1, 3))
    assert d_ind < mp.separation
    assert ind.metrics["min_pair_distance_checked"] == pytest.approx(d_ind, abs=1e-9)
    # each robot alone is a relaxation of the joint problem: cooperation can only cost more
    assert res.objective >= ind.objective - 1e-9
    # SLSQP on the same stacked problem: from the same guess it may reach another local
    # minimum (both are checked); restarted from SCP's answer it finds nothing lower, and
    # SCP restarted from SLSQP's answer certifies that point (a KKT point to 1e-8)
    ref = solve_multi(mp, method="slsqp")
    assert ref.success, ref.message
    assert_multi_feasible(mp, ref.trajectories, tol=1e-6)
    again = solve_multi(mp, method="slsqp", guess=res.trajectories)
    assert again.objective >= res.objective * (1 - 1e-7)
    back = solve_multi(mp, method="scp", guess=ref.trajectories)
    assert back.success, back.message
    assert back.objective == pytest.approx(ref.objective, rel=1e-6)
    # per-robot metrics are the single-robot metrics of each trajectory
    assert len(res.metrics["robots"]) == 3
    for r in range(3):
        assert res.metrics["robots"][r]["max_speed"] <= mp.v_max + 1e-9


def test_swap_sine_guess_goes_around_and_one_at_a_time_meets_head_on():
    mp = multi_scenario("swap")
    res = solve_multi(mp, method="scp")
    assert res.success, res.message
    assert_multi_feasible(mp, res.trajectories)
    ind = solve_multi(mp, method="independent")
    # alone, both robots take the paper's path (one reversed) and meet at the midpoint
    assert ind.metrics["min_pair_distance_waypoints"] < 1e-6
    assert not ind.success


def test_separation_binding_from_the_straight_guess_matches_slsqp():
    """Head-on start (both robots on the diagonal): separation and obstacle rows both bind."""
    mp = multi_scenario("swap", collision=Collision(mode="continuous", margin=0.1))
    a = solve_multi(mp, method="scp", guess="straight")
    b = solve_multi(mp, method="slsqp", guess="straight")
    assert a.success and b.success
    assert_multi_feasible(mp, a.trajectories)
    assert a.objective == pytest.approx(b.objective, rel=1e-6)
    assert a.metrics["min_pair_distance_continuous"] == pytest.approx(1.0, abs=1e-7)


def test_moving_obstacle_and_per_robot_speed_limit():
    mp = MultiProblem.from_dict({
        "robots": [{"start": [0, 0], "goal": [10, 10]}, {"start": [0, 10], "goal": [10, 0], "v_max": 2.2}],
        "separation": 1.2, "steps": 8, "beta": 0.1, "v_max": 3.0,
        "obstacles": [{"center": [9, 1], "radius": 1.2, "velocity": [-1.0, 1.0]}],
        "collision": {"mode": "sampled", "points_per_segment": 3, "margin": 0.1},
    })
    res = solve_multi(mp, method="scp")
    assert res.success, res.message
    assert res.kkt.stationarity <= KKT
    assert_multi_feasible(mp, res.trajectories)
    assert res.metrics["robots"][1]["max_speed"] <= 2.2 + 1e-9


# ---------------------------------------------------------------- model and interface
def test_nlp_derivatives_match_finite_differences():
    rng = np.random.default_rng(3)
    for mode in ("sampled", "continuous"):
        mp = multi_scenario("swap3", steps=5, collision=Collision(mode=mode, points_per_segment=2, margin=0.1))
        nlp = MultiNLP(mp)
        P = np.array([np.linspace(r.start, r.goal, 6) for r in mp.robots]) + rng.normal(0, 1.0, (3, 6, 2))
        z = mp.pack(P)
        h = 1e-6
        E = np.eye(nlp.n)
        Jfd = np.array([(nlp.ineq(z + h * e) - nlp.ineq(z - h * e)) / (2 * h) for e in E]).T
        assert np.abs(nlp.ineq_jac(z).toarray() - Jfd).max() < 1e-6
        mu = rng.uniform(0, 1, nlp.m)
        lam = np.zeros(nlp.A_eq.shape[0])
        Hfd = np.array([(nlp.lagrangian_gradient(z + h * e, lam, mu) - nlp.lagrangian_gradient(z - h * e, lam, mu)) / (2 * h)
                        for e in E]).T
        assert np.abs(nlp.lagrangian_hessian(z, mu).toarray() - Hfd).max() < 1e-5
        assert len(nlp.constraint_labels()) == nlp.m == nlp.n_speed + nlp.n_keepout + nlp.n_sep


def test_json_round_trip_and_result_schema(tmp_path):
    mp = multi_scenario("swap3")
    assert MultiProblem.from_json(mp.to_json()) == mp
    res = solve_multi(mp, method="scp", max_iterations=3)
    d = json.loads(res.to_json())
    assert len(d["trajectories"]) == 3 and len(d["trajectories"][0]) == mp.steps + 1
    assert len(d["metrics"]["robots"]) == 3
    assert d["status"] in ("converged", "iteration_limit", "not_converged")
    if d["status"] != "converged":
        assert not d["success"]


@pytest.mark.parametrize(
    "doc, field",
    [
        ({"robots": [{"start": [0, 0], "goal": [1, 1]}], "steps": 4}, "separation"),
        ({"robots": [], "steps": 4, "separation": 1}, "robots"),
        ({"robots": [{"start": [0, 0]}], "steps": 4, "separation": 1}, "robots[0].goal"),
        ({"robots": [{"start": [0, 0], "goal": [1, 1], "speed": 2}], "steps": 4, "separation": 1}, "robots[0].speed"),
        ({"robots": [{"start": [0, 0], "goal": [1, 1]}], "steps": 4, "separation": -1}, "separation"),
        ({"robots": [{"start": [0, 0], "goal": [9, 9]}, {"start": [0.5, 0], "goal": [1, 9]}], "steps": 4,
          "separation": 1}, "robots[1].start"),
        ({"robots": [{"start": [5, 5], "goal": [9, 9]}], "steps": 4, "separation": 1,
          "obstacles": [{"center": [5, 5], "radius": 1}]}, "robots[0].start"),
        ({"robots": [{"start": [0, 0], "goal": [1, 1]}], "steps": 4, "separation": 1, "start": [0, 0]}, "start"),
        ({"robots": [{"start": [0, 0], "goal": [1, "x"]}], "steps": 4, "separation": 1}, "robots[0].goal[1]"),
    ],
)
def test_bad_input_names_the_field(doc, field):
    with pytest.raises(ValueError) as exc:
        MultiProblem.from_dict(doc)
    assert str(exc.value).startswith(f"{field}:"), str(exc.value)


def test_solve_multi_rejects_unknown_options_and_solver_names():
    mp = multi_scenario("swap")
    with pytest.raises(ValueError, match="^tolerance: unknown option"):
        solve_multi(mp, method="scp", tolerance=1)
    with pytest.raises(ValueError, match="^method:"):
        solve_multi(mp, method="ipopt")
    with pytest.raises(ValueError, match="^solver:"):
        solve_multi(mp, method="scp", solver="NOPE")


def test_unreachable_goal_is_certified_infeasible():
    mp = multi_scenario("swap", v_max=1.0)  # 8 steps of 1 m cannot cover 14.1 m
    res = solve_multi(mp, method="scp")
    assert res.status.value == "infeasible" and "certified" in res.message


def test_cli_solve_accepts_a_multi_robot_file(tmp_path, capsys):
    from scp_planner.cli.main import main

    path = tmp_path / "p.json"
    path.write_text(multi_scenario("swap").to_json())
    out = tmp_path / "r.json"
    assert main(["solve", str(path), "--out", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["status"] == "converged" and len(d["trajectories"]) == 2
    assert main(["solve-multi", "--scenario", "swap3", "--method", "independent"]) == 1
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"robots": [{"start": [0, 0]}], "steps": 4, "separation": 1}))
    assert main(["solve", str(bad)]) == 2
    assert "error: robots[0].goal: missing required key" in capsys.readouterr().err
    # single-robot files still take the ordinary path
    single = tmp_path / "s.json"
    single.write_text(json.dumps({"start": [0, 0], "goal": [10, 10], "steps": 6,
                                  "obstacles": [{"center": [5, 5], "radius": 2}]}))
    assert main(["solve", str(single)]) == 0


# ---------------------------------------------------------------- plots
def test_plot_functions_take_ax_and_animation_writes_a_gif(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from scp_planner import scenario
    from scp_planner.viz import team_plots as plot_multi

    mp = multi_scenario("swap", steps=6)
    P = np.array([np.linspace(r.start, r.goal, 7) for r in mp.robots])
    fig, (a1, a2) = plt.subplots(1, 2)
    assert plot_multi.plot_plan(mp, P, a1) is a1
    assert plot_multi.plot_distances(mp, P, a2) is a2
    # the moving obstacle is drawn once per waypoint time: T+1 outlines (+ T+1 fills)
    fig2, ax = plt.subplots()
    pb = scenario("crossing")
    plot_multi.plot_obstacles_over_time(pb, ax)
    assert len(ax.patches) == 2 * (pb.steps + 1)
    plt.close("all")
    gif = plot_multi.animate(mp, P, str(tmp_path / "a.gif"), frames_per_step=1, dpi=40)
    with Image.open(gif) as im:
        assert im.n_frames == mp.steps + 1


@pytest.mark.slow
def test_future_work_figures(tmp_path):
    from scp_planner.reproduce.future_work import future_work_figures

    out = future_work_figures(str(tmp_path), animations=False)
    for stem in ("fig6_moving_obstacle", "fig7_multi_robot"):
        for ext in ("png", "svg"):
            assert (tmp_path / f"{stem}.{ext}").stat().st_size > 10_000
    assert all(v["status"] == "converged" for v in out["fig6"].values())
    assert out["fig7"]["joint"]["status"] == "converged"
    assert out["fig7"]["joint"]["min_pair_distance_checked"] >= 1.0 - 1e-7
    assert out["fig7"]["alone"]["min_pair_distance_checked"] < 1.0


def _random_scene(rng: np.random.Generator) -> MultiProblem:
    """Random robots / obstacles (static and moving) in the 10 m square; resampled until valid."""
    from scp_planner import Obstacle
    from scp_planner.model.team import Robot

    while True:
        R = int(rng.integers(2, 5))
        robots = tuple(Robot(tuple(rng.uniform(0, 10, 2)), tuple(rng.uniform(0, 10, 2))) for _ in range(R))
        obs = tuple(
            Obstacle(tuple(rng.uniform(2, 8, 2)), float(rng.uniform(0.5, 1.5)),
                     tuple(rng.normal(0, 0.5, 2)) if rng.random() < 0.5 else (0.0, 0.0))
            for _ in range(int(rng.integers(0, 3)))
        )
        try:
            return MultiProblem(robots=robots, separation=float(rng.uniform(0.5, 1.5)), steps=int(rng.integers(6, 12)),
                                obstacles=obs, collision=Collision(mode="sampled", points_per_segment=3, margin=0.1))
        except ValueError:
            continue


def test_random_scenes_converge_feasible_and_locally_optimal():
    """Scenes nobody tuned for: SCP converges, the independent check passes, and SLSQP
    restarted from SCP's answer finds nothing lower nearby (a local minimum, not just a KKT
    point).  From the same guess the two methods may reach different local minima, so their
    objectives are not compared."""
    rng = np.random.default_rng(2024)
    for _ in range(4):
        mp = _random_scene(rng)
        res = solve_multi(mp, method="scp")
        assert res.success, (mp.to_json(), res.message)
        assert res.kkt.stationarity <= KKT
        assert_multi_feasible(mp, res.trajectories)
        ref = solve_multi(mp, method="slsqp", guess=res.trajectories)
        assert ref.kkt_estimate.primal_feasibility <= 1e-8
        assert ref.objective >= res.objective * (1 - 1e-7), mp.to_json()
        assert np.abs(ref.trajectories - res.trajectories).max() < 1e-3


def test_head_on_on_one_line_from_the_straight_guess_steps_aside():
    """Regression: the straight guess puts both robots on the same point at t=2; the
    separation normal there used to be an arbitrary (1, 0) along the line (robots told to
    stop; SCP's trust region collapsed).  Perpendicular to the relative motion they step aside."""
    mp = MultiProblem.from_dict({"robots": [{"start": [0, 0], "goal": [4, 0]}, {"start": [4, 0], "goal": [0, 0]}],
                                 "separation": 1, "steps": 4, "collision": {"mode": "continuous"}})
    for method in ("scp", "slsqp"):
        res = solve_multi(mp, method=method, guess="straight")
        assert res.success, (method, res.message)
        assert_multi_feasible(mp, res.trajectories)
        assert res.metrics["min_pair_distance_continuous"] == pytest.approx(1.0, abs=1e-7)


def test_complex_guess_is_rejected():
    # found in review: np.array(guess, dtype=float) dropped the imaginary parts with only a ComplexWarning
    from scp_planner.model.team import multi_scenario
    from scp_planner.teams import solve_multi as _solve

    p = multi_scenario("swap", steps=4)
    g = np.zeros((p.n_robots, p.n_waypoints, 2), dtype=complex)
    with pytest.raises(ValueError, match="guess: expected real numbers"):
        _solve(p, guess=g)
    # the problem's magnitude limit holds for a guess too, and a huge integer is a clear error, not OverflowError
    with pytest.raises(ValueError, match="guess: magnitude must be <= 1e"):
        _solve(p, guess=np.full((p.n_robots, p.n_waypoints, 2), 1e200))
    with pytest.raises(ValueError, match="guess: expected an"):
        _solve(p, guess=[[[10**400, 0]] * p.n_waypoints] * p.n_robots)


def test_bad_solver_name_is_rejected_even_when_a_certificate_applies():
    from scp_planner.model.problem import Obstacle
    from scp_planner.model.team import MultiProblem, Robot
    from scp_planner.teams import solve_multi as _solve

    p = MultiProblem(robots=(Robot((0, 0), (6, 0)), Robot((0, 5), (6, 5))), steps=1, v_max=8,
                     obstacles=(Obstacle((3, 0.5), 1),))
    assert _solve(p).status.value == "infeasible"  # the fixed-path certificate
    with pytest.raises(ValueError, match="solver"):
        _solve(p, solver="NOPE")


# found by the second adversarial sweep: locally infeasible from the sine, while each robot's own plan (or the
# joint SLSQP) is a feasible start; the restart from the independent plan certifies a KKT point
_STUCK_FROM_SINE = [
    '{"robots": [{"start": [0.019565026098698448, 0.07142909033759291], "goal": [0.06759095977487922, 0.03231468519624133]},'
    ' {"start": [0.06759095977487922, 0.03231468519624133], "goal": [0.019565026098698448, 0.07142909033759291]},'
    ' {"start": [0.055975419744528604, 0.0839273287522928], "goal": [0.055975419744528604, 0.0839273287522928]}],'
    ' "separation": 0.027996831565988485, "steps": 20, "beta": 1.0, "v_max": 0.004026028322553722, "obstacles": [],'
    ' "collision": {"mode": "waypoints", "points_per_segment": 0, "margin": 0.005000000000000001}}',
    '{"robots": [{"start": [7.719884172121852, 2.590165073750945], "goal": [5.936618455333292, 2.5941063607133397]},'
    ' {"start": [4.299670229471983, 3.8506307588527964], "goal": [7.359674812357615, 6.525746943695822]},'
    ' {"start": [3.5146813500448735, 5.855182464874373], "goal": [8.417969695329475, 9.585066522139924]}],'
    ' "separation": 1.7222871608390549, "steps": 8, "beta": 0.0, "v_max": 0.8085923776520375,'
    ' "obstacles": [{"center": [3.061888674374157, 7.261844782408285], "radius": 0.9333341981344118}],'
    ' "collision": {"mode": "sampled", "points_per_segment": 1, "margin": 0.5}}',
]


@pytest.mark.parametrize("text", _STUCK_FROM_SINE)
def test_multi_scp_restarts_from_the_independent_plan(text):
    import json as _json

    from scp_planner.model.team import MultiProblem
    from scp_planner.teams import solve_multi as _solve

    mp = MultiProblem.from_dict(_json.loads(text))
    first = _solve(mp, fallback=False)
    assert first.status.value != "converged"  # the sine alone does not get there
    res = _solve(mp)
    assert res.success, res.message
    fb = res.info["fallback"]  # the one chain driver's note: the first start, and the run it replaced
    assert fb["guess"] == "each robot planned alone" and fb["first_guess"] == "sine" and fb["status"] == "converged"
    assert fb["first_status"] == first.status.value and "from the independent plans" in res.message
    assert res.kkt.stationarity <= 1e-8 * res.kkt.grad_scale and res.kkt.primal_feasibility <= 1e-9
    assert res.solve_time >= first.solve_time * 0.5  # both runs are counted
    with pytest.raises(ValueError, match="fallback"):
        _solve(mp, fallback="yes")


#: found by the fourth adversarial sweep: locally infeasible from the sine, the independent plans and the
#: straight lines, but feasible (a moving disk, continuous mode)
_STUCK_AFTER_NAMED = '{"robots": [{"start": [2.0324980368778784, -3.8227049750865163], "goal": [-1.2803588028306563, 4.894640232272401], "v_max": 2.8827643482377283}, {"start": [5.169794430264698, 1.2749959368972577], "goal": [-5.435530711574312, -0.5968481655937475]}, {"start": [-1.741160523360115, -4.099738451931302], "goal": [1.8136775424556921, 2.6474396334990513]}], "separation": 0.44124895071801506, "steps": 4, "beta": 0.0, "v_max": 3.16383055898183, "obstacles": [{"center": [0.673194339416043, 0.7328576968785878], "radius": 0.5601033175276646, "velocity": [0.0, 0.0]}, {"center": [1.7909186613535666, 0.24623956021046722], "radius": 0.9685924703115485, "velocity": [0.2125243808208417, 0.11088147745377883]}], "collision": {"mode": "continuous", "points_per_segment": 0, "margin": 0.1}}'


def test_multi_scp_random_starts_after_the_named_restarts():
    import json as _json

    from scp_planner.model.team import MultiProblem
    from scp_planner.scp.team_loop import team_random_starts_affordable as _multi_random_starts_affordable
    from scp_planner.teams import solve_multi as _solve

    mp = MultiProblem.from_dict(_json.loads(_STUCK_AFTER_NAMED))
    res = _solve(mp)
    assert res.success, res.message
    # the named restarts ran and did not converge; a random start did (the first that converges wins)
    assert res.info["fallback"]["status"] != "converged" and res.info["straight_start"]["status"] != "converged"
    rs = res.info["random_starts"]
    assert rs["status"] == "converged" and rs["tried"][-1]["status"] == "converged"
    assert all(t["status"] != "converged" for t in rs["tried"][:-1]) and "random start" in res.message
    assert res.kkt.stationarity <= 1e-8 * res.kkt.grad_scale and res.kkt.primal_feasibility <= 1e-9
    assert res.metrics["min_pair_distance_continuous"] >= mp.separation - 1e-9
    assert _multi_random_starts_affordable(mp)
    assert not _multi_random_starts_affordable(MultiProblem.from_dict({**_json.loads(_STUCK_AFTER_NAMED), "steps": 100}))


def test_multi_scp_refuses_a_model_too_large_to_compile():
    # found by the second adversarial sweep: 64 robots x 10 steps (38304 separation rows) died in CVXPY's DPP
    # compile asking for a 100 GiB array; the team now shares the one-robot subproblem (linear in its rows), and
    # a model too large for that is a ValueError naming the sizes, before anything is built
    from scp_planner import Collision
    from scp_planner.model.team import MultiProblem, Robot
    from scp_planner.teams import solve_multi as _solve

    ang = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    S = 50 * np.stack([np.cos(ang), np.sin(ang)], 1)
    mp = MultiProblem(robots=tuple(Robot(tuple(S[i]), tuple(-S[i])) for i in range(64)), separation=1.0, steps=10,
                      beta=0.1, v_max=20.0, collision=Collision("sampled", 1, 0.0))
    from scp_planner.teams import check_multi_scp_size

    # the model grows linearly with its rows: 64 robots x 10 steps (38304 separation rows) is about 0.2 GB ...
    check_multi_scp_size(mp)
    # ... and over 300 steps (1.2 million separation rows) about 5 GB: refused before anything is built
    big = mp.with_(steps=300, v_max=1.0)
    with pytest.raises(ValueError, match=r"^robots: 64 robots x 300 steps give \d+ separation .* would need about \d+ GB"):
        _solve(big)
    # a certificate needs no model: a too-large scene that is provably infeasible says so (review finding)
    slow = big.with_(v_max=0.2)  # 100 m in 300 steps at 0.2 m/step
    res = _solve(slow)
    assert res.status.value == "infeasible" and "certificate" in res.info
    # the independent plan has no such model and still runs
    assert _solve(mp.with_(steps=2), method="independent").status.value in {"converged", "not_converged"}


def test_multi_api_messages_name_the_field():
    # found by the second adversarial sweep: with_(bogus=1) was a TypeError, and an unknown option of the
    # independent plan was reported as one of method 'scp'
    from scp_planner.model.team import multi_scenario
    from scp_planner.teams import solve_multi as _solve

    mp = multi_scenario("swap")
    with pytest.raises(ValueError, match="^bogus: unknown field"):
        mp.with_(bogus=1)
    with pytest.raises(ValueError, match="^bogus: unknown option for method 'independent'"):
        _solve(mp, method="independent", bogus=1)
    r = _solve(mp)
    assert repr(r).startswith("MultiResult(method='scp', status='converged'")


def _two_robots(robots, steps, v_max, obstacles):
    return MultiProblem.from_json(json.dumps({
        "robots": [{"start": a, "goal": b} for a, b in robots], "separation": 0.5, "steps": steps, "v_max": v_max,
        "beta": 0.1, "obstacles": obstacles, "collision": {"mode": "sampled", "points_per_segment": 3}}))


@pytest.mark.parametrize("method", ["scp", "slsqp"])
def test_a_robot_alone_proves_the_scene_infeasible(method):
    # each robot alone among the obstacles is a relaxation of the scene; before, both scenes ended "locally
    # infeasible" after the restarts (1.3 s / 0.65 s with SCP)
    from scp_planner.verify.bounds import length_certificate, waypoint_certificate

    # robot 0 must go round a disk: T v_max = 10.4 < L = 10.806 (its straight line, 10, is short enough)
    mp = _two_robots([([0, 0], [10, 0]), ([0, 6], [10, 6])], 8, 1.3, [{"center": [5, 0], "radius": 2.0}])
    res = solve_multi(mp, method=method)
    cert = res.info["certificate"]
    assert res.status.value == "infeasible" and cert["kind"] == "shortest-path reach" and cert["robot"] == 0
    assert cert["distance"] == pytest.approx(length_certificate(mp.robot_problems()[0])["distance"])
    assert res.message.startswith("infeasible (certified): robot 0 alone: T*v_max = 10.4 < L")
    # robot 1's waypoint 5 has nowhere to go: a disk moving up across its line covers the whole reach at t = 5
    mp = _two_robots([([0, 6], [10, 6]), ([0, 0], [10, 0])], 10, 1.1,
                     [{"center": [5, -10], "radius": 2.4, "velocity": [0, 2]}])
    assert waypoint_certificate(mp.robot_problems()[0]) is None
    res = solve_multi(mp, method=method)
    cert = res.info["certificate"]
    assert res.status.value == "infeasible" and cert["kind"] == "waypoint reach" and cert["robot"] == 1
    assert cert["step"] == 5 and res.info["local_ending"]["status"] != "converged"
    assert res.message.startswith("infeasible (certified): robot 1 alone: waypoint 5")


def test_robot_starts_and_goals_on_inflated_circles_continuous():
    """Robot 0 starts on one disk's circle, robot 1 ends on another's, continuous mode: the tangent rows of the
    single-robot NLP serve the stacked one (before them SCP ended at its iteration limit, J = 37.64587 with
    the paths inside; SLSQP converges to 37.65247)."""
    mp = MultiProblem.from_dict({
        "robots": [{"start": [0, 0], "goal": [10, 10]}, {"start": [0, 10], "goal": [10, 0]}],
        "separation": 1.0, "steps": 12, "beta": 0.1, "v_max": 3.0,
        "obstacles": [{"center": [2, 0], "radius": 2.0}, {"center": [10, 2], "radius": 2.0},
                      {"center": [5, 5], "radius": 1.0}],
        "collision": {"mode": "continuous", "margin": 0.0},
    })
    a = solve_multi(mp, method="scp")
    b = solve_multi(mp, method="slsqp")
    assert a.success, a.message
    assert a.kkt.stationarity <= KKT
    assert_multi_feasible(mp, a.trajectories)
    assert b.success
    assert a.objective == pytest.approx(b.objective, rel=1e-7)
