"""``scp-planner solve ... --plot out.png --animate out.gif``.

Adds the two options to the existing ``solve`` sub-command and a hook in
``cli._SOLVE_HOOKS`` that writes the files after the solve:

* ``--plot``: the trajectory to scale (obstacles, margin ring, checked points,
  start/goal) next to the convergence history; any format matplotlib writes
  (``.png``, ``.svg``, ``.pdf``).
* ``--animate``: a GIF of the SCP iterates, one frame per SCP round, with the
  keep-out constraints linearized at each iterate (``--method scp`` only).

With either option an SCP solve runs with ``store_iterates=True`` (the plot then
shows the KKT stationarity of every iterate).
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from typing import Any

from scp_planner.cli.args import check_output_path, writing

_PLOT_FORMATS = (".png", ".svg", ".pdf")


def write_plot(result: Any, path: str) -> str:
    """Trajectory (left) and convergence history (right) of ``result`` into ``path``."""
    import matplotlib.pyplot as plt

    from scp_planner.viz.plotting import plot_convergence, plot_result

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(12, 5.4), gridspec_kw={"width_ratios": [1.05, 1]})
    try:
        plot_result(result, a1, title=f"{result.method}: {result.status.value}   "
                                      f"path {result.metrics['path_length']:.4f} m")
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
    """``cli._SOLVE_HOOKS`` entry: write ``--plot`` and ``--animate`` files."""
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

        opts = _CLI.solver_options_from_args(args, "scp", result.problem) if _CLI else {}
        with writing("--animate", args.animate):
            n = animate_scp(result, args.animate, initial=initial_guess(result.problem, opts.get("guess", "sine")))
        print(f"wrote {args.animate} ({n} frames, one per SCP iteration)", file=sys.stderr)


_CLI: Any = None


@contextlib.contextmanager
def _with_iterates(cli: Any) -> Iterator[None]:
    """Make ``cli.cmd_solve`` pass ``store_iterates=True`` (cli.py has no option hook)."""
    orig = cli.solver_options_from_args

    def patched(args: argparse.Namespace, method: str, problem: Any) -> dict:
        opts = orig(args, method, problem)
        if method == "scp":
            opts["store_iterates"] = True
        return opts

    cli.solver_options_from_args = patched
    try:
        yield
    finally:
        cli.solver_options_from_args = orig


def register(subparsers: Any, cli: Any) -> None:
    """Add ``--plot`` and ``--animate`` to ``solve`` and register the hook."""
    global _CLI
    _CLI = cli
    p = subparsers.choices["solve"]
    p.add_argument("--plot", default=None, metavar="OUT.png",
                   help="write the trajectory and convergence plot (png/svg/pdf)")
    p.add_argument("--animate", default=None, metavar="OUT.gif",
                   help="write a GIF of the SCP iterates, one frame per iteration (--method scp)")
    solve_func = p.get_default("func")

    def solve_with_plots(args: argparse.Namespace) -> int:
        if args.plot is not None:
            check_output_path("--plot", args.plot, _PLOT_FORMATS)
        if args.animate is not None:
            check_output_path("--animate", args.animate, (".gif",))
            if args.method != "scp":
                raise ValueError("--animate: needs --method scp (SLSQP does not expose its iterates)")
        if (args.plot or args.animate) and args.method == "scp":
            with _with_iterates(cli):  # iterates give the KKT residual per iteration in the plot
                return solve_func(args)
        return solve_func(args)

    p.set_defaults(func=solve_with_plots)
    if solve_hook not in cli._SOLVE_HOOKS:
        cli._SOLVE_HOOKS.append(solve_hook)
