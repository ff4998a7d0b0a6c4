"""One BLAS thread around the SLSQP calls, so that the reference solves are reproducible.

SLSQP's iterates depend on the summation order of the dense linear algebra in its subproblem, which
a threaded BLAS changes with the number of threads (examples: docs/design_notes_lab.md); its matrices
are small, where threads buy little.  ``threadpoolctl`` sets the limit for the BLAS libraries loaded in
this process and restores it afterwards.
"""

from __future__ import annotations

import contextlib
import os
import threading

import scipy.linalg  # noqa: F401 - scipy's own BLAS is loaded before _controller's scan

_LOCK = threading.Lock()
_STATE: dict = {"depth": 0, "limiter": None, "controller": None}


def _controller():
    """threadpoolctl's view of the loaded BLAS libraries (built once: a scan costs far more than the limit);
    None without threadpoolctl (remembered as False: the import is not retried)."""
    if _STATE["controller"] is None:
        try:
            from threadpoolctl import ThreadpoolController
        except ImportError:  # pragma: no cover - a dependency; kept optional for vendored installs
            _STATE["controller"] = False
            return None
        _STATE["controller"] = ThreadpoolController()
    return _STATE["controller"] or None


def _after_fork_in_child() -> None:
    """A forked child (a process pool's worker) starts outside every block: a fresh lock (another thread of
    the parent may have held it), depth 0, and, when the fork came inside a block of another thread, the
    BLAS limit that block set lifted again (the child inherited the libraries' one-thread setting)."""
    global _LOCK
    _LOCK = threading.Lock()
    lim = _STATE["limiter"]
    _STATE["depth"], _STATE["limiter"] = 0, None
    if lim is not None:
        try:
            lim.restore_original_limits()
        except Exception:  # noqa: BLE001 - never fail a worker's start over a thread count
            pass


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


@contextlib.contextmanager
def one_blas_thread():
    """Limit every loaded BLAS to one thread inside the block.  Reentrant and thread-safe: the first block to
    enter sets the limit and the last to leave restores the original one (a solve in another thread of a
    threaded sweep never runs with the limit lifted under it)."""
    with _LOCK:
        if _STATE["depth"] == 0:
            ctl = _controller()
            _STATE["limiter"] = ctl.limit(limits=1, user_api="blas") if ctl is not None else None
        _STATE["depth"] += 1
    try:
        yield
    finally:
        with _LOCK:
            _STATE["depth"] -= 1
            if _STATE["depth"] == 0 and _STATE["limiter"] is not None:
                _STATE["limiter"].restore_original_limits()
                _STATE["limiter"] = None
