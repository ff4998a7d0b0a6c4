"""Homotopy-class global search (issue 5)."""

import json
import math

import numpy as np
import pytest

from scp_planner import api
from scp_planner.cli.main import main
from scp_planner.geometry.homotopy import trajectory_label
from scp_planner.lab.global_bench import random_scene, run_scene
from scp_planner.model.scenarios import scenario
from scp_planner.search.global_search import default_max_classes


@pytest.fixture(scope="module")
def two_obstacles():
    return api.solve(scenario("two-obstacles"), global_search=True)


def test_two_obstacles_global_is_the_straight_line(two_obstacles):
    r = two_obstacles
    assert r.status.value == "converged"
    assert r.metrics["path_length"] == pytest.approx(10 * math.sqrt(2), abs=1e-6)
    assert r.objective == pytest.approx(200 / 6, rel=1e-9)  # T * (|goal - start| / T)^2
    assert r.kkt.max_residual <= 1e-8
    assert r.info["homotopy_class"] == "RL"  # right of (3,6), left of (7,4): between them
    assert r.info["lower_bound"] <= r.objective * (1 + 1e-12)
    assert r.info["gap"] <= 1e-9 and r.metrics["gap"] == r.info["gap"]


def test_class_table_shows_the_paper_local_minimum(two_obstacles):
    rows = two_obstacles.info["classes"]
    sine = [row for row in rows if row["source"] == "sine"]
    assert len(sine) == 1 and sine[0]["status"] == "converged"
    assert sine[0]["path_length"] == pytest.approx(16.16, abs=0.01)  # the paper's Scenario 3 answer
    assert sine[0]["label"] == "RR"
    best = two_obstacles.objective
    for row in rows:
        if row["status"] == "pruned" and row["note"].startswith("cannot beat"):
            assert row["class_lower_bound"] >= best
        if row["status"] == "pruned" and row["note"].startswith("cannot be feasible"):
            assert row["class_length"] > 6 * 3.0
    json.dumps(two_obstacles.to_dict())


def test_labels_of_straight_and_sine_guesses():
    pb = scenario("two-obstacles")
    from scp_planner.geometry.guesses import sine_guess, straight_guess

    assert trajectory_label(pb, straight_guess(pb)) == "RL"
    assert trajectory_label(pb, sine_guess(pb)) == "RR"


def test_baseline_global_gap_is_small_and_honest():
    r = api.solve(scenario("baseline"), global_search=True)
    assert r.status.value == "converged"
    assert 0 < r.info["gap"] < 0.02
    assert r.info["lower_bound"] < r.objective


def test_class_cap_grows_linearly_and_saturates():
    assert [default_max_classes(n) for n in (0, 1, 2, 7, 8, 30)] == [2, 4, 6, 16, 16, 16]


def test_bad_options():
    pb = scenario("baseline")
    with pytest.raises(ValueError, match="guess"):
        api.solve(pb, global_search=True, guess="sine")
    with pytest.raises(ValueError, match="max_classes"):
        api.solve(pb, global_search=True, max_classes=-1)
    with pytest.raises(ValueError, match="workers"):
        api.solve(pb, global_search=True, workers=0)


def test_cli_global(capsys):
    assert main(["solve", "--scenario", "two-obstacles", "--global"]) == 0
    out = capsys.readouterr().out
    assert "class RL" in out and "sine" in out
    assert main(["solve", "--scenario", "two-obstacles", "--global", "--guess", "sine"]) == 2


@pytest.mark.slow
def test_parallel_workers_agree_with_serial(two_obstacles):
    r = api.solve(scenario("two-obstacles"), global_search=True, workers=2)
    assert r.status.value == "converged"
    assert r.objective == pytest.approx(two_obstacles.objective, rel=1e-9)


@pytest.mark.slow
def test_random_scenes_global_not_worse_than_multistart_slsqp():
    rng = np.random.default_rng(2024)
    for i in range(2):
        pb = random_scene(rng, steps=(8, 12), obstacles=(2, 4))
        rec = run_scene(pb, starts=5, seed=i)
        assert rec["lower_bound_ok"]
        if rec["global_vs_slsqp"] is not None:
            assert rec["global_vs_slsqp"] <= 1e-6
        if rec["sine_scp"]["status"] == "converged" and rec["global"]["status"] == "converged":
            assert rec["global"]["objective"] <= rec["sine_scp"]["objective"] * (1 + 1e-9)


def test_status_is_honest_when_no_class_converges():
    r = api.solve(scenario("baseline"), global_search=True, refine=False, max_iterations=1)
    assert r.status.value != "converged"
    assert r.info["gap"] is None
    assert all(row["status"] != "converged" for row in r.info["classes"])


def test_moving_obstacle_label_uses_relative_motion():
    from scp_planner.geometry.guesses import straight_guess
    from scp_planner.model.problem import Obstacle, Problem

    # the obstacle starts above the line and moves down fast, crossing it before the robot
    # arrives: relative to the obstacle the robot passes above it -> passes left -> 'L'
    pb = Problem(start=(0, 0), goal=(10, 0), steps=10, v_max=3.0,
                 obstacles=(Obstacle((5, 3), 0.5, velocity=(0.0, -1.2)),))
    P = straight_guess(pb)
    assert trajectory_label(pb, P) == "L"
    assert trajectory_label(pb.with_(obstacles=(Obstacle((5, 3), 0.5),)), P) == "R"
    assert trajectory_label(pb.with_(obstacles=(Obstacle((5, -3), 0.5),)), P) == "L"


def test_search_is_never_worse_than_the_plain_solve_when_no_class_converges():
    # found by the fourth adversarial sweep: every class guess (passed as an array, so without the restart
    # chain) ends locally infeasible, while the plain solve certifies a point through its restarts
    p = api.Problem.from_dict({"start": [0, 0], "goal": [5.867327211077113, 9.927771651286616], "steps": 2, "beta": 0.1, "v_max": 7.096635284183932, "obstacles": [{"center": [5.024065997450934, 7.054466408000204], "radius": 0.802153616947489}, {"center": [2.160967232561828, 5.378917752779639], "radius": 0.8604997004352004}, {"center": [3.443177149933156, 3.647455607311389], "radius": 1.220937991120006}, {"center": [4.780560671973959, 5.834325851196456], "radius": 1.7702173871328526}], "collision": {"mode": "continuous", "points_per_segment": 0, "margin": 0.0}})
    plain = api.solve(p)
    res = api.solve(p, global_search=True)
    assert plain.status.value == "converged"
    assert res.status.value == "converged" and res.objective <= plain.objective * (1 + 1e-9)
    assert res.kkt.primal_feasibility <= 1e-9
    assert any(r["source"] == "sampled relaxation" for r in res.info["classes"])


def test_processes_take_over_only_where_the_rest_pays_their_start_up():
    # issue 26: --workers 2 was slower than one worker on a 12-disk scene -- every candidate went to processes
    # that lose the serial pruning and pay their start-up; now they take over only where the rest is long
    from scp_planner.search.global_search import PROCESS_START_S, processes_pay

    assert not processes_pay(0.05, 10, 2)  # 0.5 s of solves left: not worth a process start-up
    assert processes_pay(2.0, 10, 2)  # 20 s left: two processes save ~10 s
    assert not processes_pay(PROCESS_START_S, 1, 8)  # one solve left: nothing to share
    pb = scenario("two-obstacles")
    one, two = api.solve(pb, global_search=True), api.solve(pb, global_search=True, workers=2)
    assert two.info["search"]["parallel_from_candidate"] is None  # millisecond solves: all in this process
    assert two.objective == one.objective and two.info["search"]["local_solves"] == one.info["search"]["local_solves"]


@pytest.mark.slow
def test_processes_take_over_a_long_search_and_agree_with_serial():
    # a 12-disk continuous-mode scene at T = 300: solves of ~0.5 s each, so the processes take over after the first
    from scp_planner import Collision, Obstacle, Problem

    rng = np.random.default_rng(3)
    obs = []
    while len(obs) < 12:
        c, r = (float(rng.uniform(2, 18)), float(rng.uniform(-3, 3))), float(rng.uniform(0.5, 1.1))
        if math.hypot(*c) > r + 0.5 and math.hypot(c[0] - 20, c[1]) > r + 0.5:
            obs.append(Obstacle(c, r))
    pb = Problem((0.0, 0.0), (20.0, 0.0), steps=300, beta=0.1, v_max=0.15, obstacles=tuple(obs),
                 collision=Collision("continuous", 0, 0.05))
    one, two = api.solve(pb, global_search=True), api.solve(pb, global_search=True, workers=2)
    assert two.info["search"]["parallel_from_candidate"] is not None
    assert one.status.value == two.status.value == "converged"
    assert two.objective == pytest.approx(one.objective, rel=1e-9)
