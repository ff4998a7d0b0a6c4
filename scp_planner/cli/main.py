"""Command line: ``scp-planner``.

Exit codes: 0 converged, 1 a result that is not converged (infeasible,
iteration limit, failure), 2 bad input (one line ``error: ...``).

This module holds the parser, the ``solve``, ``problem``, ``scenarios`` and
``compare`` commands and :func:`main`.  Every further sub-command is a module of
this package with a ``register(subparsers)`` function, listed in
:func:`build_parser`; those modules take their argument helpers from
:mod:`scp_planner.cli.args` and extend ``solve`` through
:mod:`scp_planner.cli.hooks`, never through this module.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

from scp_planner.cli.args import (
    CLIError,
    Parser,
    add_problem_arguments,
    add_solver_arguments,
    bytes_arg,
    check_out_file,
    given_flags,
    int_arg,
    max_classes_flag,
    named_by_flag,
    problem_from_args,
    solver_options_from_args,
    write_json,
)
from scp_planner.cli.hooks import extra_solve_options, run_solve_hooks
from scp_planner.model.scenarios import PRESETS, SCENARIOS


# ---------------------------------------------------------------- sub-commands
def cmd_solve(args: argparse.Namespace) -> int:
    from scp_planner.api import solve
    from scp_planner.scp.loop import format_history

    pb = problem_from_args(args)
    method = args.method
    opts = solver_options_from_args(args, method, pb)
    opts.update(extra_solve_options(args, method))  # what the options added by sub-command modules ask for
    check_out_file("--out", args.out)
    if getattr(args, "global_search", False):  # homotopy-class global search (issue 5)
        opts.update(global_search=True, max_classes=max_classes_flag(args.max_classes), workers=args.workers)
    elif args.max_classes is not None or args.workers != 1:
        raise ValueError("--max-classes/--workers: only apply with --global")
    if args.memory_limit is not None:
        opts["memory_limit"] = args.memory_limit
    if not args.quiet:
        announce_estimate(pb, method, sys.stderr, args.memory_limit)
    try:
        res = solve(pb, method=method, **opts)
    except ValueError as exc:
        raise ValueError(cli_memory_message(str(exc))) from None
    if args.verbose and res.history and method == "scp":
        print(format_history(res.history))
    print(res.summary())
    if args.out is not None:
        write_json(args.out, res.to_dict())
    run_solve_hooks(args, res)  # e.g. the class table of --global, the --plot files
    return res.exit_code


def cli_memory_message(message: str) -> str:
    """A memory refusal of :mod:`scp_planner.model.budget` in the command line's words (other messages as they are)."""
    if not message.startswith("memory_limit: "):
        return message
    return ("--memory-limit: " + message[len("memory_limit: "):]).replace(
        "pass memory_limit=<bytes>", "pass --memory-limit BYTES").replace("method='scp'", "--method scp")


def announce_estimate(problem: Any, method: str, stream: Any, memory_limit: float | None = None) -> None:
    """One stderr line with a rough time estimate when the solve looks long (large T); none for a solve the
    memory check will refuse."""
    from scp_planner.model.budget import estimate_seconds, slsqp_fits

    if method == "slsqp" and not slsqp_fits(problem, memory_limit):
        return
    secs = estimate_seconds(problem, method)
    if secs is not None and secs >= ESTIMATE_FROM_S:
        print(f"scp-planner: {problem.steps} steps, {problem.keepout_rows_bound} keep-out rows: a rough estimate "
              f"from the row counts is {_duration(secs)} ({method}); progress follows on stderr (--quiet: none)",
              file=stream, flush=True)


#: progress is shown once a run has taken this long (``--progress``: from the start)
PROGRESS_AFTER_S = 2.0
#: the time estimate is printed for solves estimated at least this long
ESTIMATE_FROM_S = 5.0


def _duration(secs: float) -> str:
    if secs < 90:
        return f"~{secs:.0f} s"
    if secs < 5400:
        return f"~{secs / 60:.0f} min"
    return f"~{secs / 3600:.1f} h"


def with_progress(func: Any) -> Any:
    """``solve``'s command with the SCP rounds (SLSQP iterations) reported on stderr once a run passes 2 s (unless ``--quiet``)."""

    def run(args: argparse.Namespace) -> int:
        if getattr(args, "quiet", False):
            return func(args)
        from scp_planner.progress import reporting

        with reporting(sys.stderr, delay=0.0 if getattr(args, "progress", False) else PROGRESS_AFTER_S):
            return func(args)

    return run


def cmd_problem(args: argparse.Namespace) -> int:
    print(compact_json(problem_from_args(args).to_dict()))
    return 0


def compact_json(obj: Any, width: int = 100, indent: int = 0) -> str:
    """``obj`` as indented JSON in which every value that fits on one line (a point, an obstacle) is one line."""
    one = json.dumps(obj, allow_nan=False)
    if (indent and len(one) + indent <= width) or not isinstance(obj, (dict, list)) or not obj:
        return one
    pad = " " * (indent + 2)
    if isinstance(obj, dict):
        items = [f"{pad}{json.dumps(k)}: {compact_json(v, width, indent + 2)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + "\n" + " " * indent + "}"
    items = [pad + compact_json(v, width, indent + 2) for v in obj]
    return "[\n" + ",\n".join(items) + "\n" + " " * indent + "]"


def cmd_scenarios(args: argparse.Namespace) -> int:
    from scp_planner.model.team import MULTI_SCENARIOS

    print("scenarios:")
    for k, v in SCENARIOS.items():
        print(f"  {k:<14} {v['description']}")
    print("team scenarios (several robots; scp-planner solve --scenario NAME):")
    for k, v in MULTI_SCENARIOS.items():
        print(f"  {k:<14} {v['description']}")
    print("presets:")
    for k, v in PRESETS.items():
        print(f"  {k:<14} {v['description']}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from scp_planner.api import solve

    pb = problem_from_args(args)
    opts = solver_options_from_args(args, "scp", pb)
    check_out_file("--out", args.out)
    r_scp = solve(pb, method="scp", **opts)
    r_sl = solve(pb, method="slsqp", **({"guess": opts["guess"]} if "guess" in opts else {}))
    rows = [
        ("status", lambda r: r.status.value),
        ("objective", lambda r: f"{r.objective:.10f}"),
        ("path_length", lambda r: f"{r.metrics['path_length']:.6f}"),
        ("peak_acceleration", lambda r: f"{r.metrics['peak_acceleration']:.6f}"),
        ("max_speed", lambda r: f"{r.metrics['max_speed']:.6f}"),
        ("min_clearance_checked", lambda r: _fmt(r.metrics["min_clearance_checked"], ".6f")),
        ("min_clearance_continuous", lambda r: _fmt(r.metrics["min_clearance_continuous"], ".6f")),
        ("kkt_stationarity", lambda r: f"{r.kkt.stationarity:.2e}"),
        ("kkt_primal", lambda r: f"{r.kkt.primal_feasibility:.2e}"),
        ("kkt_dual", lambda r: f"{r.kkt.dual_feasibility:.2e}"),
        ("kkt_complementarity", lambda r: f"{r.kkt.complementarity:.2e}"),
        ("kkt_stationarity_estimated", lambda r: f"{r.kkt_estimate.stationarity:.2e}"),
        ("iterations", lambda r: str(r.iterations)),
        ("solve_time_ms", lambda r: f"{r.solve_time * 1e3:.2f}"),
    ]
    def cell(r, name, f) -> str:  # a result without a solution has no numbers to show, only what happened
        return f(r) if r.has_iterate or name in ("status", "iterations", "solve_time_ms") else "-"

    print(f"{'':<28}{'scp':>22}{'slsqp':>22}")
    for name, f in rows:
        print(f"{name:<28}{cell(r_scp, name, f):>22}{cell(r_sl, name, f):>22}")
    diff = r_scp.objective - r_sl.objective if r_scp.has_iterate and r_sl.has_iterate else float("nan")
    denom = max(abs(r_sl.objective), 1e-300)
    rel = diff / denom if math.isfinite(diff) else float("nan")
    print(f"relative objective difference (scp - slsqp)/max(|slsqp|, 1e-300): {rel:.3e}")
    if args.out is not None:
        write_json(args.out, {"scp": r_scp.to_dict(), "slsqp": r_sl.to_dict()})
    return max(r_scp.exit_code, r_sl.exit_code)


def _fmt(v: Any, spec: str) -> str:
    return "n/a" if v is None else format(v, spec)


def package_version() -> str:
    """The installed distribution's version, else ``scp_planner.__version__`` (a source checkout)."""
    from importlib import metadata

    try:
        return metadata.version("scp_planner")
    except metadata.PackageNotFoundError:
        import scp_planner

        return str(getattr(scp_planner, "__version__", "unknown"))


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="scp-planner", description="Trajectory optimization by sequential convex programming.",
                    epilog="exit codes: 0 converged, 1 a result that is not converged, 2 bad input")
    parser.add_argument("--version", action="version", version=f"scp-planner {package_version()}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", parser_class=Parser)
    p = sub.add_parser("solve", help="solve one problem (one robot or a team) and print its summary (--out: the result JSON)")
    add_problem_arguments(p)
    p.add_argument("--method", type=str.lower, choices=("scp", "slsqp"), default="scp",
                   help="local method (default scp; any case)")
    add_solver_arguments(p)
    p.add_argument("--out", default=None, help="write the result JSON here")
    p.add_argument("--verbose", action="store_true", help="print the per-iteration table")
    shown = p.add_mutually_exclusive_group()
    shown.add_argument("--quiet", dest="quiet", action="store_true",
                       help="no time estimate and no progress on stderr (shown by default once a run passes 2 s: a "
                            "bar on a terminal, plain lines when piped)")
    shown.add_argument("--no-progress", dest="quiet", action="store_true", help=argparse.SUPPRESS)  # sweep's old spelling
    shown.add_argument("--progress", action="store_true", help="progress on stderr from the first round")
    p.add_argument("--memory-limit", dest="memory_limit", type=bytes_arg("--memory-limit"), default=None,
                   help="bytes the solve may use, e.g. 8e9 or 8G (default: half the available memory; larger "
                        "estimates are refused before solving)")
    p.add_argument("--global", dest="global_search", action="store_true",
                   help="global search over homotopy classes (certified lower bound and gap in the result)")
    p.add_argument("--max-classes", dest="max_classes", type=int_arg("--max-classes"), default=None,
                   help="with --global: cap on tangent-graph classes (default min(16, 2 + 2 n_obstacles))")
    p.add_argument("--workers", type=int_arg("--workers"), default=1, help="with --global: processes for the local solves")
    p.set_defaults(func=cmd_solve)
    p = sub.add_parser("problem", help="print a problem as JSON (edit it, then solve the file)")
    add_problem_arguments(p)
    p.set_defaults(func=cmd_problem)
    p = sub.add_parser("scenarios", help="list the named scenarios (one robot and teams) and presets")
    p.set_defaults(func=cmd_scenarios)
    p = sub.add_parser("compare", help="SCP and SLSQP side by side (--solver, --max-iterations, --first-order and "
                                          "--no-fallback apply to SCP only; exit code: the worse of the two results)")
    add_problem_arguments(p)
    add_solver_arguments(p, method_flag=False)
    p.add_argument("--out", default=None, help="write both results as one JSON here")
    p.set_defaults(func=cmd_compare)
    from scp_planner.cli import bench, min_speed, plot, reproduce, soak, sweep, team

    # the order is behaviour: team and plot wrap solve (plot's path checks run before the multi-robot dispatch),
    # and min-speed's class table prints before plot writes its files
    for module in (bench, min_speed, team, plot, reproduce, soak, sweep):
        module.register(sub)
    solve_parser = sub.choices["solve"]  # outermost: the progress covers the team dispatch and the plots too
    solve_parser.set_defaults(func=with_progress(solve_parser.get_default("func")))
    return parser


class _QuietPipe:
    """``sys.stdout`` for the CLI: once the reader has gone (output piped into ``head``), further output is
    dropped instead of raising ``BrokenPipeError``, so the command still finishes -- writes its ``--out`` files,
    returns its own exit code.  Any other write error (a full disk, ``> /dev/full``, an I/O error) is remembered
    in ``error`` and output is dropped the same way; :func:`main` then reports it on one line (exit 2, like an
    unwritable ``--out``).  A closed stdout (``>&-``: ``sys.stdout`` is ``None``) has no reader at all."""

    def __init__(self, stream: Any):
        self.stream = stream
        self.broken = stream is None
        self.error: OSError | None = None

    def write(self, data: str) -> int:
        if not self.broken:
            try:
                return self.stream.write(data)
            except BrokenPipeError:
                self._gone()
            except OSError as exc:
                self.error = self.error or exc
                self._gone()
        return len(data)

    def flush(self) -> None:
        if not self.broken:
            try:
                self.stream.flush()
            except BrokenPipeError:
                self._gone()
            except OSError as exc:
                self.error = self.error or exc
                self._gone()

    def _gone(self) -> None:
        self.broken = True
        try:  # point the descriptor at /dev/null: what is still buffered must not fail again at exit
            fd = os.open(os.devnull, os.O_WRONLY)
            os.dup2(fd, self.stream.fileno())
            os.close(fd)
        except (OSError, ValueError, AttributeError):  # no real descriptor (e.g. captured in tests)
            pass

    def __getattr__(self, name: str) -> Any:
        return getattr(self.stream, name)


def main(argv: Sequence[str] | None = None) -> int:
    stdout = _QuietPipe(sys.stdout)
    sys.stdout = stdout
    code = 2
    args = None
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            raise CLIError("command: a sub-command is required (try scp-planner --help)")
        code = int(args.func(args))
    except (CLIError, ValueError) as exc:
        message = named_by_flag(str(exc), given_flags(args))  # the library's "max_iterations:" is "--max-iterations:"
        print(f"error: {' '.join(message.split())}", file=sys.stderr)  # exactly one line
        code = 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        code = 130
    except SystemExit:  # argparse's --help / usage errors: as before, unless their output was lost
        stdout.flush()
        if stdout.error is None:
            raise
    finally:
        stdout.flush()  # a reader that has gone is noticed here, not in Python's flush at exit
        sys.stdout = stdout.stream
    if stdout.error is not None:  # the output itself was lost: say so (once), as for an unwritable --out
        err = stdout.error
        print(f"error: stdout: cannot write ({err.strerror or err})", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
