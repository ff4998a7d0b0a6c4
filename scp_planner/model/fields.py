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
