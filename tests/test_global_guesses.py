"""Class guesses of the global search: un-wedged waypoints and full-disk classes (issue 5).

Two ways the search used to miss the multistart-SLSQP optimum in waypoints mode:
a class guess whose waypoint was pushed out of one disk into an overlapping one (SCP
stalls there, "locally infeasible"), and classes that the shrunk bound disks cannot
represent (a bound disk vanishes when ``v_max`` is large against its radius).
"""

import math

import numpy as np
import pytest

from scp_planner import api
from scp_planner.geometry.homotopy import guess_from_class, k_shortest_classes, obstacle_disks, project_outside
from scp_planner.geometry.tangent import bound_disks
from scp_planner.lab.global_bench import multistart_guesses, random_scene


def _multistart_best(pb, starts, seed):
    objs = []
    for P in multistart_guesses(pb, starts, np.random.default_rng(seed)):
        r = api.solve(pb, method="slsqp", guess=P, maxiter=300)
        if r.status.value == "converged":
            objs.append(r.objective)
    return min(objs)


def _clearance(P, C, R):
    return np.hypot(P[:, None, 0] - C[None, :, 0], P[:, None, 1] - C[None, :, 1]) - R[None]


def test_project_outside_is_the_nearest_point_outside_the_union():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(2, 6))
        C = rng.uniform(-1.5, 1.5, size=(n, 2))
        R = rng.uniform(0.5, 1.2, size=n)
        inside = []
        while len(inside) < 5:
            p = rng.uniform(-2.5, 2.5, size=2)
            if np.any(np.hypot(*(p - C).T) < R):
                inside.append(p)
        P = np.vstack([[10.0, 10.0], inside, [-10.0, -10.0]])  # end points are never moved
        Q, left = project_outside(P, C, R)
        assert left == 0
        assert np.array_equal(Q[[0, -1]], P[[0, -1]])
        assert np.all(_clearance(Q[1:-1], C, R) >= -1e-9 * R.max())
        # brute force: dense points on every circle that lie outside all disks
        a = np.linspace(0.0, 2 * math.pi, 20_000, endpoint=False)
        ring = np.concatenate([c + r * np.stack([np.cos(a), np.sin(a)], 1) for c, r in zip(C, R)])
        ring = ring[np.all(_clearance(ring, C, R * (1 - 1e-12)) >= 0, axis=1)]
        step = 2 * math.pi * R.max() / a.size
        for p, q in zip(P[1:-1], Q[1:-1]):
            brute = np.hypot(*(ring - p).T).min()
            got = float(np.hypot(*(q - p)))
            assert brute - step <= got <= brute + 1e-9


def test_unwedged_class_guesses_are_outside_every_disk():
    """On generated scenes some radially pushed guesses stay inside an overlapping disk;
    ``unwedge=True`` leaves no waypoint inside any inflated keep-out disk."""
    wedged = 0
    for i in range(30):
        pb = random_scene(np.random.default_rng([5, i]))
        if pb.collision.mode == "continuous":
            continue
        disks = obstacle_disks(pb)
        C = np.array([d.center for d in disks])
        R = np.array([d.radius for d in disks])
        for c in k_shortest_classes(pb, bound_disks(pb), 6)[0]:
            Rg = R + (c.length / pb.steps) ** 2 / (8 * R) + 1e-3 * np.maximum(R, 1.0)
            P, Q = guess_from_class(pb, c), guess_from_class(pb, c, unwedge=True)
            assert np.all(_clearance(Q[1:-1], C, Rg) >= -1e-9)
            if np.any(_clearance(P[1:-1], C, Rg) < -1e-9):
                wedged += 1
            else:
                assert np.array_equal(P, Q)  # nothing wedged: the guess is unchanged
    assert wedged > 0  # the scenes exercise the wedge


def test_wedged_class_is_retried_and_reaches_the_multistart_optimum():
    """Benchmark scene 193: SCP from the second class's guess stalls (locally infeasible);
    the retry from the un-wedged guess reaches the multistart SLSQP optimum."""
    pb = random_scene(np.random.default_rng([0, 193]))
    r = api.solve(pb, global_search=True)
    ref = _multistart_best(pb, 3, 193)
    assert r.status.value == "converged"
    assert r.objective <= ref * (1 + 1e-6)
    rows = r.info["classes"]
    win = [x for x in rows if x["status"] == "converged" and x["objective"] <= r.objective * (1 + 1e-9)]
    assert any(x["source"].endswith("(un-wedged)") for x in win)
    first = [x for x in rows if x["source"] + " (un-wedged)" in {w["source"] for w in win}]
    assert first and all(x["status"] != "converged" for x in first)
    assert all(x["objective"] > ref * (1 + 1e-6) for x in rows
               if x["status"] == "converged" and "(" not in x["source"])  # first guesses alone miss it


def test_full_disk_class_supplies_the_optimum_when_bound_disks_vanish():
    """Waypoints mode with v_max large against the radii: one bound disk is left and the
    tangent graph cannot tell the sides of the other obstacle apart.  The full-disk
    class gives the multistart SLSQP optimum, which no bound-class guess reaches."""
    pb = random_scene(np.random.default_rng([7, 28]), steps=(8, 12))
    assert pb.collision.mode == "waypoints" and len(bound_disks(pb)) < len(pb.obstacles)
    r = api.solve(pb, global_search=True)
    ref = _multistart_best(pb, 8, 0)
    assert r.status.value == "converged"
    assert r.objective <= ref * (1 + 1e-6)
    assert r.info["lower_bound"] <= r.objective
    rows = r.info["classes"]
    win = [x for x in rows if x["status"] == "converged" and x["objective"] <= r.objective * (1 + 1e-9)]
    assert any(x["source"].startswith("obstacle-graph") for x in win)
    tangent = [x["objective"] for x in rows if x["source"].startswith("tangent-graph") and x["status"] == "converged"]
    assert tangent and min(tangent) > r.objective * (1 + 1e-6)


def test_class_bounds_are_certified_lower_bounds():
    """Every class row's bound L_c^2/T is at most the objective of any converged solve
    that ends in that row's class (winding around the bound disks)."""
    pb = random_scene(np.random.default_rng([7, 28]), steps=(8, 12))
    r = api.solve(pb, global_search=True, max_classes=6)
    from scp_planner.geometry.homotopy import trajectory_label

    keep = [d.index for d in bound_disks(pb)]
    lab = {}
    for row in r.info["classes"]:
        if row["status"] == "converged" and "," not in row["label"]:
            lab.setdefault(tuple(row["label"][i] for i in keep), []).append(row["objective"])
    assert lab
    for row in r.info["classes"]:
        if row["class_lower_bound"] is None or "," in row["guess_label"]:
            continue
        side = tuple(row["guess_label"][i] for i in keep)
        for obj in lab.get(side, []):
            assert row["class_lower_bound"] <= obj * (1 + 1e-12)
    assert trajectory_label(pb, r.trajectory) == r.info["homotopy_class"]


@pytest.mark.parametrize("workers", [1, 2])
def test_retry_rows_and_work_cap(workers):
    pb = random_scene(np.random.default_rng([0, 193]))
    r = api.solve(pb, global_search=True, workers=workers, max_classes=4)
    rows = r.info["classes"]
    class_solves = sum(1 for x in rows if x["status"] != "pruned" and x["class_lower_bound"] is not None)
    assert class_solves <= 2 * 4
    assert r.info["search"]["local_solves"] <= 2 * 4 + 2
    assert r.status.value == "converged"
