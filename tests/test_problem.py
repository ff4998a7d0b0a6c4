"""Problem model: validation messages name the field; JSON round trip."""

import json
import math

import pytest

from scp_planner import Collision, Obstacle, Problem, scenario
from scp_planner.model.scenarios import PRESETS, SCENARIOS


def base_dict():
    return scenario("baseline", "tables2-5").to_dict()


def test_json_round_trip_all_scenarios_and_presets():
    for name in SCENARIOS:
        for preset in PRESETS:
            p = scenario(name, preset, steps=8, beta=0.3, v_max=2.9)
            q = Problem.from_json(p.to_json())
            assert q == p
            assert json.loads(q.to_json()) == p.to_dict()


def test_moving_obstacle_round_trip_keeps_velocity():
    p = Problem((0, 0), (10, 0), steps=10, obstacles=(Obstacle((5, 3), 1.0, velocity=(0, -0.5)),))
    q = Problem.from_dict(p.to_dict())
    assert q.obstacles[0].velocity == (0.0, -0.5)
    assert q.obstacles[0].center_at(2.0).tolist() == [5.0, 2.0]


def test_pack_unpack_order_is_x_then_y():
    p = scenario("baseline", steps=2)
    z = p.pack([[0, 0], [1, 2], [10, 10]])
    assert z.tolist() == [0, 1, 10, 0, 2, 10]
    assert p.unpack(z).tolist() == [[0, 0], [1, 2], [10, 10]]


@pytest.mark.parametrize(
    "patch, field",
    [
        ({"steps": 0}, "steps"),
        ({"steps": 2.5}, "steps"),
        ({"steps": "6"}, "steps"),
        ({"steps": 10**6}, "steps"),
        ({"beta": -0.1}, "beta"),
        ({"beta": float("nan")}, "beta"),
        ({"v_max": 0}, "v_max"),
        ({"v_max": float("inf")}, "v_max"),
        ({"start": [0, float("nan")]}, "start[1]"),
        ({"start": [0]}, "start"),
        ({"goal": "ten"}, "goal"),
        ({"start": [5.0, 4.0]}, "start"),  # inside the obstacle
        ({"goal": [5.0, 7.05]}, "goal"),  # inside radius + margin (2.1), outside the radius
        ({"obstacles": [{"center": [5, 5], "radius": 0}]}, "obstacles[0].radius"),
        ({"obstacles": [{"center": [5, 5], "radius": -1}]}, "obstacles[0].radius"),
        ({"obstacles": [{"center": [5, 5]}]}, "obstacles[0].radius"),
        ({"obstacles": [{"center": [5, 5], "radius": 1, "colour": "red"}]}, "obstacles[0].colour"),
        ({"collision": {"mode": "exact"}}, "collision.mode"),
        ({"collision": {"mode": "sampled", "points_per_segment": 0}}, "collision.points_per_segment"),
        ({"collision": {"margin": -0.1}}, "collision.margin"),
        ({"collision": {"margin": 0.1, "foo": 1}}, "collision.foo"),
        ({"speed": 3}, "speed"),
    ],
)
def test_bad_input_names_the_field(patch, field):
    d = base_dict()
    d.update(patch)
    with pytest.raises(ValueError) as exc:
        Problem.from_dict(d)
    assert str(exc.value).startswith(field + ":") or str(exc.value).startswith(field), str(exc.value)


@pytest.mark.parametrize("text", ["", "{", "[1, 2]", "null", '{"start": [0,0]}'])
def test_malformed_json(text):
    with pytest.raises(ValueError):
        Problem.from_json(text)


def test_start_on_the_inflated_boundary_is_allowed():
    # exactly at radius + margin is outside (the constraint is >=)
    p = Problem((5.0, 5.0 - 2.1), (10, 10), obstacles=(Obstacle((5, 5), 2.0),), collision=Collision(margin=0.1))
    assert math.isclose(p.start[1], 2.9)


def test_moving_goal_checked_at_final_time():
    # obstacle reaches the goal at t = T
    with pytest.raises(ValueError, match="goal"):
        Problem((0, 3), (10, 0), steps=10, obstacles=(Obstacle((0, 0.0), 0.5, velocity=(1.0, 0.0)),))
    # the same obstacle standing still is harmless
    Problem((0, 3), (10, 0), steps=10, obstacles=(Obstacle((0, 0.0), 0.5),))


def test_the_keepout_row_limit_counts_the_mode_s_rows():
    # found by the waypoint-certificate review: waypoints mode was charged points_per_segment + 1 rows per step
    # (the default 4 interior points it ignores): T = 10000 x 200 obstacles was refused as 10M rows, it has 2M
    import json

    from scp_planner.model.problem import MAX_KEEPOUT_ROWS

    obs = [{"center": [5 + 0.01 * i, 50], "radius": 0.1} for i in range(200)]
    doc = {"start": [0, 0], "goal": [10, 10], "steps": 10000, "v_max": 1, "obstacles": obs, "collision": {"mode": "waypoints"}}
    assert Problem.from_json(json.dumps(doc)).steps == 10000
    assert 10000 * 200 <= MAX_KEEPOUT_ROWS
    doc["collision"] = {"mode": "sampled", "points_per_segment": 4}
    with pytest.raises(ValueError, match="^steps: .* 10000000 keep-out rows"):
        Problem.from_json(json.dumps(doc))


def test_a_byte_order_mark_is_accepted(tmp_path):
    # found by the fifth sweep: a UTF-8 BOM (as some Windows editors write) was refused as malformed JSON
    text = '{"start": [0, 0], "goal": [10, 10], "steps": 6}'
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert Problem.load(path) == Problem.from_json(text)
    assert Problem.from_json("\ufeff" + text) == Problem.from_json(text)
    assert Problem.from_json(b"\xef\xbb\xbf" + text.encode()) == Problem.from_json(text)
    with pytest.raises(ValueError, match="^problem: malformed JSON"):
        Problem.from_json("\ufeff\ufeff" + text)  # one mark only
