"""Per-iteration views of a result: iterates, their KKT residuals, a table.

The KKT residuals of an iterate are computed here with *estimated* multipliers
(:func:`scp_planner.verify.kkt.certify`), independently of the solver, so SCP and SLSQP
iterates can be compared on the same scale.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scp_planner.nlp.program import NLP
from scp_planner.verify.kkt import KKTReport, certify


def iterates(result: Any) -> list[np.ndarray]:
    """The stored iterates (``(T+1, 2)`` arrays) of ``result.history``.

    Raises
    ------
    ValueError
        When the history holds no iterates (solve with ``store_iterates=True``).
    """
    hist = result.history or []
    if not hist or any("iterate" not in h for h in hist):
        raise ValueError("history: no stored iterates (solve with method='scp', store_iterates=True)")
    return [np.asarray(h["iterate"], dtype=float) for h in hist]


def kkt_per_iterate(result: Any, trajectories: list[np.ndarray] | None = None) -> list[KKTReport]:
    """KKT certificate (estimated multipliers) of every iterate.

    Parameters
    ----------
    result : Result
        Supplies the problem (and the iterates when ``trajectories`` is None).
    trajectories : list of arrays, optional
        Iterates to certify instead of the stored ones.
    """
    nlp = NLP(result.problem)
    Ps = iterates(result) if trajectories is None else trajectories
    return [certify(nlp, result.problem.pack(P)) for P in Ps]


def history_frame(result: Any, kkt: bool = True) -> Any:
    """``result.history`` as a :class:`pandas.DataFrame` (iterates dropped); with
    ``kkt`` and stored iterates, adds ``kkt_stationarity`` and ``kkt_max_residual``."""
    import pandas as pd

    df = pd.DataFrame([{k: v for k, v in h.items() if k != "iterate"} for h in result.history])
    if kkt and result.history and all("iterate" in h for h in result.history):
        reps = kkt_per_iterate(result)
        df["kkt_stationarity"] = [r.stationarity for r in reps]
        df["kkt_max_residual"] = [r.max_residual for r in reps]
    return df


__all__ = ["history_frame", "iterates", "kkt_per_iterate"]
