"""Constraint families: one module per kind of nonconvex row the programs stack.

A family owns, for its rows: the exact values and gradients (the programs read them), and its convex model
for one SCP round -- the linearization at the iterate and the exact screening rule -- which the subproblem
(:mod:`scp_planner.scp.subproblem`) reads through :class:`RowFamily` only.  A new obstacle shape is one new
module here that offers this protocol, plus its registration in the program that stacks it.

Row form of a linearization: ``coef_k . z[cols_k] >= rhs_k`` (one row per family row, ``width`` entries).
Screening: a row whose distance ``dist_k`` at the reference point exceeds its clearance ``R_k`` by more than
``motion * Delta`` holds for every point of the trust box of half-width ``Delta`` and is dropped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Linearization(Protocol):
    """A family's rows linearized at one reference point."""

    dist: np.ndarray  # (m,) distance of each row's checked point (or pair) at the reference point
    R: np.ndarray  # (m,) the clearance each row needs

    def rows(self, idx=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """``(coef (k, width), rhs (k,))`` of the rows ``idx``: ``coef . z[cols] >= rhs``."""


@runtime_checkable
class RowFamily(Protocol):
    """A block of nonconvex inequality rows ``g(z) <= 0``: what the stacked program and the subproblem read.

    ``z`` is always the stacked vector of the program; row numbers ``rows`` are the family's own."""

    size: int
    #: (size, width) variable indices of each row (fixed: the compiled layout is built from them)
    cols: np.ndarray
    #: a trust box of half-width Delta moves a row's checked point (relative point for a pair) at most motion*Delta
    motion: float

    @property
    def key(self) -> tuple:
        """What :attr:`cols` depend on: the compiled subproblem layout is cached by it."""

    def values(self, z: np.ndarray) -> np.ndarray:
        """``g`` of every row."""

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        """``(size, width)`` gradient of each row on :attr:`cols`."""

    def hessians(self, z: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``(len(rows), width, width)`` Hessian of each of ``rows`` on its :attr:`cols`."""

    def labels(self, rows) -> list[str]:
        """A readable name for each of ``rows``."""

    def duplicate_keys(self, z: np.ndarray, rows: np.ndarray) -> list:
        """Per row, a key shared by rows whose gradients coincide at ``z`` (None: its own)."""

    def linearize(self, z: np.ndarray) -> Linearization: ...


@dataclass(frozen=True)
class Linearized:
    """The base of a family's :class:`Linearization`: its geometry at the reference point (a dict with at least
    ``dist``) and the clearances ``R``; a family's subclass says how the rows are written (:meth:`rows`)."""

    geo: dict
    R: np.ndarray

    @property
    def dist(self) -> np.ndarray:
        return self.geo["dist"]
