"""The soak machinery, its audit, and a seeded CI subset of the soak."""

from __future__ import annotations

import csv
import re

import numpy as np
import pytest
from independent import violations as own_violations

from scp_planner import api
from scp_planner.cli import main as cli
from scp_planner.lab.soak import case_seed, random_problem, run_case, soak
from scp_planner.model import scenarios
from scp_planner.verify.audit import audit, violations


def _as_dict(pb):
    return pb.to_dict()


@pytest.mark.parametrize("seed", range(25))
def test_audit_agrees_with_the_tests_own_check(seed):
    """Two independent implementations (package audit, tests/independent.py) agree on random paths."""
    rng = np.random.default_rng(seed)
    pb, _ = random_problem(rng)
    P = np.linspace(pb.start, pb.goal, pb.steps + 1) + rng.normal(0, 0.5, (pb.steps + 1, 2))
    P[0], P[-1] = pb.start, pb.goal
    a = violations(pb, P)
    b = own_violations(_as_dict(pb), P)
    assert a["speed"] == pytest.approx(b["speed"], abs=1e-12)
    if pb.obstacles:
        assert a["keepout"] == pytest.approx(b["keepout"], abs=1e-12)


def test_audit_flags_violations():
    pb = scenarios.scenario("baseline", "tables2-5")
    straight = np.linspace(pb.start, pb.goal, pb.steps + 1)  # through the obstacle's centre
    v = violations(pb, straight)
    assert v["keepout"] == pytest.approx(2.1, abs=1e-12)  # radius 2 + margin 0.1 at the centre (5, 5)
    fast = pb.with_(v_max=2.0)
    assert violations(fast, straight)["speed"] == pytest.approx(np.hypot(10, 10) / 6 - 2.0, abs=1e-12)
    assert violations(pb, np.full((7, 2), np.nan))["speed"] == np.inf


def test_audit_of_a_real_solve_passes_and_of_a_doctored_one_fails():
    res = api.solve(scenarios.scenario("two-obstacles"))
    a = audit(res)
    assert res.status.value == "converged" and a["feasible"] and a["kkt_ok"] and not a["false_success"]
    res.trajectory = res.trajectory.copy()
    res.trajectory[3] += 0.5  # a lie: the status still says converged
    doctored = audit(res)
    assert doctored["false_success"] and not doctored["feasible"]


def test_case_seed_is_stable_and_distinct():
    assert case_seed(0, 5) == case_seed(0, 5)
    assert len({case_seed(0, i) for i in range(1000)}) == 1000
    assert case_seed(0, 1) != case_seed(1, 0)


def test_run_case_is_deterministic_and_never_raises(monkeypatch):
    case = {"index": 3, "seed": case_seed(0, 3), "methods": ["scp"]}
    a, b = run_case(case), run_case(case)
    for x, y in zip(a, b):
        x.pop("solve_time_s"), y.pop("solve_time_s")
        assert x == y

    def boom(*args, **kw):
        raise RuntimeError("injected")

    monkeypatch.setattr(api, "solve", boom)
    rows = run_case(case)
    assert rows[0]["status"] == "exception" and "injected" in rows[0]["message"]


def test_soak_counts_an_exception_as_a_failure(monkeypatch):
    def boom(*args, **kw):
        raise RuntimeError("injected")

    monkeypatch.setattr(api, "solve", boom)
    s = soak(2, 0, methods=["scp"])
    assert not s.ok and len(s.failures()) == 2


@pytest.mark.parametrize("kwargs,field", [({"n": 0}, "n"), ({"n": 2.5}, "n"), ({"seed": -1}, "seed"),
                                          ({"workers": 0}, "workers"), ({"methods": ["ipopt"]}, "methods"),
                                          ({"methods": []}, "methods")])
def test_soak_rejects_bad_arguments(kwargs, field):
    args = {"n": 1, "seed": 0, **kwargs}
    with pytest.raises(ValueError, match=f"^{field}: "):
        soak(args.pop("n"), args.pop("seed"), **args)


@pytest.mark.parametrize("argv,field", [(["--n", "0"], "--n"), (["--n", "x"], "--n"), (["--workers", "0"], "--workers"),
                                        (["--methods", "nope"], "--methods"), (["--seed", "-3"], "--seed")])
def test_soak_cli_bad_input(argv, field, capsys):
    assert cli.main(["soak", *argv]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {field}: ")


def test_worker_count_does_not_change_results():
    one = soak(4, 7, workers=1, methods=["scp"])
    two = soak(4, 7, workers=2, methods=["scp"])
    for a, b in zip(one.rows, two.rows):
        assert (a["index"], a["status"], a["iterations"], a["objective"]) == (b["index"], b["status"], b["iterations"],
                                                                              b["objective"])


@pytest.mark.slow
def test_soak_ci_subset(tmp_path, capsys):
    """40 seeded scenes through SCP (SLSQP is covered by the property tests): zero exceptions, zero false successes,
    zero false certificates; the CLI writes the CSV and exits 0."""
    out = tmp_path / "soak.csv"
    code = cli.main(["soak", "--n", "40", "--seed", "0", "--methods", "scp", "--workers", "2", "--quiet",
                     "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0, text
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 40 and {r["method"] for r in rows} == {"scp"}
    assert not any(r["status"] == "exception" for r in rows)
    assert all(r["false_success"] == "False" and r["false_certificate"] == "False" for r in rows)
    statuses = {r["status"] for r in rows}
    assert "converged" in statuses and "infeasible" in statuses  # the subset exercises both outcomes
    for label in ("false_success", "false_certificate", "exception"):
        assert re.search(rf"^{label}\s+0$", text, re.M), text


def test_csv_round_trip_and_combined_table(tmp_path):
    from scp_planner.lab.soak import read_csv, summary_from_csv, write_csv

    a = soak(3, 2, methods=["scp"])
    b = soak(3, 2, methods=["slsqp"])
    write_csv(str(tmp_path / "a.csv"), a.rows)
    write_csv(str(tmp_path / "b.csv"), b.rows)
    back = read_csv(str(tmp_path / "a.csv"))
    assert [r["objective"] for r in back] == [r["objective"] for r in a.rows]  # floats round-trip exactly
    both = summary_from_csv([str(tmp_path / "a.csv"), str(tmp_path / "b.csv")], seed=2)
    assert both.n == 3 and "scenes solved by both methods: 3" in both.table()


def test_soak_runs_on_any_executor_and_survives_a_dead_worker():
    from concurrent.futures import Future, ThreadPoolExecutor

    with ThreadPoolExecutor(2) as ex:
        s = soak(3, 5, methods=["scp"], executor=ex)
    assert [r["index"] for r in s.rows] == [0, 1, 2] and s.ok

    class DeadWorkers(ThreadPoolExecutor):
        def submit(self, fn, *a, **k):
            f = Future()
            f.set_exception(RuntimeError("worker killed"))
            return f

    with DeadWorkers(1) as ex:
        s = soak(2, 5, methods=["scp"], executor=ex)
    assert not s.ok and all(r["status"] == "exception" and "worker killed" in r["message"] for r in s.rows)
