"""The 'shortest' guess: the shortest collision-free path by plain Dijkstra on the tangent graph."""

import numpy as np
import pytest

from scp_planner import api
from scp_planner.geometry.guesses import initial_guess, shortest_path_guess, straight_guess
from scp_planner.geometry.homotopy import k_shortest_classes, obstacle_disks, shortest_class
from scp_planner.geometry.tangent import Disk
from scp_planner.lab.global_bench import random_scene
from scp_planner.lab.scenes import make_scene
from scp_planner.model.problem import Obstacle, Problem
from scp_planner.model.scenarios import scenario
from scp_planner.nlp.program import NLP
from scp_planner.verify.bounds import lower_bound


def _path_clear(cls, disks, tol=1e-9):
    """Every point of the path (segments sampled densely, arcs at their own points) is outside
    every disk, up to ``tol``."""
    s = np.linspace(0.0, 1.0, 41)[:, None]
    for piece in cls.pieces:
        Q = piece.p + s * (piece.q - piece.p) if piece.kind == "seg" else piece.points()
        for d in disks:
            if np.min(np.hypot(*(Q - np.asarray(d.center)).T)) < d.radius - tol:
                return False
    return True


def test_shortest_class_matches_the_class_enumeration_where_that_finishes():
    checked = 0
    for i in range(30):
        pb = random_scene(np.random.default_rng([3, i]))
        disks = obstacle_disks(pb)
        if not disks:
            continue
        classes, stats = k_shortest_classes(pb, disks, 1)
        cls = shortest_class(pb)
        if not classes:
            continue
        checked += 1
        assert cls is not None
        # the same graph, so the same shortest length (the enumeration tracks windings on top)
        assert cls.length == pytest.approx(classes[0].length, rel=1e-12, abs=1e-12)
        assert _path_clear(cls, disks, tol=1e-7)
    assert checked >= 20


def test_shortest_class_where_the_class_enumeration_runs_out_of_budget():
    pb, _ = make_scene(100, 50, seed=0)
    disks = obstacle_disks(pb)
    classes, stats = k_shortest_classes(pb, disks, 1, max_pops=2000)
    assert not classes and stats["budget_exhausted"]
    cls = shortest_class(pb)
    assert cls is not None
    straight = float(np.hypot(*(np.subtract(pb.goal, pb.start))))
    assert straight <= cls.length <= 1.2 * straight  # the scene keeps a corridor near the straight line
    assert _path_clear(cls, disks, tol=1e-7)


def test_no_path_gives_none_and_the_named_guess_falls_back_to_the_sine():
    # the start is walled in by a ring of overlapping disks: no collision-free path exists
    ring = tuple(Obstacle(center=(3 * np.cos(a), 3 * np.sin(a)), radius=1.2)
                 for a in np.linspace(0, 2 * np.pi, 12, endpoint=False))
    pb = Problem(start=(0.0, 0.0), goal=(10.0, 10.0), steps=20, v_max=5.0, obstacles=ring)
    assert shortest_class(pb) is None and shortest_path_guess(pb) is None
    P = initial_guess(pb, "shortest")
    assert P.shape == (21, 2) and np.all(np.isfinite(P))
    free = Problem(start=(0.0, 0.0), goal=(10.0, 10.0), steps=8, v_max=5.0)
    assert np.array_equal(initial_guess(free, "shortest"), straight_guess(free))


def test_every_method_takes_the_shortest_guess_and_scp_converges_above_the_bound():
    pb, _ = make_scene(60, 10, seed=3)
    P = initial_guess(pb, "shortest")
    nlp = NLP(pb)
    # waypoints outside every disk (the sampled points between them may still cut a corner)
    assert np.max(nlp.ineq(pb.pack(P))[nlp.T:][nlp.checks.alpha == 0], initial=-1) < 0
    r = api.solve(pb, method="scp", guess="shortest")
    assert r.status.value == "converged" and r.kkt.satisfied(1e-8, 1e-9)
    lb = lower_bound(pb)["lower_bound"]
    assert r.objective >= lb * (1 - 1e-12)
    s = api.solve(pb, method="slsqp", guess="shortest", maxiter=200)
    assert s.trajectory.shape == (61, 2)
    assert "fallback" not in r.info  # 'shortest' is the fallback's own start


def test_cli_accepts_the_shortest_guess(capsys):
    from scp_planner.cli.main import main

    assert main(["solve", "--scenario", "two-obstacles", "--guess", "shortest"]) == 0
    assert "converged" in capsys.readouterr().out


def test_unknown_guess_name_is_a_clear_error():
    pb = scenario("baseline", "tables2-5")
    with pytest.raises(ValueError, match="guess: unknown name 'shortst'.*shortest"):
        initial_guess(pb, "shortst")


def test_disk_type_is_what_the_graph_uses():
    # guard for the helper above: obstacle_disks returns full keep-out disks (radius + margin)
    pb = scenario("baseline", "tables2-5")
    d = obstacle_disks(pb)
    assert isinstance(d[0], Disk) and d[0].radius == pytest.approx(pb.obstacles[0].radius + pb.collision.margin)


def test_global_search_keeps_the_shortest_path_when_the_class_enumeration_runs_out():
    # with a tiny Dijkstra budget no class reaches the goal; the plain shortest path is still a candidate
    pb, _ = make_scene(25, 50, seed=1)
    r = api.solve(pb, global_search=True, max_pops=50)
    rows = r.info["classes"]
    sources = [row["source"] for row in rows]
    assert "shortest path" in sources and "sine" in sources
    assert r.status.value == "converged"
    done = [row["objective"] for row in rows if row["status"] == "converged"]
    assert r.objective <= min(done) * (1 + 1e-12)
    assert r.objective >= lower_bound(pb)["lower_bound"] * (1 - 1e-12)
