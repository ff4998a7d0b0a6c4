"""The audit confirms shortest-path infeasibility certificates with its own polygon lower bound."""

import copy
import math

import numpy as np

from scp_planner import api
from scp_planner.geometry.tangent import shortest_length
from scp_planner.lab.global_bench import random_scene
from scp_planner.lab.soak import random_problem
from scp_planner.verify.audit import audit, certificate_holds, path_length_lower_bound


def test_polygon_lower_bound_is_below_and_close_to_the_tangent_graph_length():
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(25):
        pb = random_scene(rng, obstacles=(1, 6))
        L = shortest_length(pb)
        Lp = path_length_lower_bound(pb)
        if Lp is None or not math.isfinite(L):
            continue
        checked += 1
        # inscribed 32-gons: never longer than the exact path around the circles, and within 1% of it
        assert Lp <= L * (1 + 1e-9)
        assert Lp >= 0.99 * L
    assert checked >= 20


def test_shortest_path_certificates_are_confirmed_and_a_forged_one_is_flagged():
    # soak scenes whose certificate is the shortest-path kind (T v_max >= |goal - start|)
    for seed in (43223770, 1822197213, 3099408340):
        pb, _ = random_problem(np.random.default_rng(seed))
        res = api.solve(pb)
        assert res.status.value == "infeasible" and res.info["certificate"]["kind"] == "shortest-path reach"
        assert pb.steps * pb.v_max >= math.hypot(pb.goal[0] - pb.start[0], pb.goal[1] - pb.start[1])
        assert certificate_holds(res) is True
        assert not audit(res)["false_certificate"]
    # a certificate attached to a feasible problem's result is not confirmed
    pb = random_scene(np.random.default_rng([0, 1]))
    ok = api.solve(pb)
    assert ok.status.value == "converged"
    forged = copy.copy(ok)
    forged.info = dict(ok.info, certificate={"kind": "shortest-path reach"})
    assert certificate_holds(forged) is False and audit(forged)["false_certificate"]
