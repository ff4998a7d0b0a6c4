"""Plots, per-iterate history, the GIF of SCP iterates and the solve --plot/--animate options."""

from __future__ import annotations

import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from PIL import Image  # noqa: E402

from scp_planner import NLP, scenario, solve  # noqa: E402
from scp_planner.cli.main import main  # noqa: E402
from scp_planner.lab.sweep import sweep  # noqa: E402
from scp_planner.verify.history import history_frame, iterates, kkt_per_iterate  # noqa: E402
from scp_planner.viz.animation import animate_scp  # noqa: E402
from scp_planner.viz.plotting import plot_convergence, plot_halfplanes, plot_tradeoff, plot_trajectory  # noqa: E402


@pytest.fixture(scope="module")
def scp_iterates():
    # beta = 1 under the table1 preset takes several rounds before the polish
    return solve(scenario("two-obstacles", "table1", beta=1.0), method="scp", store_iterates=True)


def test_store_iterates_records_every_round(scp_iterates):
    res = scp_iterates
    assert res.success and len(res.history) == res.iterations >= 3
    Ps = iterates(res)
    assert len(Ps) == len(res.history)
    assert all(P.shape == (res.problem.steps + 1, 2) for P in Ps)
    np.testing.assert_array_equal(Ps[-1], res.trajectory)  # the last record is the returned point
    nlp = NLP(res.problem)
    for h, P in zip(res.history, Ps):  # each record's objective is the objective of its iterate
        assert abs(nlp.objective(res.problem.pack(P)) - h["objective"]) <= 1e-9 * abs(h["objective"])
    json.dumps(res.to_dict())  # iterates stay JSON-ready


def test_iterates_are_off_by_default():
    res = solve(scenario("baseline"), method="scp")
    assert res.history and all("iterate" not in h for h in res.history)
    with pytest.raises(ValueError, match="store_iterates"):
        iterates(res)


def test_kkt_per_iterate_ends_at_the_certificate(scp_iterates):
    reps = kkt_per_iterate(scp_iterates)
    assert reps[-1].stationarity <= 1e-8
    assert reps[0].stationarity > 1e-3  # the first iterate is not a KKT point
    df = history_frame(scp_iterates)
    assert "iterate" not in df.columns and np.allclose(df["kkt_stationarity"], [r.stationarity for r in reps])


def test_halfplanes_are_tangent_to_the_inflated_circle():
    pb = scenario("baseline", "tables2-5")
    res = solve(pb)
    fig, ax = plt.subplots()
    plot_halfplanes(pb, res.trajectory, ax)
    c, R = np.array(pb.obstacles[0].center), pb.obstacles[0].radius + pb.collision.margin
    tangents = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-"]
    assert tangents
    labels = {ln.get_label() for ln in tangents}
    assert "linearized keep-out, active" in labels  # the optimum touches the margin ring
    for ln in tangents:
        (x0, x1), (y0, y1) = ln.get_xdata(), ln.get_ydata()
        p, q = np.array([x0, y0]), np.array([x1, y1])
        mid, d = (p + q) / 2, q - p
        assert abs(np.linalg.norm(mid - c) - R) < 1e-9  # touches the circle ...
        assert abs(np.dot(mid - c, d)) < 1e-9  # ... at a right angle to the radius
    plt.close(fig)


def test_plot_functions_take_and_return_ax(scp_iterates):
    fig, axes = plt.subplots(1, 3)
    assert plot_trajectory(scp_iterates.problem, scp_iterates.trajectory, axes[0]) is axes[0]
    assert plot_convergence(scp_iterates, axes[1]) is axes[1]
    labels = axes[1].get_legend_handles_labels()[1]
    assert "KKT stationarity (est.)" in labels and axes[1].get_yscale() == "log"
    df = sweep({"v_max": [1.0, 2.5, 3.0]}, workers=1, progress=False)
    assert plot_tradeoff(df, "v_max", "path_length", axes[2]) is axes[2]
    curve = axes[2].get_lines()[0]
    assert list(curve.get_xdata()) == [2.5, 3.0]  # the infeasible case is not drawn as a result
    # labelled by what it is: v_max = 1 is certified infeasible, not "not converged"
    assert any(ln.get_label() == "infeasible (no result shown)" for ln in axes[2].get_lines())
    with pytest.raises(ValueError, match="nope"):
        plot_tradeoff(df, "v_max", "nope")
    plt.close(fig)


def test_animate_writes_one_frame_per_iteration(scp_iterates, tmp_path):
    out = tmp_path / "a.gif"
    n = animate_scp(scp_iterates, str(out), fps=4, dpi=50)
    assert n == len(scp_iterates.history)
    with Image.open(out) as im:
        assert im.n_frames == n


def test_cli_plot_and_animate(tmp_path, capsys):
    png, gif, js = tmp_path / "o.png", tmp_path / "o.gif", tmp_path / "o.json"
    rc = main(["solve", "--scenario", "baseline", "--preset", "tables2-5",
               "--plot", str(png), "--animate", str(gif), "--out", str(js)])
    assert rc == 0
    hist = json.loads(js.read_text())["history"]
    with Image.open(gif) as im:
        assert im.n_frames == len(hist) >= 3
    with Image.open(png) as im:
        assert im.format == "PNG" and im.size[0] > 800 and im.size[1] > 400
    # main() rebuilds the parser each call: the hook must not be registered twice
    from scp_planner.cli import hooks as cli

    assert sum(h.__name__ == "solve_hook" for h in cli._SOLVE_HOOKS) == 1


def test_cli_plot_with_slsqp_and_bad_paths(tmp_path, capsys):
    png = tmp_path / "s.png"
    assert main(["solve", "--scenario", "baseline", "--method", "slsqp", "--plot", str(png)]) == 0
    assert png.stat().st_size > 0
    assert main(["solve", "--method", "slsqp", "--animate", str(tmp_path / "x.gif")]) == 2
    assert "--animate: needs --method scp" in capsys.readouterr().err
    assert main(["solve", "--animate", str(tmp_path / "x.png")]) == 2
    assert main(["solve", "--plot", str(tmp_path / "missing" / "x.png")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_moving_obstacle_drawn_at_every_waypoint_time():
    from matplotlib.patches import Circle

    from scp_planner import Collision, Obstacle, Problem

    pb = Problem(start=(0, 0), goal=(10, 10), steps=10, obstacles=[Obstacle((8, 2), 1.5, velocity=(-0.6, 0.6))],
                 collision=Collision("continuous", 0, 0.1))
    fig, ax = plt.subplots()
    plot_trajectory(pb, None, ax)
    centres = sorted(tuple(np.round(p.center, 9)) for p in ax.patches if isinstance(p, Circle) and not p.get_fill())
    expected = sorted(tuple(np.round(pb.obstacles[0].center_at(t), 9)) for t in range(pb.steps + 1))
    assert centres == expected  # margin ring at t=0 plus one outline per later waypoint time
    plt.close(fig)


def test_cli_animate_without_iterations_warns_and_keeps_the_status(tmp_path, capsys):
    gif = tmp_path / "none.gif"
    rc = main(["solve", "--scenario", "baseline", "--steps", "4", "--animate", str(gif)])
    assert rc == 1  # certified infeasible before any iteration: a result, not bad input
    assert not gif.exists() and "no SCP iterations" in capsys.readouterr().err


# ---- save(): the file named, or a stem's PNG and SVG (issue 26, item 6)
def test_save_writes_exactly_the_file_named(tmp_path):
    from scp_planner.viz.plotting import save

    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1])
    for name in ("a.png", "b.svg", "c.pdf"):
        assert save(fig, tmp_path / name) == [str(tmp_path / name)]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.svg", "c.pdf"]  # no a.png.png
    with Image.open(tmp_path / "a.png") as im:
        assert im.format == "PNG"
    assert (tmp_path / "b.svg").read_text().lstrip().startswith("<?xml")
    assert (tmp_path / "c.pdf").read_bytes().startswith(b"%PDF")
    stem = tmp_path / "sub" / "fig"  # a stem keeps the documented PNG + SVG (the paper's figures in results/)
    assert save(fig, str(stem)) == [f"{stem}.png", f"{stem}.svg"]
    assert sorted(p.name for p in (tmp_path / "sub").iterdir()) == ["fig.png", "fig.svg"]
    with pytest.raises(ValueError, match=r"run\.v2.*unknown image suffix '\.v2'"):
        save(fig, tmp_path / "run.v2")
    with pytest.raises(ValueError, match="stem only"):
        save(fig, tmp_path / "d.png", formats=("svg",))
    with pytest.raises(ValueError, match="formats"):
        save(fig, tmp_path / "e", formats=("png", "nope"))
    assert not list(tmp_path.glob("run*")) and not list(tmp_path.glob("d.*")) and not list(tmp_path.glob("e.*"))
    plt.close(fig)


# ---- titles say what was solved (issue 26, item 7)
def _global_scene():
    from scp_planner import Collision, Obstacle, Problem

    return Problem(start=(0, 0), goal=(10, 10), steps=12, beta=0.1, v_max=2.0,
                   obstacles=[Obstacle((3, 6), 1.2), Obstacle((7, 4), 1.2), Obstacle((5, 5), 0.8),
                              Obstacle((6.5, 8), 1.0)],
                   collision=Collision("sampled", 2, 0.05))


def test_titles_say_local_or_global_and_the_bound():
    from scp_planner.viz.plotting import plot_result, result_title

    local = solve(scenario("baseline"), method="scp")
    t = result_title(local)
    assert t.startswith("scp, local search: converged, J = ") and "bound" not in t
    glob = solve(_global_scene(), global_search=True)
    t = result_title(glob)
    lb, gap = glob.info["lower_bound"], glob.info["gap"]
    assert t.startswith(f"scp, global search (class {glob.info['homotopy_class']}): converged")
    assert f"certified lower bound J >= {lb:.6g}, gap {gap:.3%}" in t
    ax = plot_result(glob)  # a new figure gets the title ...
    assert ax.get_title() == t
    fig, ax2 = plt.subplots()
    plot_result(glob, ax2)  # ... an overlay on given axes keeps its own
    assert ax2.get_title() == ""
    plt.close("all")
    # a certified-infeasible global result: the bound is +inf, no objective claimed
    bad = solve(scenario("baseline", steps=4), global_search=True)
    assert bad.status.value == "infeasible"
    assert result_title(bad) == "scp, global search: infeasible\ncertified lower bound +inf (no feasible path)"


def test_cli_plot_title_after_global(tmp_path):
    svg = tmp_path / "g.svg"
    with matplotlib.rc_context({"svg.fonttype": "none"}):  # text stays text in the SVG
        assert main(["solve", "--scenario", "two-obstacles", "--global", "--plot", str(svg)]) == 0
    text = svg.read_text()
    assert "global search (class" in text and "certified lower bound J &gt;= 33.3333" in text and "gap" in text
    svg2 = tmp_path / "l.svg"
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        assert main(["solve", "--scenario", "baseline", "--plot", str(svg2)]) == 0
    text = svg2.read_text()
    assert "scp, local search: converged" in text and "lower bound" not in text


# ---- GIF frames: only the active rows, one fixed legend (issue 26, item 11)
def _independent_active(problem, prev, cur, tol=1e-4):
    """Rows whose tangent at ``prev``'s checked point binds at ``cur``'s checked point (fixed fractions)."""
    nlp = NLP(problem)
    g0, g1 = nlp.check_points(problem.pack(prev)), nlp.check_points(problem.pack(cur))
    slack = np.einsum("ij,ij->i", g0["n"], g1["p"] - g0["c"]) - nlp.checks.R
    return np.flatnonzero(slack <= tol)


def test_frames_show_only_the_active_rows_with_one_legend(scp_iterates):
    from scp_planner.geometry.guesses import initial_guess
    from scp_planner.viz.animation import draw_frame

    res = scp_iterates  # waypoints mode: the checked points are the waypoints
    pb = res.problem
    Ps = iterates(res)
    init = initial_guess(pb, "sine")
    c = [np.asarray(o.center) for o in pb.obstacles]
    legends, drawn_total = [], 0
    for k in range(len(Ps)):
        fig, ax = plt.subplots()
        draw_frame(res, k, ax, previous=init, Ps=Ps)
        tangents = [ln for ln in ax.get_lines() if ln.get_color() == "tab:red" and ln.get_linestyle() == "-"
                    and len(ln.get_xdata()) == 2]
        want = _independent_active(pb, Ps[k - 1] if k else init, Ps[k])
        assert len(tangents) == len(want) < NLP(pb).checks.size  # not every row: only the binding ones
        for ln in tangents:  # each touches an inflated circle at a right angle to its radius
            mid = np.array([np.mean(ln.get_xdata()), np.mean(ln.get_ydata())])
            assert min(abs(np.linalg.norm(mid - ci) - o.radius - pb.collision.margin)
                       for ci, o in zip(c, pb.obstacles)) < 1e-9
        drawn_total += len(tangents)
        legends.append([t.get_text() for t in ax.get_legend().get_texts()])
        plt.close(fig)
    assert drawn_total > 0
    assert all(lg == legends[0] for lg in legends)  # same entries, same order, every frame
    assert legends[0][:2] == ["obstacle", "trust box (around previous iterate)"]  # no margin in table1
