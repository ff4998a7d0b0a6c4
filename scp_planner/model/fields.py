"""Checks of plain option values (numbers, integers, booleans): a ``ValueError`` whose message starts with the
option's name.  The lowest layer, so that every solver validates its options the same way."""

from __future__ import annotations

from typing import Any

import numpy as np


def _is_number(v: Any) -> bool:
    return not isinstance(v, (bool, np.bool_)) and isinstance(v, (int, float, np.integer, np.floating))


def positive_number(name: str, v: Any) -> None:
    """Raise unless ``v`` is a finite number > 0 (bools are not numbers here; an int too large for a float
    is not finite)."""
    try:
        ok = _is_number(v) and bool(np.isfinite(float(v))) and v > 0
    except OverflowError:
        ok = False
    if not ok:
        raise ValueError(f"{name}: must be a positive finite number, got {short_repr(v)}")


def integer_in(name: str, v: Any, lo: int, hi: int) -> None:
    """Raise unless ``v`` is an integer (not a bool) in ``[lo, hi]``."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
        raise ValueError(f"{name}: must be an integer in [{lo}, {hi}], got {short_repr(v)}")


def boolean(name: str, v: Any) -> None:
    """Raise unless ``v`` is ``True`` or ``False``."""
    if not isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{name}: must be True or False, got {short_repr(v)}")


def short_repr(v: Any, limit: int = 60) -> str:
    text = " ".join(repr(v).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


#: upper bound on iteration caps: a clear limit instead of a run that never ends
MAX_ITERATIONS = 10_000_000
#: SLSQP's iteration cap when neither ``max_iterations`` nor ``maxiter`` is given
SLSQP_MAX_ITERATIONS = 500


def slsqp_iteration_cap(max_iterations: Any = SLSQP_MAX_ITERATIONS, maxiter: Any = None) -> int:
    """SLSQP's iteration cap: ``max_iterations`` (the name SCP uses) or ``maxiter`` (scipy's name, an alias).

    Both with different values is a ``ValueError`` naming both; as for SCP's settings keywords, a
    ``max_iterations`` equal to its default counts as not given.
    """
    integer_in("max_iterations", max_iterations, 1, MAX_ITERATIONS)
    if maxiter is None:
        return int(max_iterations)
    integer_in("maxiter", maxiter, 1, MAX_ITERATIONS)
    if max_iterations != SLSQP_MAX_ITERATIONS and max_iterations != maxiter:
        raise ValueError(f"maxiter, max_iterations: two values for the one iteration cap ({maxiter!r} and "
                         f"{max_iterations!r}); give one (maxiter is scipy's name for max_iterations)")
    return int(maxiter)
