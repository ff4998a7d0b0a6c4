"""``scp-planner solve-multi``: several robots; and ``scp-planner solve`` on a multi-robot file.

``solve`` keeps its own behaviour for single-robot files; a problem file with a
``"robots"`` key (or ``--scenario swap``/``swap3``) is dispatched here (same options: ``--method``
including ``independent``, ``--solver``, ``--max-iterations``, ``--guess``, ``--out``, ``--verbose``,
``--plot``/``--animate``, ``--beta``/``--steps``/``--v-max``/``--separation``).
"""

from __future__ import annotations

import argparse
from typing import Any

from scp_planner.cli.args import (
    check_out_file,
    check_output_path,
    float_arg,
    int_arg,
    named_by_flag,
    solver_options_from_args,
    write_json,
    writing,
)
from scp_planner.geometry.guesses import TEAM_GUESSES
from scp_planner.model.problem import Problem, loads_strict
from scp_planner.model.team import MULTI_SCENARIOS, MultiProblem, is_multi_dict, multi_scenario


def _load_multi_if_any(path: str | None) -> MultiProblem | None:
    if not path:
        return None
    try:
        with open(path, encoding="utf-8-sig") as fh:
            d = loads_strict(fh.read())
    except (OSError, ValueError, RecursionError):  # ValueError: bad JSON, not UTF-8, too many digits
        return None  # the ordinary loader reports the problem with the file
    return MultiProblem.from_dict(d) if is_multi_dict(d) else None


def _problem(args: argparse.Namespace) -> MultiProblem:
    path = getattr(args, "problem", None)
    scen = getattr(args, "scenario", None)
    if path and scen:
        raise ValueError("problem: give either a problem file or --scenario, not both")
    if path:
        mp = _load_multi_if_any(path)
        if mp is None:
            Problem.load(path)  # raises the precise error for unreadable / malformed files
            raise ValueError(f"problem: {path!r} has no \"robots\" key (use scp-planner solve for one robot)")
    else:
        name = scen or "swap3"
        if name not in MULTI_SCENARIOS:
            raise ValueError(f"--scenario: unknown multi-robot scenario {name!r} (choose from {', '.join(MULTI_SCENARIOS)})")
        mp = multi_scenario(name)
    changes: dict[str, Any] = {}
    for key in ("beta", "steps", "v_max", "separation"):
        v = getattr(args, key, None)
        if v is not None:
            changes[key] = v
    return _with(mp, changes)


def _with(mp: MultiProblem, changes: dict[str, Any]) -> MultiProblem:
    """``mp`` with the flags' overrides; an error names the flag (``--steps: ...``), as for one robot."""
    try:
        return mp.with_(**changes) if changes else mp
    except ValueError as exc:
        raise ValueError(named_by_flag(str(exc), list(changes))) from None


def _options(args: argparse.Namespace) -> dict:
    return solver_options_from_args(args, args.method, None, guesses=TEAM_GUESSES,
                                    guess_what="JSON trajectories [[[x, y], ...], ...]")


#: what ``--plot`` may write for several robots (no extension: both .png and .svg)
_PLOT_FORMATS = (".png", ".svg", ".pdf")


def _check_outputs(args: argparse.Namespace) -> tuple[str | None, str | None]:
    """``--plot`` and ``--animate`` (old spelling ``--gif``) checked before solving."""
    plot_path = getattr(args, "plot", None)
    gif_path = getattr(args, "animate", None)
    if plot_path is not None:
        check_output_path("--plot", plot_path, _PLOT_FORMATS, allow_stem=True)
    if gif_path is not None:
        check_output_path("--animate", gif_path, (".gif",))
    check_out_file("--out", getattr(args, "out", None))
    return plot_path, gif_path


def run(args: argparse.Namespace, mp: MultiProblem | None = None) -> int:
    """Solve the multi-robot problem of ``args``; print the summary; write JSON / plots."""
    from scp_planner.scp.loop import format_history
    from scp_planner.teams import solve_multi

    mp = mp if mp is not None else _problem(args)
    plot_path, gif_path = _check_outputs(args)
    res = solve_multi(mp, method=args.method, **_options(args))
    if getattr(args, "verbose", False) and res.history:
        print(format_history(res.history))
    print(res.summary())
    if getattr(args, "out", None) is not None:
        write_json(args.out, res.to_dict())
    # --plot/--animate as on ``solve`` (for several robots the GIF shows the plan in time, not the SCP iterates)
    if plot_path or gif_path:
        import sys

        from scp_planner.viz import team_plots as plot_multi

        if plot_path:
            with writing("--plot", plot_path):
                written = plot_multi.save_plot(res, plot_path)
            print(f"wrote {', '.join(written)}", file=sys.stderr)
        if gif_path:
            with writing("--animate", gif_path):
                plot_multi.animate(mp, res.trajectories, gif_path)
            print(f"wrote {gif_path}", file=sys.stderr)
    return res.exit_code


def register(subparsers: Any) -> None:
    """Add ``solve-multi`` and let ``solve`` accept multi-robot files."""
    p = subparsers.add_parser("solve-multi", hidden=True,  # solve does the same; the old name still works
                              description="plan several robots together (problem JSON with \"robots\"; default "
                                          "scenario swap3); scp-planner solve does the same -- this name stays "
                                          "for one release")
    p.add_argument("problem", nargs="?", help="multi-robot problem JSON (otherwise --scenario)")
    p.add_argument("--scenario", default=None, help=f"multi-robot scenario ({', '.join(MULTI_SCENARIOS)}; default swap3)")
    p.add_argument("--beta", type=float_arg("--beta"), default=None, help="smoothness weight beta (every robot)")
    p.add_argument("--steps", type=int_arg("--steps"), default=None, help="number of steps T (every robot)")
    p.add_argument("--v-max", dest="v_max", type=float_arg("--v-max"), default=None,
                   help="speed limit per step (every robot)")
    p.add_argument("--separation", type=float_arg("--separation"), default=None, help="minimum pairwise distance (m)")
    p.add_argument("--method", type=str.lower, choices=("scp", "slsqp", "independent"), default="scp",
                   help="scp / slsqp (joint), or independent (each robot alone, then checked together)")
    p.add_argument("--solver", default=None, help="CVXPY solver for the SCP subproblem (default CLARABEL; OSQP poses the speed cone as a polygon)")
    p.add_argument("--max-iterations", dest="max_iterations", type=int_arg("--max-iterations"), default=None,
                   help="cap on SCP rounds (default 100); with --method slsqp, SLSQP iterations")
    p.add_argument("--guess", default=None, help="sine (alternating sign), straight, independent, or a JSON file (R, T+1, 2)")
    p.add_argument("--no-fallback", dest="no_fallback", action="store_true",
                   help="do not restart from the independent plan / straight lines / random starts when the named "
                        "guess ends uncertified")
    p.add_argument("--out", default=None, help="write the result JSON here")
    p.add_argument("--plot", default=None, metavar="OUT.png", help="write a figure (PNG/SVG/PDF by extension; none: both .png and .svg)")
    p.add_argument("--animate", default=None, metavar="OUT.gif", help="write an animation of the plan (GIF)")
    p.add_argument("--gif", dest="animate", default=None, help=argparse.SUPPRESS)  # the old spelling
    p.add_argument("--verbose", action="store_true", help="print the per-iteration table")
    p.set_defaults(func=lambda a: run(a))
    solve = subparsers.choices.get("solve")
    if solve is not None:
        _teams_on_solve(solve)


def _teams_on_solve(solve: Any) -> None:
    """Let ``solve`` take a team: its extra options, and a dispatch to :func:`run` for a multi-robot problem."""
    original = solve.get_default("func")
    # what solve-multi has, solve has too (solve-multi is the old name of solve for a team)
    method = next(a for a in solve._actions if "--method" in a.option_strings)
    method.choices = (*method.choices, "independent")
    method.help = "local method (default scp); for several robots also independent (each robot alone, then checked)"
    solve.add_argument("--separation", type=float_arg("--separation"), default=None,
                       help="several robots: minimum pairwise distance (m)")

    def solve_dispatch(args: argparse.Namespace) -> int:
        scen = getattr(args, "scenario", None)
        team_scenario = scen in MULTI_SCENARIOS and not getattr(args, "problem", None)
        mp = multi_scenario(scen) if team_scenario else _load_multi_if_any(getattr(args, "problem", None))
        if mp is None:
            if args.method == "independent":
                raise ValueError("--method: independent needs several robots (a problem file with \"robots\", or "
                                 f"--scenario {' / '.join(MULTI_SCENARIOS)})")
            if args.separation is not None:
                raise ValueError("--separation: only applies to several robots")
            return original(args)
        if scen and not team_scenario:
            raise ValueError("problem: give either a problem file or --scenario, not both")
        if getattr(args, "preset", None):
            raise ValueError("--preset: only applies to a single-robot --scenario" if team_scenario
                             else "--preset: only applies to --scenario")
        # options of the single-robot solver that the multi-robot one does not have: an error, not ignored
        for flag, dest, unset in (("--global", "global_search", False), ("--max-classes", "max_classes", None),
                                  ("--workers", "workers", 1), ("--first-order", "first_order", False),
                                  ("--memory-limit", "memory_limit", None)):
            if getattr(args, dest, unset) != unset:
                raise ValueError(f"{flag}: not available for a multi-robot problem (see scp-planner solve-multi --help)")
        changes = {k: getattr(args, k) for k in ("beta", "steps", "v_max", "separation") if getattr(args, k, None) is not None}
        return run(args, _with(mp, changes))

    solve.set_defaults(func=solve_dispatch)
