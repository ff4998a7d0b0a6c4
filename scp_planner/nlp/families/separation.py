"""Pairwise separation of the robots of a team: ``g = d - ||p_a(t) - p_b(t)||`` for every pair ``a < b``.

One row per pair and checked time ``t = i + alpha`` (the same fraction for both robots: one clock).  In
``continuous`` mode there is one row per (pair, segment) and ``alpha`` is the closest approach of the two
segments under their relative motion, ``w + s e`` with ``w = p_a(i) - p_b(i)``,
``e = (p_a(i+1) - p_a(i)) - (p_b(i+1) - p_b(i))``: the other robot plays the role of a moving obstacle centre.
Fixed endpoints carry no rows (they are validated to be separated).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scp_planner.nlp.families import Linearized


@dataclass(frozen=True)
class SeparationSet:
    """Separation row ``k``: robots ``a[k] < b[k]`` on segment ``seg[k]`` at fraction
    ``alpha[k]`` (NaN in continuous mode: computed from z)."""

    a: np.ndarray
    b: np.ndarray
    seg: np.ndarray
    alpha: np.ndarray
    d: float
    continuous: bool

    @property
    def size(self) -> int:
        return int(self.seg.size)


def build_separation(mp) -> SeparationSet:
    """Enumerate the separation rows of the team ``mp`` (pair-major, then time)."""
    T, col, R = mp.steps, mp.collision, mp.n_robots
    pairs = [(a, b) for a in range(R) for b in range(a + 1, R)]
    if col.mode == "continuous":
        seg1, alpha1 = np.arange(T), np.full(T, np.nan)
    else:
        segs, alphas = [np.arange(1, T)], [np.zeros(max(T - 1, 0))]
        if col.mode == "sampled":
            k = col.points_per_segment
            segs.append(np.repeat(np.arange(T), k))
            alphas.append(np.tile(np.arange(1, k + 1) / (k + 1), T))
        seg1, alpha1 = np.concatenate(segs), np.concatenate(alphas)
        order = np.lexsort((alpha1, seg1))
        seg1, alpha1 = seg1[order], alpha1[order]
    P = len(pairs)
    a = np.repeat([p[0] for p in pairs], seg1.size).astype(int)
    b = np.repeat([p[1] for p in pairs], seg1.size).astype(int)
    return SeparationSet(a, b, np.tile(seg1, P).astype(int), np.tile(alpha1, P), mp.separation, col.mode == "continuous")


def _closest(w: np.ndarray, e: np.ndarray) -> np.ndarray:
    ee = np.einsum("ij,ij->i", e, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(ee > 1e-300, -np.einsum("ij,ij->i", w, e) / ee, 0.0)
    return np.clip(s, 0.0, 1.0)


def local_gradient(a: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``(m, 8)`` gradient of each row on its :attr:`PairSeparation.cols`."""
    ga = np.stack([-(1 - a) * n[:, 0], -a * n[:, 0], -(1 - a) * n[:, 1], -a * n[:, 1]], axis=1)
    return np.concatenate([ga, -ga], axis=1)


class PairSeparation:
    """The separation rows of a team stacked robot after robot (``z = [robot 0's x, y, robot 1's x, y, ...]``)
    -- a :class:`~scp_planner.nlp.families.RowFamily`."""

    #: both robots move in the trust box: their offset moves at most 2 sqrt(2) Delta
    motion = 2.0 * math.sqrt(2.0)

    def __init__(self, mp):
        self.sep = build_separation(mp)
        self.R, self.T, self.N = mp.n_robots, mp.steps, mp.steps + 1
        self.d = float(mp.separation)
        self.size = self.sep.size
        s = self.sep
        i0 = s.seg
        i1 = np.minimum(i0 + 1, self.T)
        oa, ob = s.a * 2 * self.N, s.b * 2 * self.N
        N = self.N
        #: local order: x_a(i0), x_a(i1), y_a(i0), y_a(i1), then the same for robot b
        self.cols = np.stack([oa + i0, oa + i1, oa + N + i0, oa + N + i1, ob + i0, ob + i1, ob + N + i0, ob + N + i1],
                             axis=1).astype(int)

    @property
    def key(self) -> tuple:
        """What :attr:`cols` are (the compiled subproblem layout is keyed by it)."""
        return ("separation", self.cols.astype(np.int64).tobytes())

    def points(self, z: np.ndarray) -> dict[str, np.ndarray]:
        """Per row: fraction ``alpha``, offset ``D = p_a - p_b``, ``dist``, unit ``n``, and ``i0``, ``i1``."""
        s = self.sep
        Z = np.asarray(z, dtype=float).reshape(self.R, 2, self.N)
        i0 = s.seg
        i1 = np.minimum(i0 + 1, self.T)
        pa0, pa1 = Z[s.a, :, i0], Z[s.a, :, i1]
        pb0, pb1 = Z[s.b, :, i0], Z[s.b, :, i1]
        return self._geo(pa0, pa1, pb0, pb1) | {"i0": i0, "i1": i1}

    def _geo(self, pa0, pa1, pb0, pb1) -> dict[str, np.ndarray]:
        w = pa0 - pb0
        e = (pa1 - pa0) - (pb1 - pb0)
        alpha = _closest(w, e) if self.sep.continuous else self.sep.alpha
        D = w + alpha[:, None] * e
        dist = np.hypot(D[:, 0], D[:, 1])
        safe = np.where(dist > 1e-300, dist, 1.0)
        n = D / safe[:, None]
        zero = dist <= 1e-300
        if np.any(zero):
            # coincident robots: every unit vector is a subgradient; take the one perpendicular to
            # the relative motion, so the linearization asks the robots to step aside, not to stop
            ez = e[zero]
            en = np.hypot(ez[:, 0], ez[:, 1])
            perp = np.where(en[:, None] > 1e-300, np.stack([-ez[:, 1], ez[:, 0]], axis=1) / np.where(en > 1e-300, en, 1.0)[:, None],
                            np.array([1.0, 0.0]))
            n[zero] = perp
        return {"alpha": alpha, "D": D, "dist": dist, "n": n}

    def values(self, z: np.ndarray) -> np.ndarray:
        return self.d - self.points(z)["dist"]

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        """``(m, 8)`` gradient of each row on :attr:`cols`."""
        s = self.points(z)
        return local_gradient(s["alpha"], s["n"])

    def hessians(self, z: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``(k, 8, 8)`` Hessian of each of ``rows`` on its :attr:`cols`."""
        return self.local_hessians(z)[rows]

    def labels(self, rows) -> list[str]:
        s = self.sep
        return [f"separation[{s.a[k]},{s.b[k]}]@" + (f"segment[{s.seg[k]}]" if s.continuous else f"point[t={s.seg[k] + s.alpha[k]:.4g}]")
                for k in rows]

    def duplicate_keys(self, z: np.ndarray, rows: np.ndarray) -> list:
        """Per row, the pair and waypoint when its closest approach is a waypoint (continuous mode), else None."""
        if not self.sep.continuous:
            return [None] * len(rows)
        g = self.points(z)
        keys = []
        for k in rows:
            a = g["alpha"][k]
            keys.append(("pair", int(self.sep.a[k]), int(self.sep.b[k]), int(g["i0"][k] + (1 if a >= 1.0 else 0)))
                        if (a <= 0.0 or a >= 1.0) else None)
        return keys

    def linearize(self, z: np.ndarray) -> SeparationLinearization:
        """The rows at ``z``: ``n . (p_a - p_b) >= d`` (the separation's tangent half-plane)."""
        return SeparationLinearization(self.points(z), np.full(self.size, self.d))

    def local_hessians(self, z: np.ndarray) -> np.ndarray:
        """``(m, 8, 8)`` Hessian of each row on its columns: analytic at a fixed fraction; in continuous mode by
        central differences of the local gradient (the fraction re-optimised)."""
        if not self.sep.continuous:
            s = self.points(z)
            a, n = s["alpha"], s["n"]
            dist = np.maximum(s["dist"], 1e-12)
            M = (np.eye(2)[None] - n[:, :, None] * n[:, None, :]) / dist[:, None, None]
            Jx = np.stack([1 - a, a, 0 * a, 0 * a, -(1 - a), -a, 0 * a, 0 * a], axis=1)
            Jy = np.stack([0 * a, 0 * a, 1 - a, a, 0 * a, 0 * a, -(1 - a), -a], axis=1)
            J = np.stack([Jx, Jy], axis=1)  # (m, 2, 8)
            return -np.einsum("kia,kij,kjb->kab", J, M, J)
        zz = np.asarray(z, dtype=float)
        h = 1e-6 * max(1.0, float(np.max(np.abs(zz))))
        H = np.zeros((self.size, 8, 8))
        for b in range(8):
            H[:, :, b] = (self._grad_perturbed(zz, b, h) - self._grad_perturbed(zz, b, -h)) / (2 * h)
        return 0.5 * (H + np.transpose(H, (0, 2, 1)))

    def _grad_perturbed(self, z: np.ndarray, b: int, h: float) -> np.ndarray:
        vals = z[self.cols].copy()
        vals[:, b] += h
        s = self._geo(vals[:, [0, 2]], vals[:, [1, 3]], vals[:, [4, 6]], vals[:, [5, 7]])
        return local_gradient(s["alpha"], s["n"])


class SeparationLinearization(Linearized):
    """The separation rows at one reference point (a :class:`~scp_planner.nlp.families.Linearization`)."""

    def rows(self, idx=slice(None)) -> tuple[np.ndarray, np.ndarray]:
        return -local_gradient(self.geo["alpha"][idx], self.geo["n"][idx]), self.R[idx]
