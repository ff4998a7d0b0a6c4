"""The scaling benchmark: structure and correctness only (timings are never asserted)."""

from __future__ import annotations

import csv
import os

import numpy as np
import pytest

from scp_planner.cli.main import main
from scp_planner.lab import bench
from scp_planner.lab.scenes import make_scene, witness
from scp_planner.nlp.program import NLP


@pytest.mark.parametrize("steps", [2, 6, 25, 101])
@pytest.mark.parametrize("n_obs", [1, 10, 50])
def test_scenes_are_feasible_by_construction(steps, n_obs):
    pb, info = make_scene(steps, n_obs, seed=steps)
    assert len(pb.obstacles) == n_obs
    W = witness(pb, np.asarray(info["corner"]))
    g = NLP(pb).ineq(pb.pack(W))
    assert np.max(g) <= 0.0  # the witness path satisfies every speed and keep-out row
    assert np.allclose(W[0], pb.start) and np.allclose(W[-1], pb.goal)
    # the same seed gives the same scene
    pb2, _ = make_scene(steps, n_obs, seed=steps)
    assert pb2.to_dict() == pb.to_dict()


def test_bench_rejects_bad_input(capsys):
    assert main(["bench", "--quick", "--methods", "scp-clarabel,nope"]) == 2
    assert "error: --methods" in capsys.readouterr().err
    assert main(["bench", "--steps", "1"]) == 2
    assert main(["bench", "--obstacles", "0"]) == 2
    assert "expected integers >= 1" in capsys.readouterr().err


def test_bench_accepts_one_obstacle(tmp_path):
    # --obstacles 1 (the paper's circle) is a valid count (it used to be parsed as a step count)
    assert main(["bench", "--steps", "6", "--obstacles", "1", "--methods", "scp-clarabel", "--timeout", "60",
                 "--out", str(tmp_path)]) == 0
    with open(tmp_path / "scaling.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["steps"], r["obstacles"], r["method"], r["status"]) for r in rows] == [("6", "1", "scp-clarabel", "converged")]


def test_bench_guess_is_the_start_of_every_method(tmp_path):
    # the same named start for every method; it is recorded in the outputs
    assert main(["bench", "--steps", "25", "--obstacles", "10", "--methods", "scp-clarabel,slsqp", "--guess", "shortest",
                 "--timeout", "120", "--out", str(tmp_path)]) == 0
    with open(tmp_path / "scaling.csv", newline="", encoding="utf-8") as fh:
        rows = {r["method"]: r for r in csv.DictReader(fh)}
    pb, _ = make_scene(25, 10)
    from scp_planner.reference.slsqp import solve_slsqp
    from scp_planner.scp.restarts import solve_scp

    ref = solve_scp(pb, guess="shortest")
    assert float(rows["scp-clarabel"]["objective"]) == pytest.approx(ref.objective, rel=1e-9)
    sl = solve_slsqp(pb, guess="shortest", feas_tol=bench.CHECK_FEAS, kkt_tol=bench.CHECK_STAT)
    assert float(rows["slsqp"]["objective"]) == pytest.approx(sl.objective, rel=1e-9)
    assert "'shortest' guess" in (tmp_path / "scaling.md").read_text(encoding="utf-8")
    assert main(["bench", "--guess", "nope"]) == 2


@pytest.mark.slow
def test_bench_quick_structure_and_correctness(tmp_path, capsys):
    out = tmp_path / "res"
    code = main(["bench", "--quick", "--out", str(out)])
    printed = capsys.readouterr().out
    # exit 1: a timing target FAILS (the machine's load decides) or a "converged" failed the independent check
    # (asserted row by row below)
    assert code == (1 if "[FAILS]" in printed else 0), printed
    for ext in ("csv", "md", "json", "png", "svg"):
        assert (out / f"scaling.{ext}").stat().st_size > 0
    with open(out / "scaling.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert set(rows[0]) == set(bench.FIELDS)
    got = {(int(r["steps"]), int(r["obstacles"]), r["method"]) for r in rows}
    want = {(T, n, m) for T in bench.QUICK_STEPS for n in bench.QUICK_OBSTACLES for m in bench.METHODS}
    assert got == want
    for r in rows:
        if r["status"] == "converged":
            # the same independent KKT check for every method
            assert r["check_pass"] == "True", r
            assert float(r["primal"]) <= bench.CHECK_FEAS
        if r["status"] == "skipped":
            assert r["note"].startswith("skipped"), r
    scp = [r for r in rows if r["method"] == "scp-clarabel"]
    assert all(r["status"] == "converged" for r in scp), [(r["steps"], r["obstacles"], r["status"]) for r in scp]
    # SCP's certified point is never worse than the best certified point of any method by
    # more than solver accuracy, except where methods converge to different local minima
    # (random scenes): then the gap is reported, so it must at least be a number
    for r in scp:
        assert np.isfinite(float(r["obj_rel_vs_best"]))
    assert "| T | obst | method |" in printed and "T=6 SCP wall <= SLSQP" in printed
    assert os.path.exists(out / "scaling.json")


def test_figure_marks_time_outs(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    rows = [
        {"steps": 6, "obstacles": 10, "method": "scp-clarabel", "status": "converged", "wall_s": 0.04, "check_pass": True},
        {"steps": 100, "obstacles": 10, "method": "scp-clarabel", "status": "converged", "wall_s": 0.1, "check_pass": True},
        {"steps": 6, "obstacles": 10, "method": "ipopt", "status": "converged", "wall_s": 0.05, "check_pass": True},
        {"steps": 100, "obstacles": 10, "method": "ipopt", "status": "timeout", "timeout_s": 300.0, "check_pass": False},
        {"steps": 100, "obstacles": 10, "method": "slsqp", "status": "timeout", "timeout_s": 300.0, "check_pass": False},
    ]
    seen = {}
    real_close = plt.close

    def keep(fig=None):
        seen["fig"] = fig
        real_close(fig)

    monkeypatch.setattr(plt, "close", keep)
    bench.figure(rows, str(tmp_path / "f.png"))
    assert (tmp_path / "f.png").stat().st_size > 0
    ax = seen["fig"].axes[0]
    # both time-outs are drawn at (100, 300 s) and labelled, also slsqp's (it has no finished case), each in
    # its method's fixed colour, and every method is in the legend
    outs = [line for line in ax.get_lines() if len(line.get_xydata()) == 1
            and tuple(np.round(line.get_xydata()[0], 6)) == (100.0, 300.0)]
    assert sorted(line.get_color() for line in outs) == ["C2", "C3"]  # slsqp, ipopt
    assert [t.get_text() for t in ax.texts] == ["time-out", "time-out"]
    assert ax.get_ylim()[1] > 300.0
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[:3] == ["scp-clarabel", "slsqp", "ipopt"] and "time-out (at the limit)" in labels


def test_restart_note_says_which_rounds_iter_counts():
    from scp_planner.lab.bench import restart_note

    assert restart_note({"solver_time_s": 1.0}, 5) == ""
    note = restart_note({"fallback": {}, "rounds_all_runs": 11}, 11)
    assert "fallback" in note and "11 rounds in all runs" in note and "returned run" in note
    assert "rounds in all runs" not in restart_note({"fallback": {}}, 3)  # SLSQP / IPOPT: no round count
