"""Metrics on hand-computed trajectories."""

import math

import numpy as np
import pytest

from scp_planner import Collision, Obstacle, Problem, compute_metrics


def test_square_path_metrics():
    p = Problem((0, 0), (2, 0), steps=4, v_max=2.0, collision=Collision("waypoints", 0, 0))
    P = np.array([[0, 0], [0, 1], [1, 1], [2, 1], [2, 0]], float)
    m = compute_metrics(p, P)
    assert m["path_length"] == pytest.approx(4.0)
    assert m["max_speed"] == pytest.approx(1.0)
    # steps (0,1), (1,0), (1,0), (0,-1); second differences (1,-1), (0,0), (-1,-1)
    assert m["peak_acceleration"] == pytest.approx(math.sqrt(2))
    assert m["sum_acceleration"] == pytest.approx(2 * math.sqrt(2))
    assert m["min_clearance_waypoints"] is None  # no obstacles
    assert m["step_cost"] == pytest.approx(4.0)
    assert m["accel_cost"] == pytest.approx(4.0)


def test_segment_cutting_the_circle_is_seen_only_by_continuous_clearance():
    # waypoints at distance 1.5 from the centre, chord passes at distance 0.5 (radius 1)
    p = Problem((-3, 0.5), (3, 0.5), steps=2, obstacles=(Obstacle((0, 0), 1.0),), collision=Collision("waypoints", 0, 0))
    P = np.array([[-3, 0.5], [0, 1.5], [3, 0.5]])
    m = compute_metrics(p, P)
    assert m["min_clearance_waypoints"] == pytest.approx(0.5)
    # segment from (-3,0.5) to (0,1.5): distance from origin = |cross| / length
    d = abs(-3 * 1.5 - 0.5 * 0) / math.hypot(3, 1)
    assert m["min_clearance_continuous"] == pytest.approx(d - 1.0)


def test_sampled_clearance_uses_interpolation_points():
    p = Problem((-2, 0.5), (2, 0.5), steps=1, v_max=5, obstacles=(Obstacle((0, 0), 1.0),), collision=Collision("sampled", 1, 0))
    P = np.array([[-2, 0.5], [2, 0.5]])
    m = compute_metrics(p, P)
    assert m["min_clearance_checked"] == pytest.approx(-0.5)  # midpoint (0, 0.5)
    assert m["min_clearance_continuous"] == pytest.approx(-0.5)


def test_moving_obstacle_clearance_uses_relative_motion():
    # robot stands still at (0, 0) ... obstacle passes from (-2, 1.5) to (2, 1.5) over one step
    p = Problem((0, 0), (0, 0.0001), steps=1, v_max=1, obstacles=(Obstacle((-2, 1.5), 1.0, velocity=(4, 0)),),
                collision=Collision("continuous", 0, 0))
    m = compute_metrics(p, np.array([[0, 0], [0, 0.0001]]))
    assert m["min_clearance_waypoints"] > 1.0  # at t=0 and t=1 the obstacle is 2.5 away
    assert m["min_clearance_continuous"] == pytest.approx(0.5, abs=1e-3)
