"""``scp-planner solve ... --plot out.png --animate out.gif``.

Adds the two options to the existing ``solve`` sub-command and, through
:mod:`scp_planner.cli.hooks`, an after-solve hook that writes the files:

* ``--plot``: the trajectory to scale (obstacles, margin ring, checked points,
  start/goal) next to the convergence history; any format matplotlib writes
  (``.png``, ``.svg``, ``.pdf``).  The title says what was solved (method, local
  or global search, status) and, after ``--global``, the certified lower bound and gap.
* ``--animate``: a GIF of the SCP iterates, one frame per SCP round, with the
  round's trust box and its active linearized keep-out rows (``--method scp`` only).

With either option an SCP solve runs with ``store_iterates=True`` (an options
hook; the plot then shows the KKT stationarity of every iterate).
"""

from __future__ import annotations

import argparse
from typing import Any

from scp_planner.cli.args import check_output_path, solver_options_from_args, writing
from scp_planner.cli.hooks import add_options_hook, add_solve_hook

_PLOT_FORMATS = (".png", ".svg", ".pdf")


def write_plot(result: Any, path: str) -> str:
    """Trajectory (left) and convergence history (right) of ``result`` into ``path``."""
    import matplotlib.pyplot as plt

    from scp_planner.viz.plotting import plot_convergence, plot_result, result_title

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 5.4), gridspec_kw={"width_ratios": [1.05, 1]})
    try:
        length = result.metrics.get("path_length")
        detail = f", path {length:.4f} m" if length is not None and result.status.value != "infeasible" else ""
        plot_result(result, a1, title=result_title(result, detail=detail))
        a1.title.set_fontsize(10)
        if result.history:
            plot_convergence(result, a2)
        else:
            a2.set_axis_off()
            a2.text(0.5, 0.5, "no iteration history", ha="center", va="center", transform=a2.transAxes)
        fig.tight_layout()
        fig.savefig(path, dpi=130, bbox_inches="tight")
    finally:
        plt.close(fig)
    return path


def solve_hook(args: argparse.Namespace, result: Any) -> None:
    """After-solve hook: write ``--plot`` and ``--animate`` files."""
    import sys

    if getattr(args, "plot", None):
        with writing("--plot", args.plot):
            write_plot(result, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    if getattr(args, "animate", None) and not result.history:
        print(f"warning: --animate: no SCP iterations to show ({result.status.value}: {result.message}); "
              f"{args.animate} not written", file=sys.stderr)
    elif getattr(args, "animate", None):
        from scp_planner.geometry.guesses import initial_guess
        from scp_planner.viz.animation import animate_scp

        opts = solver_options_from_args(args, "scp", result.problem)  # the guess the animation starts from
        with writing("--animate", args.animate):
            n = animate_scp(result, args.animate, initial=initial_guess(result.problem, opts.get("guess", "sine")))
        print(f"wrote {args.animate} ({n} frames, one per SCP iteration)", file=sys.stderr)


def iterate_options(args: argparse.Namespace, method: str) -> dict:
    """Options hook: with ``--plot`` or ``--animate`` an SCP solve keeps its iterates
    (they give the KKT residual per iteration in the plot, and the GIF's frames)."""
    if getattr(args, "animate", None) and method != "scp":  # one robot: the GIF shows SCP iterates
        raise ValueError("--animate: needs --method scp (SLSQP does not expose its iterates)")
    if (getattr(args, "plot", None) or getattr(args, "animate", None)) and method == "scp":
        return {"store_iterates": True}
    return {}


def register(subparsers: Any) -> None:
    """Add ``--plot`` and ``--animate`` to ``solve`` and register the hooks."""
    p = subparsers.choices["solve"]
    p.add_argument("--plot", default=None, metavar="OUT.png",
                   help="write the trajectory and convergence plot (png/svg/pdf)")
    p.add_argument("--animate", default=None, metavar="OUT.gif",
                   help="write a GIF of the SCP iterates, one frame per iteration (--method scp)")
    solve_func = p.get_default("func")

    def solve_with_plots(args: argparse.Namespace) -> int:
        # the output paths are checked before the multi-robot dispatch and the solve: a bad path costs no solve
        if args.plot is not None:
            check_output_path("--plot", args.plot, _PLOT_FORMATS)
        if args.animate is not None:
            check_output_path("--animate", args.animate, (".gif",))
        return solve_func(args)

    p.set_defaults(func=solve_with_plots)
    add_options_hook(iterate_options)
    add_solve_hook(solve_hook)
