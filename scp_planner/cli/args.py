"""Argument helpers shared by every ``scp-planner`` sub-command.

This module sits below :mod:`scp_planner.cli.main` and the sub-command modules:
they all import from here, and it imports none of them (no import circle).
Every error is a ``ValueError`` or :class:`CLIError` whose message starts with
the flag it is about; ``main`` prints it on one line and exits 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from scp_planner.geometry.guesses import GUESSES
from scp_planner.model.problem import DuplicateKeyError, Problem, loads_strict
from scp_planner.model.scenarios import DEFAULT_PRESET, PRESETS, SCENARIOS, scenario


class CLIError(Exception):
    """Bad input on the command line (exit 2)."""


class Parser(argparse.ArgumentParser):
    """The parser of ``scp-planner`` and its sub-commands: errors are one ``<field>: ...`` line."""

    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        raise CLIError(field_first(message))


def field_first(message: str) -> str:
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


# ---------------------------------------------------------------- flag values
def int_arg(name: str) -> Callable[[str], int]:
    """An argparse ``type`` for the integer flag ``name`` (the error names the flag)."""
    def parse(s: str) -> int:
        try:
            return int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer, got {s[:40]!r}") from None

    return parse


def float_arg(name: str) -> Callable[[str], float]:
    """An argparse ``type`` for the finite float flag ``name`` (the error names the flag)."""
    def parse(s: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number, got {s[:40]!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name}: must be a finite number, got {s[:40]!r}")
        return v

    return parse


_BYTE_UNITS = {"": 1.0, "K": 1e3, "M": 1e6, "G": 1e9, "T": 1e12}


def bytes_arg(name: str) -> Callable[[str], float]:
    """An argparse ``type`` for a positive byte count such as ``8e9``, ``8G`` or ``512M`` (the error names the flag)."""
    def parse(s: str) -> float:
        t = s.strip().upper().removesuffix("B")
        unit = t[-1:] if t[-1:] in _BYTE_UNITS and t[-1:] else ""
        try:
            v = float(t[: len(t) - len(unit)]) * _BYTE_UNITS[unit]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number of bytes such as 8e9 or 8G, got {s[:40]!r}") from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"{name}: must be a positive number of bytes, got {s[:40]!r}")
        return v

    return parse


def max_classes_flag(value: int | None) -> int | None:
    """``--max-classes`` checked by the search's own rule, the error naming the flag."""
    from scp_planner.search.global_search import check_max_classes

    try:
        return check_max_classes(value)
    except ValueError as exc:
        raise ValueError(str(exc).replace("max_classes:", "--max-classes:", 1)) from None


# ---------------------------------------------------------------- input files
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


# ---------------------------------------------------------------- output files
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


def write_json(path: str, obj: Any) -> None:
    """Write ``obj`` as indented JSON to the ``--out`` file ``path``."""
    try:
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(obj, fh, indent=2)
    except OSError as exc:
        raise ValueError(f"--out: cannot write {path!r} ({exc.strerror})") from None


# ---------------------------------------------------------------- problem and solver options
def add_problem_arguments(p: argparse.ArgumentParser, *, positional: bool = True) -> None:
    """The options that define a problem (shared by every sub-command)."""
    if positional:
        p.add_argument("problem", nargs="?", help="problem JSON file (otherwise --scenario; neither: the baseline scenario)")
    p.add_argument("--scenario", default=None, help=f"named scenario ({', '.join(SCENARIOS)})")
    p.add_argument("--preset", default=None, help=f"formulation preset ({', '.join(PRESETS)}; default {DEFAULT_PRESET})")
    p.add_argument("--beta", type=float_arg("--beta"), default=None, help="smoothness weight beta")
    p.add_argument("--steps", type=int_arg("--steps"), default=None, help="number of steps T")
    p.add_argument("--v-max", dest="v_max", type=float_arg("--v-max"), default=None, help="speed limit per step")


def add_solver_arguments(p: argparse.ArgumentParser) -> None:
    """The options of the local solver (read back by :func:`solver_options_from_args`)."""
    p.add_argument("--solver", default=None, help="CVXPY solver for SCP subproblems (default CLARABEL; OSQP = QP form)")
    p.add_argument("--max-iterations", dest="max_iterations", type=int_arg("--max-iterations"), default=None,
                   help="cap on SCP rounds (default 100); with --method slsqp, SLSQP iterations (default 500)")
    p.add_argument("--guess", default=None, help="initial guess: sine (paper, default), straight, shortest (the shortest collision-free path), or a JSON file of [[x,y],...]")
    p.add_argument("--first-order", dest="first_order", action="store_true",
                   help="SCP rounds without the keep-out curvature term (plain SCP; default: SQP rounds)")
    p.add_argument("--no-fallback", dest="no_fallback", action="store_true",
                   help="do not restart (shortest collision-free path, straight line, sampled relaxation, "
                        "random starts) when the named guess ends uncertified")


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


def solver_options_from_args(args: argparse.Namespace, method: str, problem: Problem | None, *,
                             guesses: Sequence[str] = GUESSES, guess_what: str = "a JSON trajectory [[x, y], ...]") -> dict:
    """The keyword options of ``solve(..., method=method)`` given by the solver flags (one robot, or a team with
    its own guesses); a flag that does not apply to ``method`` is an error, not ignored."""
    opts: dict[str, Any] = {}
    for flag, dest in (("--solver", "solver"), ("--guess", "guess")):
        if getattr(args, dest, None) == "":
            raise ValueError(f"{flag}: empty (leave the flag out for the default)")
    if getattr(args, "max_iterations", None) is not None:
        if method == "independent":
            raise ValueError("--max-iterations: not used by --method independent")
        opts["max_iterations" if method == "scp" else "maxiter"] = args.max_iterations
    for flag, dest, key, value in (("--solver", "solver", "solver", None), ("--first-order", "first_order", "second_order", False),
                                   ("--no-fallback", "no_fallback", "fallback", False)):
        if getattr(args, dest, None):
            if method != "scp":
                raise ValueError(f"{flag}: only applies to --method scp")
            opts[key] = args.solver if value is None else value
    g = getattr(args, "guess", None)
    if g:
        opts["guess"] = guess_from_arg(g, "--guess", guesses, guess_what)
    return opts
