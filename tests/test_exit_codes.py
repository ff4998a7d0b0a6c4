"""Exit codes match statuses everywhere: 0 converged, 1 any other result, 2 bad input."""

from __future__ import annotations

import json

import pytest

from scp_planner.cli import main as cli
from scp_planner.verify.result import Status, exit_code


@pytest.mark.parametrize("status,code", [(Status.CONVERGED, 0), (Status.INFEASIBLE, 1), (Status.ITERATION_LIMIT, 1),
                                         (Status.NOT_CONVERGED, 1), (Status.SOLVER_ERROR, 1)])
def test_exit_code_of_every_status(status, code):
    assert exit_code(status) == code


@pytest.mark.parametrize(
    "argv,status,code",
    [
        (["solve"], "converged", 0),
        (["solve", "--method", "slsqp"], "converged", 0),
        (["solve", "--max-iterations", "1"], "iteration_limit", 1),
        (["solve", "--method", "slsqp", "--max-iterations", "1"], "iteration_limit", 1),
        (["solve", "--steps", "4", "--v-max", "3"], "infeasible", 1),  # 4 * 3 = 12 < |goal - start| = 14.14
        (["solve", "--method", "slsqp", "--steps", "4", "--v-max", "3"], None, 1),
        (["solve", "--scenario", "two-obstacles", "--solver", "OSQP"], "converged", 0),
    ],
)
def test_solve_exit_code_matches_status(argv, status, code, tmp_path, capsys):
    out = tmp_path / "r.json"
    got = cli.main([*argv, "--out", str(out)])
    capsys.readouterr()
    res = json.loads(out.read_text())
    assert got == code
    assert got == (0 if res["status"] == "converged" else 1)
    if status is not None:
        assert res["status"] == status
    assert res["success"] == (res["status"] == "converged")


@pytest.mark.parametrize(
    "argv,code",
    [
        (["compare"], 0),
        (["compare", "--max-iterations", "1"], 1),  # both stop at one iteration
        (["compare", "--steps", "4", "--v-max", "3"], 1),
    ],
)
def test_compare_exit_code_is_the_worse_of_the_two(argv, code, tmp_path, capsys):
    out = tmp_path / "c.json"
    got = cli.main([*argv, "--out", str(out)])
    capsys.readouterr()
    d = json.loads(out.read_text())
    assert got == code
    assert got == max(0 if d[m]["status"] == "converged" else 1 for m in ("scp", "slsqp"))


def test_compare_with_zero_objective_does_not_crash(tmp_path, capsys):
    # start == goal: both objectives are 0 -- the relative difference must not divide by zero
    p = tmp_path / "p.json"
    p.write_text(json.dumps({"start": [1, 1], "goal": [1, 1], "steps": 3}))
    assert cli.main(["compare", str(p)]) == 0
    assert "relative objective difference" in capsys.readouterr().out


def test_bad_input_is_2_for_every_command(capsys):
    for argv in (["solve", "--steps", "0"], ["compare", "--beta", "-1"], ["problem", "--v-max", "0"],
                 ["soak", "--n", "0"], ["scenarios", "--bogus"]):
        assert cli.main(argv) == 2, argv
        assert capsys.readouterr().err.startswith("error: ")
