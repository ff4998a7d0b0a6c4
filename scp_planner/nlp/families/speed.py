"""The speed limit of one robot: ``g_t = (||d_t||^2 - v^2) / (2 v)``, ``d_t = x_{t+1} - x_t``, one row per step.

Smooth everywhere, zero exactly when ``||d_t|| = v``, and at an active row its gradient equals that of
``||d_t|| - v``, so its multiplier is the multiplier of the plain norm constraint.  Convex: the subproblem poses
it exactly, as a second-order cone (through the program's :class:`~scp_planner.nlp.interface.SpeedPattern`).
"""

from __future__ import annotations

import numpy as np

#: Hessian of one row on (x_t, x_{t+1}, y_t, y_{t+1}) in its column order (x_{t+1}, x_t, y_{t+1}, y_t), times v
_UNIT_HESSIAN = np.array([[1.0, -1.0, 0.0, 0.0], [-1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0], [0.0, 0.0, -1.0, 1.0]])


class SpeedLimit:
    """The ``T`` speed rows of the robot whose block ``[x_0..x_T, y_0..y_T]`` starts at column ``offset``."""

    convex = True

    def __init__(self, steps: int, v_max: float, offset: int = 0):
        self.T, self.N, self.v, self.offset = int(steps), int(steps) + 1, float(v_max), int(offset)
        self.size = self.T
        t = np.arange(self.T)
        N = self.N
        #: (T, 4): x_{t+1}, x_t, y_{t+1}, y_t
        self.cols = self.offset + np.stack([t + 1, t, N + t + 1, N + t], axis=1)

    def steps(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(dx, dy)`` of every step."""
        zb = z[self.offset : self.offset + 2 * self.N]
        x, y = zb[: self.N], zb[self.N :]
        return x[1:] - x[:-1], y[1:] - y[:-1]

    def values(self, z: np.ndarray) -> np.ndarray:
        dx, dy = self.steps(z)
        v = self.v
        return (dx * dx + dy * dy - v * v) / (2 * v)

    def jacobian(self, z: np.ndarray) -> np.ndarray:
        """``(T, 4)`` gradient of each row on :attr:`cols`."""
        dx, dy = self.steps(z)
        dx, dy = dx / self.v, dy / self.v
        return np.stack([dx, -dx, dy, -dy], axis=1)

    def hessians(self, z: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """``(k, 4, 4)`` Hessian of each of ``rows`` on its :attr:`cols` (constant)."""
        return np.broadcast_to(_UNIT_HESSIAN / self.v, (len(rows), 4, 4))

    def labels(self, rows) -> list[str]:
        return [f"speed[{int(t)}]" for t in rows]

    def duplicate_keys(self, z: np.ndarray, rows: np.ndarray) -> list:
        return [None] * len(rows)  # a step's row is never another's
