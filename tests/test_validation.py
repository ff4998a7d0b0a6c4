"""Bad input at every entry point: a ValueError naming the field (API) or exit 2
with exactly one line ``error: <field>: <what is wrong>`` (CLI), never a traceback."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scp_planner import api
from scp_planner.cli import main as cli
from scp_planner.model import scenarios
from scp_planner.model.problem import Collision, Obstacle, Problem
from scp_planner.model.team import MultiProblem

ROOT = Path(__file__).resolve().parents[1]
OK = {"start": [0, 0], "goal": [10, 10], "steps": 6}


def _d(**changes):
    d = json.loads(json.dumps(OK))
    d.update(changes)
    return d


# ----------------------------------------------------------------------------- Python API: Problem(...)
PROBLEM_CASES = [
    ("start", dict(start=(float("nan"), 0.0), goal=(1, 1))),
    ("start", dict(start=(float("inf"), 0.0), goal=(1, 1))),
    ("goal", dict(start=(0, 0), goal=(1, -float("inf")))),
    ("start", dict(start=(0, 0, 0), goal=(1, 1))),
    ("start", dict(start="ab", goal=(1, 1))),
    ("start", dict(start=("1", 0), goal=(1, 1))),
    ("start", dict(start=(True, 0), goal=(1, 1))),
    ("start", dict(start=(10**400, 0), goal=(1, 1))),
    ("goal", dict(start=(0, 0), goal=None)),
    ("steps", dict(start=(0, 0), goal=(1, 1), steps=0)),
    ("steps", dict(start=(0, 0), goal=(1, 1), steps=-3)),
    ("steps", dict(start=(0, 0), goal=(1, 1), steps=2.5)),
    ("steps", dict(start=(0, 0), goal=(1, 1), steps="6")),
    ("steps", dict(start=(0, 0), goal=(1, 1), steps=True)),
    ("steps", dict(start=(0, 0), goal=(1, 1), steps=100_001)),
    ("steps", dict(start=(0, 0), goal=(1, 1), steps=10**400)),
    ("steps", dict(start=(0, 0), goal=(1, 1), steps=float("nan"))),
    ("beta", dict(start=(0, 0), goal=(1, 1), beta=-0.1)),
    ("beta", dict(start=(0, 0), goal=(1, 1), beta=float("nan"))),
    ("beta", dict(start=(0, 0), goal=(1, 1), beta="0.1")),
    ("beta", dict(start=(0, 0), goal=(1, 1), beta=None)),
    ("v_max", dict(start=(0, 0), goal=(1, 1), v_max=0.0)),
    ("v_max", dict(start=(0, 0), goal=(1, 1), v_max=-1.0)),
    ("v_max", dict(start=(0, 0), goal=(1, 1), v_max=float("inf"))),
    ("v_max", dict(start=(0, 0), goal=(1, 1), v_max=False)),
    ("obstacles", dict(start=(0, 0), goal=(1, 1), obstacles=5)),
    ("obstacles", dict(start=(0, 0), goal=(1, 1), obstacles=None)),
    ("obstacles[0]", dict(start=(0, 0), goal=(1, 1), obstacles=[3.0])),
    ("obstacles[0].radius", dict(start=(0, 0), goal=(1, 1), obstacles=[{"center": [5, 5], "radius": 0}])),
    ("obstacles[0].radius", dict(start=(0, 0), goal=(1, 1), obstacles=[{"center": [5, 5], "radius": -1}])),
    ("obstacles[0].zzz", dict(start=(0, 0), goal=(1, 1), obstacles=[{"center": [5, 5], "radius": 1, "zzz": 1}])),
    ("collision", dict(start=(0, 0), goal=(1, 1), collision=5)),
    ("collision.mode", dict(start=(0, 0), goal=(1, 1), collision={"mode": "exact"})),
    ("collision.points_per_segment", dict(start=(0, 0), goal=(1, 1), collision={"mode": "sampled", "points_per_segment": 0})),
    ("collision.margin", dict(start=(0, 0), goal=(1, 1), collision={"margin": -0.1})),
    # start / goal inside an inflated obstacle (margin counts), also moving obstacles at t=0 and t=T
    ("start", dict(start=(0, 0), goal=(10, 10), obstacles=[Obstacle((0.5, 0), 1.0)])),
    ("goal", dict(start=(0, 0), goal=(10, 10), obstacles=[Obstacle((10, 9), 1.5)])),
    ("start", dict(start=(0, 0), goal=(10, 10), obstacles=[Obstacle((1.05, 0), 1.0)],
                   collision=Collision(margin=0.1))),
    ("start", dict(start=(0, 0), goal=(10, 10), steps=5, obstacles=[Obstacle((0.2, 0.2), 0.5, velocity=(1, 1))])),
    ("goal", dict(start=(0, 0), goal=(10, 10), steps=5, obstacles=[Obstacle((-2.5, -2.5), 1.0, velocity=(2.5, 2.5))])),
    # magnitudes whose squares overflow (found by an adversarial sweep: v_max = 1e155 made SCP call a path that
    # misses the goal "feasible"; beta = 1e308 gave an infinite objective)
    ("v_max", dict(start=(0, 0), goal=(1, 1), v_max=1e155)),
    ("beta", dict(start=(0, 0), goal=(1, 1), beta=1e308)),
    ("goal[0]", dict(start=(0, 0), goal=(1e101, 1))),
    ("obstacles[0].radius", dict(start=(0, 0), goal=(1, 1), obstacles=[{"center": [5, 5], "radius": 1e200}])),
    ("collision.margin", dict(start=(0, 0), goal=(1, 1), collision={"margin": 1e120})),
    # too many keep-out rows: a clear limit, not an out-of-memory crash
    ("steps", dict(start=(0, 0), goal=(1e5, 0), steps=100_000, obstacles=[Obstacle((5e4, 50), 1.0)] * 30)),
]


@pytest.mark.parametrize("field,kwargs", PROBLEM_CASES, ids=[f"{f}-{i}" for i, (f, _) in enumerate(PROBLEM_CASES)])
def test_problem_constructor_rejects(field, kwargs):
    with pytest.raises(ValueError) as e:
        Problem(**kwargs)
    msg = str(e.value)
    assert msg.startswith(field), msg
    assert "\n" not in msg and len(msg) < 300


def test_start_outside_moving_obstacle_at_t0_is_accepted():
    # the obstacle passes over the start only later: the start is valid
    pb = Problem(start=(0, 0), goal=(10, 10), steps=5, obstacles=[Obstacle((-3, 0), 1.0, velocity=(0, 5))])
    assert pb.obstacles[0].moving


@pytest.mark.parametrize(
    "field,kwargs",
    [
        ("collision.mode", dict(mode="exact")),
        ("collision.mode", dict(mode=["sampled"])),
        ("collision.mode", dict(mode=np.array([1, 2]))),
        ("collision.points_per_segment", dict(mode="sampled", points_per_segment=0)),
        ("collision.points_per_segment", dict(mode="sampled", points_per_segment="4")),
        ("collision.points_per_segment", dict(mode="sampled", points_per_segment=2.5)),
        ("collision.points_per_segment", dict(mode="waypoints", points_per_segment=-1)),
        ("collision.margin", dict(margin=float("nan"))),
    ],
)
def test_collision_rejects(field, kwargs):
    with pytest.raises(ValueError, match=f"^{field.replace('.', '[.]')}"):
        Collision(**kwargs)


def test_points_per_segment_zero_is_fine_outside_sampled_mode():
    assert Collision(mode="waypoints", points_per_segment=0).points_per_segment == 0
    assert Collision(mode="continuous", points_per_segment=0).mode == "continuous"


@pytest.mark.parametrize(
    "field,kwargs",
    [("center", dict(center=(np.nan, 0), radius=1)), ("radius", dict(center=(0, 0), radius=0)),
     ("radius", dict(center=(0, 0), radius=np.inf)), ("velocity", dict(center=(0, 0), radius=1, velocity=(1,)))],
)
def test_obstacle_rejects(field, kwargs):
    with pytest.raises(ValueError, match=f"^{field}"):
        Obstacle(**kwargs)


def test_with_rejects_unknown_field_and_revalidates():
    pb = scenarios.scenario()
    with pytest.raises(ValueError, match="^foo: unknown field"):
        pb.with_(foo=1)
    with pytest.raises(ValueError, match="^steps"):
        pb.with_(steps=0)


# ----------------------------------------------------------------------------- JSON
JSON_CASES = [
    ("problem", ""),
    ("problem", "   \n"),
    ("problem", "{"),
    ("problem", "not json"),
    ("problem", "[1, 2]"),
    ("problem", "null"),
    ("problem", "42"),
    ("problem", '"a string"'),
    ("problem", "[" * 100_000 + "]" * 100_000),
    ("problem", '{"start": [' + "1" * 5000 + ", 0], \"goal\": [1, 1], \"steps\": 3}"),
    ("foo", json.dumps(_d(foo=1))),
    ("start", json.dumps({"goal": [1, 1], "steps": 3})),
    ("steps", json.dumps({"start": [0, 0], "goal": [1, 1]})),
    ("start", '{"start": [NaN, 0], "goal": [1, 1], "steps": 3}'),
    ("start", '{"start": [1e999, 0], "goal": [1, 1], "steps": 3}'),
    ("goal", '{"start": [0, 0], "goal": [1, -Infinity], "steps": 3}'),
    ("steps", json.dumps(_d(steps=6.5))),
    ("steps", json.dumps(_d(steps="6"))),
    ("steps", json.dumps(_d(steps=True))),
    ("steps", json.dumps(_d(steps=0))),
    ("steps", json.dumps(_d(steps=10**6))),
    ("steps", '{"start": [0, 0], "goal": [1, 1], "steps": 1e300}'),
    ("beta", json.dumps(_d(beta=-1))),
    ("beta", json.dumps(_d(beta=[0.1]))),
    ("v_max", json.dumps(_d(v_max=0))),
    ("v_max", json.dumps(_d(v_max="fast"))),
    ("obstacles", json.dumps(_d(obstacles={"center": [5, 5], "radius": 2}))),
    ("obstacles[0]", json.dumps(_d(obstacles=[[5, 5, 2]]))),
    ("obstacles[0].radius", json.dumps(_d(obstacles=[{"center": [5, 5]}]))),
    ("obstacles[0].center", json.dumps(_d(obstacles=[{"radius": 1}]))),
    ("obstacles[0].radius", json.dumps(_d(obstacles=[{"center": [5, 5], "radius": 0}]))),
    ("obstacles[0].center", json.dumps(_d(obstacles=[{"center": [5], "radius": 1}]))),
    ("obstacles[0].velocity", json.dumps(_d(obstacles=[{"center": [5, 5], "radius": 1, "velocity": [1, None]}]))),
    ("obstacles[1].colour", json.dumps(_d(obstacles=[{"center": [5, 5], "radius": 1},
                                                     {"center": [2, 7], "radius": 1, "colour": "red"}]))),
    ("collision", json.dumps(_d(collision=[]))),
    ("collision.speed", json.dumps(_d(collision={"speed": 1}))),
    ("collision.mode", json.dumps(_d(collision={"mode": 3}))),
    ("collision.mode", json.dumps(_d(collision={"mode": "nope"}))),
    ("collision.points_per_segment", json.dumps(_d(collision={"mode": "sampled", "points_per_segment": 0}))),
    ("collision.margin", json.dumps(_d(collision={"margin": "0.1"}))),
    ("start", json.dumps(_d(obstacles=[{"center": [0, 0.5], "radius": 1}]))),
    ("goal", json.dumps(_d(obstacles=[{"center": [10, 10], "radius": 0.1}]))),
    ("goal", json.dumps(_d(steps=4, obstacles=[{"center": [6, 6], "radius": 0.5, "velocity": [1, 1]}]))),
]


@pytest.mark.parametrize("field,text", JSON_CASES, ids=[f"{f}-{i}" for i, (f, _) in enumerate(JSON_CASES)])
def test_from_json_rejects(field, text):
    with pytest.raises(ValueError) as e:
        Problem.from_json(text)
    msg = str(e.value)
    assert msg.startswith(field + ":") or msg.startswith(field + "[") or msg.startswith(field + "."), msg
    assert "\n" not in msg and len(msg) < 300


@pytest.mark.parametrize("value", [b"\xff\xfe", 5, None, ["a"]])
def test_from_json_rejects_non_text(value):
    with pytest.raises(ValueError, match="^problem: "):
        Problem.from_json(value)


BAD_JSON_TEXT = ["[" * 100_000 + "]" * 100_000, b'{"robots": \xff}', '{"robots": [], "steps": ' + "1" * 5000 + "}", "",
                 "  ", 5, None]


@pytest.mark.parametrize("cls", [Problem, MultiProblem])
@pytest.mark.parametrize("text", BAD_JSON_TEXT, ids=[f"text{i}" for i in range(len(BAD_JSON_TEXT))])
def test_both_problem_types_reject_malformed_json_with_one_line(cls, text):
    # found by the fourth adversarial sweep: MultiProblem.from_json raised RecursionError, UnicodeDecodeError
    # and an unprefixed int-digits ValueError where Problem.from_json gave "problem: ..." messages
    with pytest.raises(ValueError) as e:
        cls.from_json(text)
    msg = str(e.value)
    assert msg.startswith("problem: ") and "\n" not in msg and len(msg) < 300, msg


@pytest.mark.parametrize("cls", [Problem, MultiProblem])
def test_both_problem_types_reject_unreadable_files(cls, tmp_path):
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00")
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    for path in (tmp_path / "missing.json", tmp_path, tmp_path / "bin.json", tmp_path / "deep.json", 3, ""):
        with pytest.raises(ValueError, match="^problem: "):
            cls.load(path)


@pytest.mark.parametrize("value", [[], "x", 3, None, {1: 2}])
def test_from_dict_rejects_non_objects_and_odd_keys(value):
    with pytest.raises(ValueError):
        Problem.from_dict(value)


def test_load_rejects_unreadable(tmp_path):
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00")
    for path in (tmp_path / "missing.json", tmp_path, tmp_path / "bin.json"):
        with pytest.raises(ValueError, match="^problem: "):
            Problem.load(str(path))
    with pytest.raises(ValueError, match="^problem: "):
        Problem.load(3)  # an int would otherwise be opened as a file descriptor


def test_json_round_trip_still_works():
    pb = scenarios.scenario("two-obstacles", "tables2-5", steps=9, beta=0.3, v_max=2.7)
    assert Problem.from_json(pb.to_json()) == pb


# ----------------------------------------------------------------------------- scenarios
@pytest.mark.parametrize(
    "field,kwargs",
    [("scenario", dict(name="nope")), ("scenario", dict(name=["baseline"])), ("preset", dict(preset="nope")),
     ("preset", dict(preset=None)), ("steps", dict(steps=0)), ("beta", dict(beta=-1)), ("v_max", dict(v_max=0))],
)
def test_scenario_rejects(field, kwargs):
    with pytest.raises(ValueError, match=f"^{field}: "):
        scenarios.scenario(**kwargs)


# ----------------------------------------------------------------------------- solve() options
SOLVE_CASES = [
    ("problem", {}, {"problem": {"start": [0, 0]}}),
    ("method", {"method": "ipopt"}, {}),
    ("method", {"method": None}, {}),
    ("method", {"method": ["scp"]}, {}),
    ("bogus", {}, {"bogus": 1}),
    ("solver", {}, {"solver": "NOPE"}),
    ("solver", {}, {"solver": 3}),
    ("solver", {}, {"solver": "SCIPY"}),  # installed but cannot take second-order cones
    ("max_iterations", {}, {"max_iterations": 0}),
    ("max_iterations", {}, {"max_iterations": 2.5}),
    ("max_iterations", {}, {"max_iterations": True}),
    ("max_iterations", {}, {"max_iterations": 10**30}),
    ("trust_radius", {}, {"trust_radius": "a"}),
    ("trust_radius", {}, {"trust_radius": -1.0}),
    ("trust_radius", {}, {"trust_radius": float("nan")}),
    ("penalty", {}, {"penalty": float("inf")}),
    ("penalty_max", {}, {"penalty_max": 0}),
    ("feas_tol", {}, {"feas_tol": "x"}),
    ("kkt_tol", {}, {"kkt_tol": -1e-8}),
    ("polish_kkt", {}, {"polish_kkt": "no"}),
    ("verbose", {}, {"verbose": 1}),
    ("polygon_sides", {}, {"polygon_sides": 2}),
    ("polygon_sides", {}, {"polygon_sides": 8.0}),
    ("solver_options", {}, {"solver_options": 5}),
    ("solver_options", {}, {"solver_options": {"not_a_setting": 1}}),
    ("solver_options", {}, {"solver_options": {"max_iter": "many"}}),
    ("solver_options", {}, {"solver": "OSQP", "solver_options": {"not_a_setting": 1}}),
    ("settings", {}, {"settings": 5}),
    ("guess", {}, {"guess": "zigzag"}),
    ("guess", {}, {"guess": [[0, 0], [1, 1]]}),
    ("guess", {}, {"guess": [[np.nan, 0]] * 7}),
    ("guess", {}, {"guess": {"a": 1}}),
    ("guess", {}, {"guess": [[10**400, 0]] * 7}),
    ("guess", {}, {"guess": np.zeros((7, 2), dtype=complex)}),
    ("guess", {}, {"guess": [[1j, 0]] * 7}),
    ("guess", {}, {"guess": np.full((7, 2), 1e200)}),  # finite, but its squares overflow (was solver_error)
    ("guess", {}, {"guess": np.ones((7, 2), dtype=bool)}),
    ("guess", {}, {"guess": [[True, 0]] + [[1.0, 1.0]] * 6}),
    ("penalty", {}, {"penalty": 10**400}),
    ("kkt_tol", {}, {"kkt_tol": 10**400}),
    ("guess", {}, {"guess": np.full((7, 2), "1.5")}),
    ("guess", {}, {"guess": np.ma.masked_array(np.zeros((7, 2)), mask=np.eye(7, 2, dtype=bool))}),
    ("guess", {"method": "slsqp"}, {"guess": np.full((7, 2), -1e101)}),
    ("max_pops", {"global_search": True}, {"max_pops": "a"}),
    ("max_pops", {"global_search": True}, {"max_pops": -1}),
    ("max_pops", {"global_search": True}, {"max_pops": 1.5}),
    ("refine", {"global_search": True}, {"refine": "x"}),
    ("extra_guesses", {"global_search": True}, {"extra_guesses": None}),
    ("maxiter", {"method": "slsqp"}, {"maxiter": 0}),
    ("maxiter", {"method": "slsqp"}, {"maxiter": True}),
    ("ftol", {"method": "slsqp"}, {"ftol": float("nan")}),
    ("verbose", {"method": "slsqp"}, {"verbose": "yes"}),
    ("guess", {"method": "slsqp"}, {"guess": 5}),
    ("solver", {"method": "slsqp"}, {"solver": "CLARABEL"}),
]


@pytest.mark.parametrize("field,kw,options", SOLVE_CASES, ids=[f"{f}-{i}" for i, (f, _, _) in enumerate(SOLVE_CASES)])
def test_solve_rejects(field, kw, options):
    options = dict(options)
    pb = options.pop("problem", scenarios.scenario())
    with pytest.raises(ValueError) as e:
        api.solve(pb, **kw, **options)
    msg = str(e.value)
    assert msg.startswith(field), msg
    assert "\n" not in msg


def test_bad_solver_name_rejected_even_when_infeasibility_is_certified():
    # the straight-line certificate would return before building a subproblem: options are still checked first
    with pytest.raises(ValueError, match="^solver: "):
        api.solve(scenarios.scenario(steps=1), solver="NOPE")


def test_start_on_the_circle_up_to_rounding_prints_distinct_numbers():
    # the message shows enough digits that "distance < radius + margin" is visibly true
    r = 54.6194
    c = (r * (1 - 1e-13), 0.0)  # the start is 5e-12 inside the circle
    with pytest.raises(ValueError) as e:
        Problem(start=(0, 0), goal=(200, 0), obstacles=[Obstacle(c, r)])
    msg = str(e.value)
    d_txt = msg.split("distance ")[1].split(" ")[0]
    r_txt = msg.split("radius + margin = ")[1].rstrip(")")
    assert d_txt != r_txt and float(d_txt) < float(r_txt)


def test_valid_numpy_scalars_accepted():
    r = api.solve(scenarios.scenario(), max_iterations=np.int64(50), penalty=np.float64(1e3))
    assert r.status.value == "converged"


# ----------------------------------------------------------------------------- CLI
def _write(tmp_path: Path, name: str, content: str | bytes) -> str:
    p = tmp_path / name
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content)
    return str(p)


CLI_CASES = [  # on the command line an error names the flag (issue 26: --steps 0 as --steps 2.5)
    ("--beta", ["solve", "--beta", "abc"]),
    ("--beta", ["solve", "--beta", "nan"]),
    ("--beta", ["solve", "--beta", "inf"]),
    ("--beta", ["solve", "--beta", "-1"]),
    ("--v-max", ["solve", "--v-max", "-inf"]),
    ("--v-max", ["solve", "--v-max", "0"]),
    ("--v-max", ["solve", "--v-max", "-2"]),
    ("--steps", ["solve", "--steps", "2.5"]),
    ("--steps", ["solve", "--steps", "six"]),
    ("--steps", ["solve", "--steps"]),
    ("--steps", ["solve", "--steps", "0"]),
    ("--steps", ["solve", "--steps", "100001"]),
    ("--scenario", ["solve", "--scenario", "nope"]),
    ("--preset", ["solve", "--preset", "nope"]),
    ("--solver", ["solve", "--solver", "nope"]),
    ("--solver", ["compare", "--solver", "SCIPY"]),
    ("--method", ["solve", "--method", "nope"]),
    ("--solver", ["solve", "--method", "slsqp", "--solver", "OSQP"]),
    ("--guess", ["solve", "--guess", "no-such-file.json"]),
    ("--guess", ["solve", "--guess", "@deep"]),
    ("--guess", ["solve", "--guess", "@binary"]),
    ("--guess", ["solve", "--guess", "@empty"]),
    ("--guess", ["solve", "--guess", "@short_guess"]),
    ("--guess", ["solve", "--method", "slsqp", "--guess", "@bad_guess"]),
    ("--max-iterations", ["solve", "--max-iterations", "0"]),
    ("--max-iterations", ["solve", "--max-iterations", "x"]),
    ("--max-iterations", ["solve", "--method", "slsqp", "--max-iterations", "-1"]),
    ("problem", ["solve", "@empty"]),
    ("problem", ["solve", "@deep"]),
    ("problem", ["solve", "@binary"]),
    ("problem", ["solve", "@array"]),
    ("problem", ["solve", "@malformed"]),
    ("problem", ["solve", "missing.json"]),
    ("problem", ["solve", "@unknown_key", "--scenario", "baseline"]),
    ("--preset", ["solve", "@valid", "--preset", "table1"]),
    ("foo", ["solve", "@unknown_key"]),
    ("obstacles[0].zzz", ["solve", "@unknown_nested"]),
    ("collision.k", ["compare", "@unknown_collision"]),
    ("start", ["solve", "@start_inside"]),
    ("start", ["solve", "@nan_start"]),
    ("collision.points_per_segment", ["problem", "@pps0"]),
    ("--out", ["solve", "--out", "/nonexistent-dir/x.json"]),
    ("--foo", ["solve", "--foo"]),
    ("command", ["nope"]),
    ("command", []),
    ("--timeout", ["bench", "--quick", "--timeout", "-1"]),
    ("--timeout", ["bench", "--quick", "--timeout", "1e300"]),
    ("--seed", ["bench", "--quick", "--seed", "-3"]),
    ("--slsqp-every", ["soak", "--n", "2", "--slsqp-every", "0"]),
    ("--guess", ["solve", "--guess", "zigzag"]),
    ("--v-max", ["solve", "--v-max", "1e155"]),
    # found by the second adversarial sweep (tracebacks, ignored flags, unchecked values)
    ("--guess", ["solve-multi", "--scenario", "swap", "--guess", "@deep"]),
    ("--guess", ["solve-multi", "--scenario", "swap", "--guess", "@binary"]),
    ("--guess", ["solve-multi", "--scenario", "swap", "--guess", "no-such-file.json"]),
    ("--plot", ["solve-multi", "--scenario", "swap", "--plot", "out.xyz"]),
    ("--animate", ["solve-multi", "--scenario", "swap", "--gif", "/nonexistent-dir/x.gif"]),
    ("--plot", ["solve", "--plot", "/nonexistent-dir/x.png"]),
    ("--global", ["solve", "@multi", "--global"]),
    ("--first-order", ["solve", "@multi", "--first-order"]),
    ("--no-fallback", ["solve", "@multi", "--method", "slsqp", "--no-fallback"]),
    ("--max-classes", ["min-speed", "--max-classes", "-1"]),
    ("--max-classes", ["solve", "--global", "--max-classes", "1001"]),
    ("--max-classes", ["min-speed", "--max-classes", "1000000"]),
    ("beta", ["sweep", "--grid", "beta=-1", "--workers", "1", "--no-progress"]),
    ("steps", ["sweep", "--grid", "steps=0", "--workers", "1", "--no-progress"]),
    ("--max-iterations", ["sweep", "--grid", "beta=1", "--max-iterations", "0", "--workers", "1", "--no-progress"]),
    ("--methods", ["soak", "--n", "2", "--methods", "scp,scp"]),
    ("--out", ["soak", "--n", "2", "--out", "/nonexistent-dir/soak.csv"]),
    ("--workers", ["sweep", "--grid", "beta=1", "--workers", "100000"]),
    ("--guess", ["solve", "--guess", ""]),
    ("--solver", ["solve", "--solver", ""]),
    ("--solver", ["solve-multi", "--scenario", "swap", "--solver", ""]),
    # found by the third adversarial sweep: outputs checked only after the work, empty values taken as absent
    ("--out", ["solve", "--out", ""]),
    ("--out", ["solve", "--out", "DIR"]),
    ("--out", ["solve", "--out", "no-such-dir/"]),
    ("--out", ["sweep", "--grid", "beta=1", "--workers", "1", "--no-progress", "--out", "no-such-dir/"]),
    ("--out", ["compare", "--out", "/nonexistent-dir/x.json"]),
    ("--out", ["min-speed", "--out", "/nonexistent-dir/x.json"]),
    ("--out", ["min-speed", "--out", ""]),
    ("--out", ["solve-multi", "--scenario", "swap", "--out", "/nonexistent-dir/x.json"]),
    ("--out", ["sweep", "--grid", "beta=1", "--workers", "1", "--no-progress", "--out", "DIR"]),
    ("--out", ["sweep", "--grid", "beta=1", "--workers", "1", "--no-progress", "--out", ""]),
    ("--out", ["soak", "--n", "2", "--out", ""]),
    ("--out", ["bench", "--steps", "6", "--obstacles", "1", "--methods", "scp-clarabel", "--out", "@valid"]),
    ("--out", ["bench", "--steps", "6", "--obstacles", "1", "--methods", "scp-clarabel", "--out", "/dev/null/x"]),
    ("--plot", ["solve", "--plot", ""]),
    ("--animate", ["solve", "--animate", ""]),
    ("--plot", ["solve-multi", "--scenario", "swap", "--plot", ""]),
    ("--only", ["reproduce", "--only", "", "--out", "DIR"]),
    ("--only", ["reproduce", "--only", "table1_beta,", "--out", "DIR"]),
    ("--only", ["reproduce", "--only", "table1_beta,table1_beta", "--out", "DIR"]),
    ("--methods", ["soak", "--n", "2", "--methods", "scp,"]),
]

FILES = {
    "empty": "",
    "deep": "[" * 100_000,
    "multi": json.dumps({"robots": [{"start": [0, 0], "goal": [10, 10]}, {"start": [10, 10], "goal": [0, 0]}],
                         "separation": 1.0, "steps": 8, "obstacles": [{"center": [5, 5], "radius": 2.0}]}),
    "binary": b"\xff\xfe\x00\x01",
    "array": "[1, 2, 3]",
    "malformed": '{"start": [0, 0], ',
    "valid": json.dumps(OK),
    "unknown_key": json.dumps(_d(foo=1)),
    "unknown_nested": json.dumps(_d(obstacles=[{"center": [5, 5], "radius": 1, "zzz": 0}])),
    "unknown_collision": json.dumps(_d(collision={"k": 4})),
    "start_inside": json.dumps(_d(obstacles=[{"center": [0, 0], "radius": 1}])),
    "nan_start": '{"start": [NaN, 0], "goal": [1, 1], "steps": 3}',
    "pps0": json.dumps(_d(collision={"mode": "sampled", "points_per_segment": 0})),
    "short_guess": "[[0, 0], [1, 1]]",
    "bad_guess": '[["a", 0]]',
}


def _materialize(argv: list[str], tmp_path: Path) -> list[str]:
    out = []
    for a in argv:
        if a.startswith("@"):
            name = a[1:]
            out.append(_write(tmp_path, name + ".json", FILES[name]))
        elif a == "missing.json":
            out.append(str(tmp_path / "missing.json"))
        elif a == "DIR":
            out.append(str(tmp_path))
        else:
            out.append(a)
    return out


def _check_one_line(err: str, field: str) -> None:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"error: {field}"), lines[0]
    rest = lines[0][len("error: "):]
    assert ": " in rest and "Traceback" not in err


@pytest.mark.parametrize("field,argv", CLI_CASES, ids=[f"{f}-{i}" for i, (f, _) in enumerate(CLI_CASES)])
def test_cli_bad_input_exit_2_one_line(field, argv, tmp_path, capsys):
    code = cli.main(_materialize(argv, tmp_path))
    cap = capsys.readouterr()
    assert code == 2
    _check_one_line(cap.err, field)


@pytest.mark.parametrize("argv", [
    ["solve", "--scenario", "baseline", "--out", "/nonexistent-dir/r.json"],
    ["compare", "--scenario", "baseline", "--out", "/nonexistent-dir/r.json"],
    ["min-speed", "--scenario", "baseline", "--out", "/nonexistent-dir/r.json"],
    ["bench", "--steps", "6", "--obstacles", "1", "--methods", "scp-clarabel", "--out", "/dev/null/x"],
])
def test_unwritable_out_is_refused_before_any_solve(argv, monkeypatch, capsys):
    # nothing is solved (a solve that cannot be saved must not cost its time first)
    from scp_planner import api as api_mod
    from scp_planner.lab import bench
    from scp_planner.search import min_speed as minspeed

    def boom(*a, **k):
        raise AssertionError("solved before checking --out")

    monkeypatch.setattr(api_mod, "solve", boom)
    monkeypatch.setattr(minspeed, "min_speed", boom)
    monkeypatch.setattr(bench, "run", boom)
    assert cli.main(argv) == 2
    _check_one_line(capsys.readouterr().err, "--out")


def _run_module(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "scp_planner", *args], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=120)


@pytest.mark.parametrize(
    "field,argv",
    [("--beta", ["solve", "--beta", "x"]), ("problem", ["solve", "@deep"]), ("command", []),
     ("--guess", ["solve", "--guess", "@binary"]), ("--scenario", ["compare", "--scenario", "nope"])],
)
def test_python_dash_m_bad_input(field, argv, tmp_path):
    p = _run_module(_materialize(argv, tmp_path), tmp_path)
    assert p.returncode == 2, p.stderr
    _check_one_line(p.stderr, field)


def test_python_dash_m_good_input_exit_0(tmp_path):
    p = _run_module(["solve", "--scenario", "baseline"], tmp_path)
    assert p.returncode == 0, p.stderr
    assert "converged" in p.stdout


@pytest.mark.parametrize("d", [{"\n": None}, {"robots": [{"start": [0, 0], "goal": [1, 1], "a\nb": 1}], "steps": 3,
                                              "separation": 1.0}])
def test_multi_robot_unknown_key_with_a_newline_gives_one_line(d):
    # regression: found by the multi-robot JSON fuzz test; the raw key used to go into the message
    from scp_planner.model.team import MultiProblem

    with pytest.raises(ValueError) as e:
        MultiProblem.from_dict(d)
    assert "\n" not in str(e.value) and "unknown key" in str(e.value)


def test_cli_multi_dispatch_deep_json_is_clean(tmp_path, capsys):
    # regression: 'solve' first tries the multi-robot loader, which raised RecursionError on deep JSON
    p = tmp_path / "deep.json"
    p.write_text("[" * 100_000)
    assert cli.main(["solve", str(p)]) == 2
    _check_one_line(capsys.readouterr().err, "problem")


@pytest.mark.parametrize("options", [{"kkt_tol": np.float32(1e-8)}, {"feas_tol": np.float32(1e-9)},
                                     {"penalty": np.float32(100.0)}, {"max_iterations": np.int64(50)},
                                     {"global_search": True, "max_classes": np.int64(3)}])
def test_numpy_scalars_are_numbers(options):
    # found by the second adversarial sweep: np.float32 tolerances and np.int64 max_classes were "not numbers"
    res = api.solve(scenarios.scenario(), **options)
    assert res.success and res.kkt.stationarity <= 1e-8 * res.kkt.grad_scale


def test_min_speed_json_is_strict_when_no_collision_free_path_exists(tmp_path, capsys):
    # found by the second adversarial sweep: "lower_bound": Infinity (not JSON) for a start walled in by disks
    import math as _m

    obs = [{"center": [3 * _m.cos(a * _m.pi / 4), 3 * _m.sin(a * _m.pi / 4)], "radius": 1.6} for a in range(8)]
    f = _write(tmp_path, "ring.json", json.dumps(_d(obstacles=obs, collision={"mode": "continuous"})))
    out = tmp_path / "out.json"
    assert cli.main(["min-speed", f, "--out", str(out)]) == 1

    def no_constants(c):
        raise ValueError(c)

    printed = json.loads(capsys.readouterr().out.strip().splitlines()[-1], parse_constant=no_constants)
    assert printed["lower_bound"] is None and printed["v_max_min"] is None
    json.loads(out.read_text(), parse_constant=no_constants)


def test_output_piped_into_a_closed_reader_keeps_the_exit_code_and_the_files(tmp_path):
    # review: a BrokenPipeError handler returned 0 for a failed solve and skipped --out; now the CLI's stdout
    # drops output once the reader has gone, and the command finishes as usual
    out = tmp_path / "r.json"
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg", PYTHONUNBUFFERED="1")
    r, w = os.pipe()
    os.close(r)  # the reader is gone before anything is written
    p = subprocess.run([sys.executable, "-m", "scp_planner", "solve", "--scenario", "baseline", "--max-iterations", "1",
                        "--verbose", "--out", str(out)], stdout=w, stderr=subprocess.PIPE, text=True, env=env,
                       timeout=120)
    os.close(w)
    assert p.returncode == 1, p.stderr  # iteration_limit, as without the pipe
    assert "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr
    assert json.loads(out.read_text())["status"] == "iteration_limit"


class _FullDevice:
    """A stdout whose every write fails as on a full disk (what ``> /dev/full`` gives)."""

    def write(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    def flush(self):
        pass


@pytest.mark.parametrize("args", [["problem", "--scenario", "baseline"], ["scenarios"], ["--help"]])
def test_stdout_on_a_full_device_is_one_error_line_not_a_traceback(args, monkeypatch, capsys):
    # fifth sweep: `scp-planner problem ... > /dev/full` ended in an OSError traceback (exit 1); a write error
    # other than a gone reader is now reported once, exit 2, like an unwritable --out
    from scp_planner.cli.main import main

    monkeypatch.setattr(sys, "stdout", _FullDevice())
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    assert err.strip().splitlines() == ["error: stdout: cannot write (No space left on device)"]


def test_closed_stdout_is_not_a_traceback():
    # fifth sweep: with stdout closed (`>&-`, sys.stdout is None) the CLI died in _QuietPipe.flush
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    p = subprocess.run([sys.executable, "-c", "import os, sys; os.close(1); sys.stdout = None; "
                        "from scp_planner.cli.main import main; sys.exit(main(['scenarios']))"],
                       stderr=subprocess.PIPE, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.parametrize("text, field", [
    ('{"start": [0, 0], "goal": [10, 10], "steps": 6, "steps": 60}', "steps"),
    ('{"start": [0, 0], "goal": [10, 10], "steps": 6, "obstacles": [{"center": [5, 5], "radius": 1, "radius": 2}]}',
     "radius"),
    ('{"start": [0, 0], "goal": [10, 10], "steps": 6, "collision": {"mode": "sampled", "mode": "continuous"}}', "mode"),
])
def test_duplicate_json_keys_are_refused_not_silently_last_wins(text, field, tmp_path):
    # fifth sweep: json.loads keeps the last of a repeated key, so a file giving "steps" twice solved the second
    # value without a word; every JSON reader (Problem, MultiProblem, the CLI) now names the key
    for cls in (Problem, MultiProblem):
        with pytest.raises(ValueError, match=rf"^{field}: duplicate key"):
            cls.from_json(text)
    path = tmp_path / "dup.json"
    path.write_text(text)
    assert cli.main(["solve", str(path)]) == 2
    multi = tmp_path / "mdup.json"
    multi.write_text('{"robots": [{"start": [0, 0], "goal": [5, 0]}, {"start": [5, 0], "goal": [0, 0]}], '
                     '"steps": 8, "steps": 9}')
    assert cli.main(["solve-multi", str(multi)]) == 2


def test_numpy_bool_global_search_is_a_boolean_like_every_other_flag():
    # fifth sweep: solve(..., global_search=np.True_) was "expected True or False" while polish_kkt=np.True_ etc.
    # were accepted; a non-bool still fails
    pb = Problem(start=(0, 0), goal=(10, 0), steps=4, obstacles=[Obstacle((5, 0.2), 2.0)])
    assert api.solve(pb, global_search=np.False_).method == "scp"
    with pytest.raises(ValueError, match="^global_search: expected True or False"):
        api.solve(pb, global_search=1)
