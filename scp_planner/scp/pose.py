"""The convex subproblem of one SCP round as a CVXPY model (:func:`pose`), for one robot or a team.

Subproblem (all exact except the linearized rows)::

    min  J(z) + w * (sum s_rows + sum s_spd)
    s.t. endpoints fixed (A_eq z = b_eq)
         ||(z[px] - z[mx], z[py] - z[my])||_2 <= v + s_spd      (SOC form, one cone per speed row)
         a_j . d <= v cos(pi/N) + s_spd                          (QP form: inscribed N-gon)
         coef_k . z[cols_k] + s_rows_k >= rhs_k                  (each family's linearized rows)
         z_ref - Delta <= z <= z_ref + Delta                     (trust region, inf-norm box)
         s >= 0

The trust region is an infinity-norm box: it is linear (so the QP form stays a QP), separable per coordinate,
and it bounds the Euclidean motion of every checked point by ``motion * Delta`` (``sqrt(2)`` for one robot's
point), which the screening and the ratio test rely on.  The model uses one stacked variable
``z = [positions, s_speed, s_rows]`` and three constraint objects (endpoints, speed, and one stacked linear
inequality for the trust box, slack bounds and linearized rows), which keeps CVXPY's one-off canonicalization
short.  How the round data then reach the solver: :mod:`scp_planner.scp.layout`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from scp_planner.nlp.interface import SpeedPattern

#: CVXPY's canonicalization backend for our compiles: the SciPy one builds the same data faster than the
#: default C++ one.  None (CVXPY's default) where this CVXPY has no such backend.
CANON_BACKEND: str | None = getattr(cp, "SCIPY_CANON_BACKEND", None)


def canon_options(backend: str | None) -> dict:
    """The keyword that selects ``backend`` in CVXPY's compile calls (none for its default)."""
    return {"canon_backend": backend} if backend else {}


@dataclass
class PosedModel:
    """The CVXPY model: one stacked variable ``z = [positions, s_speed, s_rows]``.

    ``ineq_con`` is the one linear inequality ``G z <= h`` holding, in this order, the
    trust box (upper, then lower bounds on the positions), the slack bounds and the linearized
    rows; those rows' duals are its last ``m`` entries."""

    prob: cp.Problem
    z: cp.Variable
    n: int  # position variables
    S: int  # speed rows
    m: int  # linearized rows
    ineq_con: cp.Constraint
    speed_con: cp.Constraint

    def values(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(positions, s_speed, s_rows)`` after a solve, or None."""
        v = self.z.value
        if v is None:
            return None
        n = self.n
        return v[:n], v[n : n + self.S], v[n + self.S :]

    def obs_duals(self) -> np.ndarray:
        """The linearized rows' multipliers after a solve (zeros when there are none or no duals)."""
        dv = self.ineq_con.dual_value
        if not self.m or dv is None:
            return np.zeros(self.m)
        return np.asarray(dv, dtype=float).ravel()[-self.m :]


def _speed_rows(sp_: SpeedPattern, n_xy: int, n_var: int, qp_form: bool, sides: int) -> sp.csr_matrix:
    """Speed constraint matrix on ``z``: SOC form ``[s_t; dx_t; dy_t]`` blocks as three
    stacked S-blocks; QP form the rows ``C_j dx_t + S_j dy_t - s_t`` (row ``j*S + t``)."""
    S = sp_.v.size
    t = np.arange(S)
    if not qp_form:
        # rows 0..S-1: s_t ; rows S..2S-1: dx_t ; rows 2S..3S-1: dy_t
        r = np.concatenate([t, S + t, S + t, 2 * S + t, 2 * S + t])
        c = np.concatenate([n_xy + t, sp_.px, sp_.mx, sp_.py, sp_.my])
        v = np.concatenate([np.ones(S), np.ones(S), -np.ones(S), np.ones(S), -np.ones(S)])
        return sp.csr_matrix((v, (r, c)), shape=(3 * S, n_var))
    th = 2 * np.pi * np.arange(sides) / sides
    C, Sn = np.cos(th), np.sin(th)
    j = np.repeat(np.arange(sides), S)
    tt = np.tile(t, sides)
    row = j * S + tt
    r = np.concatenate([row, row, row, row, row])
    c = np.concatenate([sp_.px[tt], sp_.mx[tt], sp_.py[tt], sp_.my[tt], n_xy + tt])
    v = np.concatenate([C[j], -C[j], Sn[j], -Sn[j], -np.ones(sides * S)])
    return sp.csr_matrix((v, (r, c)), shape=(sides * S, n_var))


def speed_rhs(nlp, qp_form: bool, sides: int) -> np.ndarray:
    """The speed rows' right-hand sides: ``v`` per row (SOC), ``v cos(pi/sides)`` per polygon row ``j*S + s``."""
    v = nlp.speed_pattern.v
    return np.tile(v * np.cos(np.pi / sides), sides) if qp_form else v.copy()


def pose(nlp, qp_form: bool, sides: int, coefs: list[np.ndarray], rhs: np.ndarray, lb: np.ndarray, ub: np.ndarray,
         w_spd: np.ndarray, w_obs: np.ndarray, l_spd: np.ndarray, l_obs: np.ndarray,
         ends: np.ndarray | None = None, v_rhs: np.ndarray | None = None) -> PosedModel:
    """The subproblem in CVXPY with the given numbers (see the module docstring).

    One stacked variable and three constraint objects (endpoints, speed, and one
    stacked linear inequality for the trust box, the slack bounds and the linearized
    rows) keep the CVXPY compile short: CVXPY's cost is per constraint object.  ``coefs``
    are each family's ``(m_f, width_f)`` row coefficients, ``ends`` the endpoint values
    (default the problem's) and ``v_rhs`` the speed rows' right-hand sides (default
    :func:`speed_rhs`); both are placeholders when the layout is compiled.
    """
    fams = nlp.families()
    n_xy, N, S = nlp.n, nlp.N, nlp.n_speed
    m = int(sum(f.size for f in fams))
    n_var = n_xy + S + m
    if ends is None:
        ends = nlp.b_eq
    if v_rhs is None:
        v_rhs = speed_rhs(nlp, qp_form, sides)
    z = cp.Variable(n_var, name="z")
    # cost: u'Qu for every coordinate block (the NLP's own matrix)
    Pq = sp.block_diag([nlp.Q] * (n_xy // N) + [sp.csr_matrix((S + m, S + m))], format="csr")
    c_lin = np.concatenate([np.zeros(n_xy), w_spd, w_obs])
    objective = cp.quad_form(z, Pq, assume_PSD=True) + c_lin @ z
    E = sp.hstack([nlp.A_eq, sp.csr_matrix((nlp.A_eq.shape[0], S + m))], format="csr")
    # G z <= h: z <= ub; -z <= -lb; -s <= -l (slack bounds); -(linearized row) <= -rhs
    ns = S + m
    k = np.arange(m)
    r0 = 2 * n_xy + ns
    r = [np.arange(n_xy), n_xy + np.arange(n_xy), 2 * n_xy + np.arange(ns)]
    c = [np.arange(n_xy), np.arange(n_xy), n_xy + np.arange(ns)]
    v = [np.ones(n_xy), -np.ones(n_xy), -np.ones(ns)]
    k0 = 0
    for f, coef in zip(fams, coefs):
        r.append(np.tile(r0 + k0 + np.arange(f.size), f.cols.shape[1]))
        c.append(f.cols.T.ravel())
        v.append(-coef.T.ravel())
        k0 += f.size
    r.append(r0 + k)
    c.append(n_xy + S + k)
    v.append(-np.ones(m))
    G = sp.csr_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))), shape=(r0 + m, n_var))
    h = np.concatenate([ub, -lb, -l_spd, -l_obs, -rhs])
    ineq_con = G @ z <= h
    Gs = _speed_rows(nlp.speed_pattern, n_xy, n_var, qp_form, sides)
    if qp_form:
        speed_con = Gs @ z <= v_rhs
    else:
        u = Gs @ z
        speed_con = cp.SOC(u[:S] + v_rhs, cp.reshape(u[S:], (2, S), order="C"), axis=0)
    prob = cp.Problem(cp.Minimize(objective), [E @ z == ends, ineq_con, speed_con])
    return PosedModel(prob, z, n_xy, S, m, ineq_con, speed_con)
