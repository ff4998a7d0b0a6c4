"""Command line: ``scp-planner``.

Exit codes: 0 converged, 1 a result that is not converged (infeasible,
iteration limit, failure), 2 bad input (one line ``error: ...``).

Further sub-commands live in :mod:`scp_planner.commands`: every module there
with a ``register(subparsers)`` function is picked up automatically.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
from collections.abc import Iterator, Sequence
from typing import Any

from scp_planner.geometry.guesses import GUESSES
from scp_planner.model.problem import DuplicateKeyError, Problem, loads_strict
from scp_planner.model.scenarios import DEFAULT_PRESET, PRESETS, SCENARIOS, scenario


class CLIError(Exception):
    """Bad input on the command line (exit 2)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        raise CLIError(_field_first(message))


def _field_first(message: str) -> str:
    """Rewrite argparse's wording into ``<field>: <what is wrong>``."""
    message = " ".join(str(message).split())
    if message.startswith("argument "):
        field, _, rest = message[len("argument "):].partition(": ")
        field = field.split("/")[-1]  # "-h/--help" -> "--help"
        if rest.startswith(field + ": "):  # our own type functions already name the field
            return rest
        return f"{field}: {rest}"
    if message.startswith("unrecognized arguments: "):
        extra = message[len("unrecognized arguments: "):]
        return f"{extra.split()[0]}: unrecognized argument (all: {extra})"
    if message.startswith("the following arguments are required: "):
        return f"{message.split(': ', 1)[1]}: required"
    return message


def add_problem_arguments(p: argparse.ArgumentParser, *, positional: bool = True) -> None:
    """The options that define a problem (shared by every sub-command)."""
    if positional:
        p.add_argument("problem", nargs="?", help="problem JSON file (otherwise --scenario; neither: the baseline scenario)")
    p.add_argument("--scenario", default=None, help=f"named scenario ({', '.join(SCENARIOS)})")
    p.add_argument("--preset", default=None, help=f"formulation preset ({', '.join(PRESETS)}; default {DEFAULT_PRESET})")
    p.add_argument("--beta", type=_float_arg("--beta"), default=None, help="smoothness weight beta")
    p.add_argument("--steps", type=_int_arg("--steps"), default=None, help="number of steps T")
    p.add_argument("--v-max", dest="v_max", type=_float_arg("--v-max"), default=None, help="speed limit per step")


def add_solver_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--solver", default=None, help="CVXPY solver for SCP subproblems (default CLARABEL; OSQP = QP form)")
    p.add_argument("--max-iterations", dest="max_iterations", type=_int_arg("--max-iterations"), default=None,
                   help="cap on SCP rounds (default 100); with --method slsqp, SLSQP iterations (default 500)")
    p.add_argument("--guess", default=None, help="initial guess: sine (paper, default), straight, shortest (the shortest collision-free path), or a JSON file of [[x,y],...]")
    p.add_argument("--first-order", dest="first_order", action="store_true",
                   help="SCP rounds without the keep-out curvature term (plain SCP; default: SQP rounds)")
    p.add_argument("--no-fallback", dest="no_fallback", action="store_true",
                   help="do not restart (shortest collision-free path, straight line, sampled relaxation, "
                        "random starts) when the named guess ends uncertified")


def _int_arg(name: str):
    def parse(s: str) -> int:
        try:
            return int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer, got {s[:40]!r}") from None

    return parse


def _float_arg(name: str):
    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number, got {s[:40]!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name}: must be a finite number, got {s[:40]!r}")
        return v

    return parse


def read_json_file(path: str, field: str, what: str) -> Any:
    """The parsed JSON of ``path``, or a ``ValueError`` naming ``field`` (unreadable, not UTF-8, malformed,
    nested too deeply); ``what`` says what the file should hold."""
    try:
        with open(path, encoding="utf-8-sig") as fh:
            return loads_strict(fh.read())
    except OSError as exc:
        raise ValueError(f"{field}: cannot read {path!r} ({exc.strerror or exc})") from None
    except DuplicateKeyError as exc:
        raise ValueError(f"{field}: {path!r}: {exc}") from None
    except RecursionError:
        raise ValueError(f"{field}: {path!r} is not {what} (JSON nested too deeply)") from None
    except ValueError as exc:  # malformed JSON, not UTF-8, too many digits
        raise ValueError(f"{field}: {path!r} is not {what} ({' '.join(str(exc).split())[:100]})") from None


def guess_from_arg(value: str, field: str, names: Sequence[str], what: str) -> Any:
    """A ``--guess`` value: one of ``names``, or the JSON file it names."""
    if value in names:
        return value
    if not os.path.exists(value):
        raise ValueError(f"{field}: {value!r} is neither a guess name ({', '.join(names)}) nor a file")
    return read_json_file(value, field, what)


def check_output_path(flag: str, path: str, exts: Sequence[str], *, allow_stem: bool = False) -> None:
    """Before solving: ``path`` must end in one of ``exts`` (or have no extension when ``allow_stem``) and
    be a writable file name (:func:`check_out_file`) -- a plot that cannot be written must not cost a solve first."""
    if not str(path).strip():
        raise ValueError(f"{flag}: empty (leave the flag out to write nothing)")
    ext = os.path.splitext(path)[1].lower()
    if ext not in exts and not (allow_stem and ext == ""):
        raise ValueError(f"{flag}: file name must end in {' or '.join(exts)}, got {path!r}")
    check_out_file(flag, path)


def check_out_file(flag: str, path: str | None) -> None:
    """Before the work: an output file given as ``path`` (``None``: the flag was left out) must be a
    non-empty name whose directory exists and is writable, and not an existing directory -- a result that
    cannot be written must not cost a solve first."""
    if path is None:
        return
    if not str(path).strip():
        raise ValueError(f"{flag}: empty (leave the flag out to write nothing)")
    if os.path.isdir(path) or path.endswith(("/", os.sep)):
        raise ValueError(f"{flag}: {path!r} is a directory (give a file name)")
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        raise ValueError(f"{flag}: directory {d!r} does not exist")
    if not os.access(d, os.W_OK):
        raise ValueError(f"{flag}: directory {d!r} is not writable")


def check_out_dir(flag: str, path: str) -> None:
    """Before the work: create the output directory ``path`` (or check the existing one is writable)."""
    if not str(path).strip():
        raise ValueError(f"{flag}: empty")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{flag}: cannot create {path!r} ({exc.strerror or exc})") from None
    if not os.access(path, os.W_OK):
        raise ValueError(f"{flag}: directory {path!r} is not writable")


@contextlib.contextmanager
def writing(flag: str, path: str) -> Iterator[None]:
    """Turn an ``OSError`` while writing ``path`` into a ``ValueError`` naming ``flag``."""
    try:
        yield
    except OSError as exc:
        raise ValueError(f"{flag}: cannot write {path!r} ({exc.strerror or exc})") from None


def problem_from_args(args: argparse.Namespace) -> Problem:
    """Build the problem from a JSON file or a scenario, then apply overrides."""
    path = getattr(args, "problem", None)
    if path and args.scenario:
        raise ValueError("problem: give either a problem file or --scenario, not both")
    if path:
        if args.preset:
            raise ValueError("--preset: only applies to --scenario")
        pb = Problem.load(path)
    else:
        pb = scenario(args.scenario or "baseline", args.preset or DEFAULT_PRESET)
    changes: dict[str, Any] = {}
    for key in ("beta", "steps", "v_max"):
        v = getattr(args, key, None)
        if v is not None:
            changes[key] = v
    return pb.with_(**changes) if changes else pb


def solver_options_from_args(args: argparse.Namespace, method: str, problem: Problem) -> dict:
    opts: dict[str, Any] = {}
    if getattr(args, "max_iterations", None) is not None:
        opts["max_iterations" if method == "scp" else "maxiter"] = args.max_iterations
    for flag, dest in (("--solver", "solver"), ("--guess", "guess")):
        if getattr(args, dest, None) == "":
            raise ValueError(f"{flag}: empty (leave the flag out for the default)")
    if getattr(args, "solver", None):
        if method != "scp":
            raise ValueError("--solver: only applies to --method scp")
        opts["solver"] = args.solver
    if getattr(args, "first_order", False):
        if method != "scp":
            raise ValueError("--first-order: only applies to --method scp")
        opts["second_order"] = False
    if getattr(args, "no_fallback", False):
        if method != "scp":
            raise ValueError("--no-fallback: only applies to --method scp")
        opts["fallback"] = False
    g = getattr(args, "guess", None)
    if g:
        opts["guess"] = guess_from_arg(g, "--guess", GUESSES, "a JSON trajectory [[x, y], ...]")
    return opts


# ---------------------------------------------------------------- sub-commands
def max_classes_flag(value):
    """``--max-classes`` checked by the search's own rule, the error naming the flag."""
    from scp_planner.search.global_search import check_max_classes

    try:
        return check_max_classes(value)
    except ValueError as exc:
        raise ValueError(str(exc).replace("max_classes:", "--max-classes:", 1)) from None


def cmd_solve(args: argparse.Namespace) -> int:
    from scp_planner.api import solve
    from scp_planner.scp.loop import format_history

    pb = problem_from_args(args)
    method = args.method
    opts = solver_options_from_args(args, method, pb)
    check_out_file("--out", args.out)
    if getattr(args, "global_search", False):  # homotopy-class global search (issue 5)
        opts.update(global_search=True, max_classes=max_classes_flag(args.max_classes), workers=args.workers)
    elif args.max_classes is not None or args.workers != 1:
        raise ValueError("--max-classes/--workers: only apply with --global")
    res = solve(pb, method=method, **opts)
    if args.verbose and res.history and method == "scp":
        print(format_history(res.history))
    print(res.summary())
    if args.out is not None:
        _write_json(args.out, res.to_dict())
    for hook in _SOLVE_HOOKS:
        hook(args, res)
    return res.exit_code


def cmd_problem(args: argparse.Namespace) -> int:
    print(problem_from_args(args).to_json(indent=2))
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    print("scenarios:")
    for k, v in SCENARIOS.items():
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
    print(f"{'':<28}{'scp':>22}{'slsqp':>22}")
    for name, f in rows:
        print(f"{name:<28}{f(r_scp):>22}{f(r_sl):>22}")
    diff = r_scp.objective - r_sl.objective
    denom = max(abs(r_sl.objective), 1e-300)
    rel = diff / denom if math.isfinite(diff) else float("nan")
    print(f"relative objective difference (scp - slsqp)/max(|slsqp|, 1e-300): {rel:.3e}")
    if args.out is not None:
        _write_json(args.out, {"scp": r_scp.to_dict(), "slsqp": r_sl.to_dict()})
    return max(r_scp.exit_code, r_sl.exit_code)


def _fmt(v: Any, spec: str) -> str:
    return "n/a" if v is None else format(v, spec)


def _write_json(path: str, obj: Any) -> None:
    try:
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(obj, fh, indent=2)
    except OSError as exc:
        raise ValueError(f"--out: cannot write {path!r} ({exc.strerror})") from None


#: functions ``hook(args, result)`` run after ``solve`` (plotting options register here)
_SOLVE_HOOKS: list = []


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="scp-planner", description="Trajectory optimization by sequential convex programming.")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser)
    p = sub.add_parser("solve", help="solve one problem and write the result JSON")
    add_problem_arguments(p)
    p.add_argument("--method", choices=("scp", "slsqp"), default="scp", help="local method (default scp)")
    add_solver_arguments(p)
    p.add_argument("--out", default=None, help="write the result JSON here")
    p.add_argument("--verbose", action="store_true", help="print the per-iteration table")
    p.add_argument("--global", dest="global_search", action="store_true",
                   help="global search over homotopy classes (certified lower bound and gap in the result)")
    p.add_argument("--max-classes", dest="max_classes", type=_int_arg("--max-classes"), default=None,
                   help="with --global: cap on tangent-graph classes (default min(16, 2 + 2 n_obstacles))")
    p.add_argument("--workers", type=_int_arg("--workers"), default=1, help="with --global: processes for the local solves")
    p.set_defaults(func=cmd_solve)
    p = sub.add_parser("problem", help="print a problem JSON")
    add_problem_arguments(p)
    p.set_defaults(func=cmd_problem)
    p = sub.add_parser("scenarios", help="list scenarios and presets")
    p.set_defaults(func=cmd_scenarios)
    p = sub.add_parser("compare", help="SCP and SLSQP side by side (--solver, --first-order and --no-fallback apply to "
                                          "SCP only; exit code: the worse of the two results)")
    add_problem_arguments(p)
    add_solver_arguments(p)
    p.add_argument("--out", default=None, help="write both results as one JSON here")
    p.set_defaults(func=cmd_compare)
    from scp_planner.cli import bench, min_speed, plot, reproduce, soak, sweep, team

    for module in (bench, min_speed, team, plot, reproduce, soak, sweep):
        module.register(sub, sys.modules[__name__])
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
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "command", None):
            raise CLIError("command: a sub-command is required (try scp-planner --help)")
        code = int(args.func(args))
    except (CLIError, ValueError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)  # exactly one line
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
