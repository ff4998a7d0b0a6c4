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
import re
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from scp_planner.geometry.guesses import GUESSES
from scp_planner.model.problem import DuplicateKeyError, Problem, loads_strict
from scp_planner.model.scenarios import DEFAULT_PRESET, PRESETS, SCENARIOS, scenario


class CLIError(Exception):
    """Bad input on the command line (exit 2)."""


class Commands(argparse._SubParsersAction):
    """The sub-command list: every sub-command gets its one-line ``help`` as its ``--help`` description, and a
    name registered with ``hidden=True`` (an old spelling kept for scripts) works but is not listed."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.hidden: set[str] = set()

    def add_parser(self, name: str, *, hidden: bool = False, **kwargs: Any) -> argparse.ArgumentParser:
        kwargs.setdefault("description", kwargs.get("help"))
        if hidden:
            kwargs.pop("help", None)  # argparse lists only the sub-commands that have a help line
        parser = super().add_parser(name, **kwargs)
        if hidden:
            self.hidden.add(name)
        self.metavar = "{" + ",".join(n for n in self.choices if n not in self.hidden) + "}"
        return parser



class Parser(argparse.ArgumentParser):
    """The parser of ``scp-planner`` and its sub-commands: no abbreviated flags (``--glob`` is not ``--global``);
    errors are one ``<field>: ...`` line, with a "did you mean" for a mistyped flag, sub-command or choice."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)
        self.register("action", "parsers", Commands)

    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        raise CLIError(field_first(message, self))

    def parse_args(self, args: Sequence[str] | None = None, namespace: Any = None) -> argparse.Namespace:  # type: ignore[override]
        """As argparse, but an unknown flag is reported by the sub-command it was given to (so its
        suggestion comes from that sub-command's flags)."""
        ns, extra = self.parse_known_args(args, namespace)
        if extra:
            (command_parser(self, ns) or self).error(f"unrecognized arguments: {' '.join(extra)}")
        return ns

    def visible_options(self) -> list[str]:
        """The long flags ``--help`` shows (hidden aliases are not suggested)."""
        return [o for a in self._actions if a.help != argparse.SUPPRESS for o in a.option_strings if o.startswith("--")]


def command_parser(parser: argparse.ArgumentParser, ns: argparse.Namespace) -> argparse.ArgumentParser | None:
    """The sub-command parser ``ns`` was parsed by (``None`` without a sub-command)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices.get(getattr(ns, action.dest, None) or "")
    return None


def did_you_mean(word: str, options: Sequence[str]) -> str:
    """`` (did you mean X?)`` for the closest of ``options`` to ``word``, or ``''``."""
    import difflib

    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    if not close and word.startswith("--"):  # a prefix: --glob -> --global
        close = [o for o in options if o.startswith(word)][:1]
    return f" (did you mean {close[0]}?)" if close else ""


def field_first(message: str, parser: argparse.ArgumentParser | None = None) -> str:
    """Rewrite argparse's wording into ``<field>: <what is wrong>``, suggesting the closest flag, sub-command
    or choice of ``parser`` for a mistyped one."""
    message = " ".join(str(message).split())
    if message.startswith("argument "):
        field, _, rest = message[len("argument "):].partition(": ")
        field = field.split("/")[-1]  # "-h/--help" -> "--help"
        if field.startswith("{"):  # the sub-command list is named by its metavar {solve,problem,...}
            field = "command"
        if rest.startswith(field + ": "):  # our own type functions already name the field
            return rest
        m = re.fullmatch(r"invalid choice: '?(.*?)'? \(choose from (.*)\)", rest)
        if m:
            hidden = next((a.hidden for a in (parser._actions if parser else ()) if isinstance(a, Commands)), set())
            choices = [c.strip(" '") for c in m.group(2).split(",")]
            choices = [c for c in choices if c not in hidden]
            return (f"{field}: invalid choice {m.group(1)!r}{did_you_mean(m.group(1), choices)} "
                    f"(choose from {', '.join(choices)})")
        return f"{field}: {rest}"
    if message.startswith("unrecognized arguments: "):
        extra = message[len("unrecognized arguments: "):]
        first = extra.split()[0]
        options = parser.visible_options() if isinstance(parser, Parser) else []
        hint = did_you_mean(first.split("=")[0], options) if first.startswith("-") else ""
        return f"{first}: unrecognized argument{hint} (all: {extra})"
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


def add_solver_arguments(p: argparse.ArgumentParser, *, method_flag: bool = True) -> None:
    """The options of the local solver (read back by :func:`solver_options_from_args`); ``method_flag``: the
    sub-command has ``--method`` (its help may refer to it)."""
    p.add_argument("--solver", default=None, help="CVXPY solver for SCP subproblems (default CLARABEL; OSQP = QP form)")
    p.add_argument("--max-iterations", dest="max_iterations", type=int_arg("--max-iterations"), default=None,
                   help="cap on SCP rounds (default 100); with --method slsqp, SLSQP iterations (default 500)"
                   if method_flag else "cap on SCP rounds (default 100)")
    p.add_argument("--guess", default=None, help="initial guess: sine (paper, default), straight, shortest (the shortest collision-free path), or a JSON file of [[x,y],...]")
    p.add_argument("--first-order", dest="first_order", action="store_true",
                   help="SCP rounds without the keep-out curvature term (plain SCP; default: SQP rounds)")
    p.add_argument("--no-fallback", dest="no_fallback", action="store_true",
                   help="do not restart (shortest collision-free path, straight line, sampled relaxation, "
                        "random starts) when the named guess ends uncertified")


#: the command-line flag of each field a flag sets: on the command line an error names the flag, whether argparse
#: or the library's own validation catches the value (``--steps 2.5`` and ``--steps 0`` both say ``--steps: ...``)
FLAG_OF = {"beta": "--beta", "steps": "--steps", "v_max": "--v-max", "separation": "--separation",
           "scenario": "--scenario", "preset": "--preset", "solver": "--solver", "guess": "--guess",
           "max_iterations": "--max-iterations", "maxiter": "--max-iterations"}

#: the ``args`` attribute that holds each of those flags
DEST_OF = {"maxiter": "max_iterations"}


def named_by_flag(message: str, fields: Sequence[str]) -> str:
    """``message`` (``<field>: ...``) with its field spelled as its flag when the field is one of ``fields``."""
    field, sep, rest = message.partition(":")
    return f"{FLAG_OF[field]}:{rest}" if sep and field in fields and field in FLAG_OF else message


#: the fields only a solver flag sets (a problem field may also come from the file: it is renamed where the flag
#: is applied, see :func:`problem_from_args`)
SOLVER_FIELDS = ("solver", "guess", "max_iterations", "maxiter")


def given_flags(args: argparse.Namespace | None, fields: Sequence[str] = SOLVER_FIELDS) -> list[str]:
    """The ``fields`` (of :data:`FLAG_OF`) that were set by a flag in ``args`` (not left at their default)."""
    if args is None:
        return []
    values = {f: getattr(args, DEST_OF.get(f, f), None) for f in fields}
    return [f for f, v in values.items() if v is not None and v is not False and v != ""]


def problem_from_args(args: argparse.Namespace) -> Problem:
    """Build the problem from a JSON file or a scenario, then apply overrides (an error in an override names
    its flag; one in the file names the file's field)."""
    path = getattr(args, "problem", None)
    if path and args.scenario:
        raise ValueError("problem: give either a problem file or --scenario, not both")
    if path:
        if args.preset:
            raise ValueError("--preset: only applies to --scenario")
        pb = Problem.load(path)
    else:
        try:
            pb = scenario(args.scenario or "baseline", args.preset or DEFAULT_PRESET)
        except ValueError as exc:
            raise ValueError(named_by_flag(str(exc), given_flags(args, ("scenario", "preset")))) from None
    changes: dict[str, Any] = {}
    for key in ("beta", "steps", "v_max"):
        v = getattr(args, key, None)
        if v is not None:
            changes[key] = v
    if not changes:
        return pb
    try:
        return pb.with_(**changes)
    except ValueError as exc:
        raise ValueError(named_by_flag(str(exc), list(changes))) from None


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
