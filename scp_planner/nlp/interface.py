"""The written interface every consumer of a nonlinear program uses: subproblem, polish, KKT check, SLSQP, finalize.

Sign convention: minimise ``f(z)`` subject to ``h(z) = 0`` and ``g(z) <= 0``, with
``L(z, lam, mu) = f(z) + lam . h(z) + mu . g(z)``; the rows of ``g`` start with the ``n_speed`` speed rows.
A consumer reads a program only through this protocol -- never by its type.  Two declared capabilities
select the fast paths written for one robot's row layout; a program that does not declare them gets the
general sparse paths, which are correct for any row layout.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import scipy.sparse as sp


@runtime_checkable
class Program(Protocol):
    """A smooth nonlinear program over the stacked waypoints ``z``."""

    problem: Any
    #: variables, inequality rows, speed rows (the first rows of ``g``)
    n: int
    m: int
    n_speed: int
    #: largest |entry| of the cost Hessian (the polish's rounding floor scales with it)
    hf_absmax: float
    #: one robot's layout: ``z = [x_0..x_T, y_0..y_T]``, rows ``[speed (T), keep-out]``, ``h`` selecting the
    #: four endpoint coordinates -- the banded Newton KKT solve, restricted row views and keep-out row groups
    #: of :mod:`scp_planner.scp.polish` apply
    robot_layout: bool

    @property
    def convex(self) -> bool:
        """No nonconvex row: every KKT point is the global minimum (a polish may move as far as it needs)."""

    def objective(self, z: np.ndarray) -> float: ...
    def gradient(self, z: np.ndarray) -> np.ndarray: ...
    def hessian(self) -> sp.csr_matrix: ...
    def eq(self, z: np.ndarray) -> np.ndarray: ...
    def eq_jac(self) -> sp.csr_matrix: ...
    def ineq(self, z: np.ndarray) -> np.ndarray: ...
    def ineq_jac(self, z: np.ndarray) -> sp.csr_matrix: ...

    def ineq_jac_triplets(self, z: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(row, col, value)`` of the Jacobian rows ``rows`` (row numbers local to ``rows``)."""

    def lagrangian_gradient(self, z: np.ndarray, lam: np.ndarray, mu: np.ndarray) -> np.ndarray: ...
    def lagrangian_hessian(self, z: np.ndarray, mu: np.ndarray) -> sp.csr_matrix: ...

    def constraint_labels(self, rows: np.ndarray | None = None) -> list[str]:
        """A readable name for each row (``speed[t]``, ``keepout[...]``, ``separation[...]``)."""

    def dedupe_active(self, z: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``rows`` without the rows whose gradient duplicates another's (continuous mode)."""

    # ---- what the convex subproblem reads: the exact convex parts and the linearized families
    #: per-coordinate cost matrix: ``f = sum over coordinate blocks of u^T Q u`` (blocks of N = T + 1 entries)
    Q: sp.csr_matrix
    speed_pattern: SpeedPattern

    def families(self) -> list:
        """The :class:`~scp_planner.nlp.families.RowFamily` objects, in row order after the speed rows."""


class QuadraticCostWithEnds:
    """What every program here shares: the constant cost Hessian ``H_f`` and the endpoint equalities
    ``A_eq z = b_eq``."""

    H_f: sp.csr_matrix
    A_eq: sp.csr_matrix
    b_eq: np.ndarray

    def hessian(self) -> sp.csr_matrix:
        return self.H_f

    def eq(self, z: np.ndarray) -> np.ndarray:
        return self.A_eq @ z - self.b_eq

    def eq_jac(self) -> sp.csr_matrix:
        return self.A_eq


@dataclass(frozen=True)
class SpeedPattern:
    """Speed row ``s`` bounds ``||(z[px] - z[mx], z[py] - z[my])|| <= v[s]`` (the subproblem poses it as a cone)."""

    px: np.ndarray
    mx: np.ndarray
    py: np.ndarray
    my: np.ndarray
    v: np.ndarray

    @staticmethod
    def of_robots(N: int, v_max: np.ndarray) -> SpeedPattern:
        """Robots stacked block after block (``[x_0..x_T, y_0..y_T]`` each), speed limit ``v_max[r]``."""
        T = N - 1
        t = np.arange(T)
        off = 2 * N * np.repeat(np.arange(len(v_max)), T)
        tt = np.tile(t, len(v_max))
        return SpeedPattern(off + tt + 1, off + tt, off + N + tt + 1, off + N + tt,
                            np.repeat(np.asarray(v_max, dtype=float), T))
