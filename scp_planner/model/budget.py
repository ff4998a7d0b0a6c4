"""Memory estimates of a solve, checked against a budget before anything large is allocated.

SLSQP (scipy) is dense: its work arrays grow like ``(rows + variables) x variables`` doubles, so a few
thousand steps already need gigabytes.  The SCP subproblem is sparse and grows with the entries of its
constraint matrix.  :func:`check_memory` refuses an estimate above the budget with a ``ValueError`` that names
the estimate, the budget and the ``memory_limit`` option that overrides it.  The calibration against measured
peaks is in ``docs/reliability.md``.  Pure arithmetic on row counts: imports nothing of the package.
"""

from __future__ import annotations

import math
import os
from typing import Any

#: the default budget: this fraction of the memory the machine reports available when the check runs
MEMORY_FRACTION = 0.5
#: bytes per constraint-matrix entry of the SCP subproblem (its compile, the solver's copy and factorization);
#: about twice the measured peak (docs/design_notes_scp.md, docs/reliability.md)
SCP_BYTES_PER_ENTRY = 400.0
#: what a Python process with numpy, scipy and cvxpy imported holds before solving
BASE_BYTES = 250e6


def available_memory() -> float | None:
    """Bytes the machine can still give without swapping (``MemAvailable`` of /proc/meminfo, else the free
    physical pages from ``os.sysconf``); ``None`` when neither is known."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except (OSError, ValueError, IndexError):
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES")) * float(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_memory_limit(memory_limit: Any) -> float | None:
    """``memory_limit`` as bytes (``None``: the default budget); ``ValueError`` naming it unless a positive number."""
    if memory_limit is None:
        return None
    ok = isinstance(memory_limit, (int, float)) and not isinstance(memory_limit, bool)
    if not ok and type(memory_limit).__module__ == "numpy":  # numpy's scalars too, not its bools
        ok = type(memory_limit).__name__.startswith(("int", "uint", "float"))
    if not ok or not math.isfinite(float(memory_limit)) or float(memory_limit) <= 0:
        raise ValueError(f"memory_limit: must be a positive number of bytes (or None), got {str(memory_limit)[:40]}")
    return float(memory_limit)


def memory_budget(memory_limit: Any = None) -> tuple[float, str] | None:
    """The budget in bytes and how it was set: ``memory_limit`` itself, else :data:`MEMORY_FRACTION` of the
    available memory; ``None`` when neither is known (then nothing is refused)."""
    limit = check_memory_limit(memory_limit)
    if limit is not None:
        return limit, "memory_limit"
    avail = available_memory()
    if avail is None:
        return None
    return MEMORY_FRACTION * avail, f"{MEMORY_FRACTION:g} of the {fmt_bytes(avail)} available"


def fmt_bytes(b: float) -> str:
    """``b`` bytes as a short human number (GB = 1e9 bytes)."""
    for unit, size in (("GB", 1e9), ("MB", 1e6)):
        if b >= size:
            return f"{b / size:.1f} {unit}"
    return f"{b / 1e3:.1f} kB"


# ---------------------------------------------------------------- SLSQP
def slsqp_bytes(n: int, meq: int, mineq: int) -> float:
    """Peak bytes of scipy's SLSQP on ``n`` variables, ``meq`` equality and ``mineq`` inequality rows: its work
    buffer (scipy's own size formula), the dense row normals it keeps (``m x n``), the two dense Jacobians a
    call builds (``toarray`` and its negation), and the process itself."""
    n, meq, m = int(n), int(meq), int(meq) + int(mineq)
    buffer = n * (n + 1) // 2 + 3 * m * n - (m + 5 * n + 7) * meq + 9 * m + 8 * n * n + 35 * n + meq * meq + 28
    if mineq == 0:
        buffer += 2 * n * (n + 1)
    return 8.0 * (buffer + m * n + 2 * int(mineq) * n) + BASE_BYTES


def slsqp_sizes(problem: Any) -> tuple[int, int, int]:
    """``(variables, equality rows, inequality rows)`` of one robot's program, from the problem alone (the
    keep-out rows counted by their bound, so it never underestimates)."""
    return problem.n_vars, 4, problem.steps + problem.keepout_rows_bound


def check_slsqp_memory(problem: Any, memory_limit: Any = None, sizes: tuple[int, int, int] | None = None) -> None:
    """``ValueError`` when SLSQP on ``problem`` (or on a program of ``sizes``) would exceed the budget."""
    n, meq, mineq = slsqp_sizes(problem) if sizes is None else sizes
    est = slsqp_bytes(n, meq, mineq)
    check_memory(est, memory_limit, f"SLSQP on {n} variables and {meq + mineq} rows (scipy's dense work arrays, "
                 f"~ (rows + variables) x variables doubles)", "or use method='scp', whose memory grows linearly")


def slsqp_fits(problem: Any, memory_limit: Any = None, sizes: tuple[int, int, int] | None = None) -> bool:
    """Whether :func:`check_slsqp_memory` lets SLSQP run (for the starts that SLSQP only helps)."""
    try:
        check_slsqp_memory(problem, memory_limit, sizes)
    except ValueError:
        return False
    return True


# ---------------------------------------------------------------- SCP
def scp_entries(n: int, n_speed: int, n_keepout: int, n_sep: int = 0, polygon_sides: int | None = None) -> int:
    """Constraint-matrix entries of the SCP subproblem: a separation row 8 coefficients, a keep-out row 4, each
    plus its slack and slack bound; a speed row 5 (a cone; 5 per side of the QP form's polygon) and its slack
    bound; every variable its two trust-box rows."""
    per_speed = 6 if polygon_sides is None else 5 * int(polygon_sides) + 1
    return 10 * int(n_sep) + 6 * int(n_keepout) + per_speed * int(n_speed) + 2 * int(n)


def scp_bytes(entries: int) -> float:
    """Peak bytes of an SCP run whose subproblem has ``entries`` constraint-matrix entries."""
    return SCP_BYTES_PER_ENTRY * entries + BASE_BYTES


def check_scp_memory(problem: Any, memory_limit: Any = None, polygon_sides: int | None = None) -> None:
    """``ValueError`` when one robot's SCP run on ``problem`` would exceed the budget (``polygon_sides``: the QP
    form's polygon)."""
    entries = scp_entries(problem.n_vars, problem.steps, problem.keepout_rows_bound, 0, polygon_sides)
    check_memory(scp_bytes(entries), memory_limit, f"the SCP subproblem with {entries} constraint-matrix entries",
                 "or use fewer steps, obstacles or checked points")


def check_memory(estimate: float, memory_limit: Any, what: str, alternative: str = "") -> None:
    """``ValueError`` naming ``memory_limit`` when ``estimate`` bytes exceed the budget (:func:`memory_budget`)."""
    budget = memory_budget(memory_limit)
    if budget is None or estimate <= budget[0]:
        return
    limit, source = budget
    raise ValueError(f"memory_limit: {what} would need about {fmt_bytes(estimate)}, more than the memory budget "
                     f"{fmt_bytes(limit)} ({source}); pass memory_limit=<bytes> to allow more"
                     + (f", {alternative}" if alternative else ""))


# ---------------------------------------------------------------- time (a rough guide for the command line)
#: seconds per constraint-matrix entry of a whole SCP solve (all its rounds); measured, see docs/reliability.md
SCP_SECONDS_PER_ENTRY = 1.7e-4
#: seconds per ``variables^2 x (rows + variables)`` of one SLSQP iteration, and the iterations assumed
SLSQP_SECONDS_PER_UNIT = 4e-10
SLSQP_ITERATIONS_ASSUMED = 100


def estimate_seconds(problem: Any, method: str) -> float | None:
    """A rough wall time of one local solve of a single-robot ``problem`` from its row counts (``None`` for a
    team or an unknown method): an order of magnitude to print before a long run, never a promise."""
    if not hasattr(problem, "keepout_rows_bound"):
        return None
    n, meq, mineq = slsqp_sizes(problem)
    if method == "scp":
        return SCP_SECONDS_PER_ENTRY * scp_entries(n, problem.steps, problem.keepout_rows_bound)
    if method == "slsqp":
        return SLSQP_SECONDS_PER_UNIT * SLSQP_ITERATIONS_ASSUMED * float(n) ** 2 * (n + meq + mineq)
    return None


__all__ = ["available_memory", "check_memory", "estimate_seconds", "check_memory_limit", "check_scp_memory", "check_slsqp_memory",
           "memory_budget", "scp_bytes", "scp_entries", "slsqp_bytes", "slsqp_fits", "slsqp_sizes"]
