"""Property-based tests (hypothesis) over random scenes and random input text.

* every ``converged`` result is feasible by the independent numpy check of
  :mod:`independent` (no code shared with nlp.py / metrics.py) and meets its KKT tolerance;
* every ``infeasible`` result carrying a certificate is truly infeasible (T * v_max < |goal - start|,
  recomputed here), and a scene with T * v_max >= |goal - start| is never certified infeasible;
* the same input gives bit-identical output;
* the JSON loader turns arbitrary JSON values and arbitrary text into a Problem or a clean ValueError.
"""

from __future__ import annotations

import json
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from independent import assert_feasible_independently
from scenes import scenes

from scp_planner import api
from scp_planner.model.problem import Problem
from scp_planner.verify.audit import certificate_holds
from scp_planner.verify.result import Status

SOLVE_SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _check_result(pb: Problem, res) -> None:
    assert isinstance(res.status, Status)
    assert res.trajectory.shape == (pb.steps + 1, 2)
    assert np.all(np.isfinite(res.trajectory))
    dist = math.hypot(pb.goal[0] - pb.start[0], pb.goal[1] - pb.start[1])
    reach = pb.steps * pb.v_max
    if res.status == Status.CONVERGED:
        assert_feasible_independently(res)
        assert reach >= dist * (1 - 1e-9)  # a feasible point cannot exist otherwise
    cert = res.info.get("certificate")
    if cert is not None:
        assert res.status == Status.INFEASIBLE
        if cert["kind"] == "straight-line reach":
            assert reach < dist, (reach, dist)  # the certificate's claim, recomputed
            assert math.isclose(cert["reach"], reach, rel_tol=1e-12) and math.isclose(cert["distance"], dist, rel_tol=1e-12)
        else:  # shortest-path, fixed-path or waypoint reach: confirmed by the audit's own geometry
            assert certificate_holds(res) is True, cert
    if not pb.obstacles and reach >= dist * (1 + 1e-9):
        # no obstacles and enough reach: a convex, feasible problem (the straight line) -- never "infeasible"
        assert res.status != Status.INFEASIBLE, res.message
    if cert is None and reach >= dist and res.status == Status.INFEASIBLE:
        # only a local claim is allowed here, and it must say so
        assert "local" in res.message


@SOLVE_SETTINGS
@given(pb=scenes())
def test_scp_random_scenes_never_lie(pb):
    _check_result(pb, api.solve(pb, method="scp"))


@settings(SOLVE_SETTINGS, max_examples=40)
@given(pb=scenes(max_obstacles=5, max_steps=20))  # dense-Jacobian SLSQP: smaller scenes keep CI short
def test_slsqp_random_scenes_never_lie(pb):
    _check_result(pb, api.solve(pb, method="slsqp"))


@settings(SOLVE_SETTINGS, max_examples=12)
@given(pb=scenes(max_obstacles=4, max_steps=15), method=st.sampled_from(["scp", "slsqp"]))
def test_same_input_bit_identical_output(pb, method):
    a = api.solve(pb, method=method)
    b = api.solve(Problem.from_json(pb.to_json()), method=method)
    assert a.status == b.status and a.iterations == b.iterations
    assert np.array_equal(a.trajectory, b.trajectory)  # exactly, not approximately
    assert a.objective == b.objective or (math.isnan(a.objective) and math.isnan(b.objective))


def test_certificate_property_on_a_known_case():
    # baseline distance 14.142...: T=4, v_max=3 reaches 12 < 14.14 -> certified infeasible, exit 1
    from scp_planner.model import scenarios

    res = api.solve(scenarios.scenario(steps=4, v_max=3.0))
    assert res.status == Status.INFEASIBLE and res.info["certificate"]["reach"] == 12.0
    assert res.exit_code == 1


# ----------------------------------------------------------------------------- JSON fuzzing
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=30,
)
_KEYS = ["start", "goal", "steps", "beta", "v_max", "obstacles", "collision"]
near_valid = st.fixed_dictionaries(
    {"start": st.one_of(st.just([0, 0]), json_values), "goal": st.one_of(st.just([10, 10]), json_values),
     "steps": st.one_of(st.integers(-3, 50), json_values)},
    optional={
        "beta": st.one_of(st.floats(), json_values), "v_max": st.one_of(st.floats(), json_values),
        "obstacles": st.lists(
            st.one_of(st.fixed_dictionaries({"center": st.lists(st.floats(-20, 20), min_size=0, max_size=3),
                                             "radius": st.floats()},
                                            optional={"velocity": json_values, "x": json_values}), json_values),
            max_size=4),
        "collision": st.one_of(st.fixed_dictionaries({}, optional={
            "mode": st.sampled_from(["waypoints", "sampled", "continuous", "x", 3]),
            "points_per_segment": st.one_of(st.integers(-2, 10), json_values),
            "margin": st.one_of(st.floats(), json_values), "extra": json_values}), json_values),
        "unknown": json_values,
    },
)

FUZZ = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def _load_clean(text) -> None:
    try:
        pb = Problem.from_json(text)
    except ValueError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg and len(msg) < 400
        field = msg.split(":", 1)[0]
        assert field and (field.split("[")[0].split(".")[0] in _KEYS + ["problem"] or "unknown" in msg), msg
        return
    # accepted: it must be a valid problem that round-trips
    assert isinstance(pb, Problem)
    assert Problem.from_json(pb.to_json()) == pb


@FUZZ
@given(value=json_values)
def test_json_loader_arbitrary_values(value):
    _load_clean(json.dumps(value))


@FUZZ
@given(value=near_valid)
def test_json_loader_near_valid_objects(value):
    _load_clean(json.dumps(value))


@FUZZ
@given(text=st.text(max_size=200))
def test_json_loader_arbitrary_text(text):
    _load_clean(text)


@FUZZ
@given(data=st.binary(max_size=100))
def test_json_loader_arbitrary_bytes(data):
    _load_clean(data)


@FUZZ
@given(value=st.one_of(json_values, st.fixed_dictionaries(
    {"robots": st.one_of(st.lists(st.fixed_dictionaries({"start": st.one_of(st.just([0, 0]), json_values),
                                                         "goal": st.one_of(st.just([5, 5]), json_values)}),
                                  max_size=3), json_values),
     "steps": st.one_of(st.integers(-2, 20), json_values)},
    optional={"beta": json_values, "v_max": json_values, "obstacles": json_values, "collision": json_values,
              "unknown": json_values})))
def test_multi_robot_loader_arbitrary_values(value):
    from scp_planner.model.team import MultiProblem

    try:
        MultiProblem.from_dict(json.loads(json.dumps(value)))
    except ValueError as exc:
        assert str(exc) and "\n" not in str(exc)
