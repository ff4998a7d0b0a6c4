"""Extension points of ``scp-planner solve`` for the sub-command modules.

A sub-command module that adds options to ``solve`` registers here, in its
``register`` function, what ``solve`` must do with them; ``solve`` calls:

* :func:`extra_solve_options` right after reading the solver flags: the options
  every :func:`add_options_hook` hook ``hook(args, method) -> dict`` returns are
  added to the single-robot ``solve(...)`` call (the plot options ask for
  ``store_iterates=True`` here);
* :func:`run_solve_hooks` after printing the summary and writing ``--out``:
  every :func:`add_solve_hook` hook ``hook(args, result)`` runs, in
  registration order (the class table of ``--global``, the plot files).

``main`` builds a new parser on every call, so registering the same hook again
is a no-op.  Like :mod:`scp_planner.cli.args`, this module imports no other
module of the command line.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

OptionsHook = Callable[[argparse.Namespace, str], dict]
SolveHook = Callable[[argparse.Namespace, Any], None]

_OPTIONS_HOOKS: list[OptionsHook] = []
_SOLVE_HOOKS: list[SolveHook] = []


def add_options_hook(hook: OptionsHook) -> None:
    """Have ``solve`` add ``hook(args, method)``'s options to its solver options."""
    if hook not in _OPTIONS_HOOKS:
        _OPTIONS_HOOKS.append(hook)


def add_solve_hook(hook: SolveHook) -> None:
    """Have ``solve`` call ``hook(args, result)`` after the solve."""
    if hook not in _SOLVE_HOOKS:
        _SOLVE_HOOKS.append(hook)


def extra_solve_options(args: argparse.Namespace, method: str) -> dict:
    """The options the registered options hooks add for ``args`` and ``method``."""
    opts: dict = {}
    for hook in _OPTIONS_HOOKS:
        opts.update(hook(args, method))
    return opts


def run_solve_hooks(args: argparse.Namespace, result: Any) -> None:
    """Run the registered after-solve hooks on ``result``."""
    for hook in _SOLVE_HOOKS:
        hook(args, result)
