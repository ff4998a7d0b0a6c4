"""The stacked nonlinear program of a :class:`~scp_planner.model.team.MultiProblem`.

Same interface and sign convention as :class:`scp_planner.nlp.program.NLP` (so
:func:`scp_planner.verify.kkt.certify` and :func:`scp_planner.scp.polish.polish` work on it
unchanged)::

    minimise sum_r f_r(z_r)   subject to   h(z) = 0,   g(z) <= 0.

Inequality rows, in order: the speed rows of robot 0, 1, ... (``T`` each, as in
:mod:`scp_planner.nlp.program`); the keep-out rows of robot 0, 1, ... (each robot's
:class:`~scp_planner.nlp.families.circle.CircleKeepout` at its block); the separation rows
(:mod:`scp_planner.nlp.families.separation`).
"""

from __future__ import annotations

import copy

import numpy as np
import scipy.sparse as sp

from scp_planner.model.team import MultiProblem
from scp_planner.nlp.families.separation import PairSeparation
from scp_planner.nlp.families.speed import SpeedLimit
from scp_planner.nlp.interface import SpeedPattern
from scp_planner.nlp.program import NLP
from scp_planner.nlp.stacked import StackedProgram


class MultiNLP(StackedProgram):
    """Cost, constraints and derivatives of a multi-robot problem (analytic, sparse); a
    :class:`~scp_planner.nlp.interface.Program` without one robot's row layout: its rows are the
    :class:`~scp_planner.nlp.stacked.StackedProgram` of every robot's speed and keep-out families and the
    separation family."""

    robot_layout = False
    convex = False  # separation rows are never convex

    def __init__(self, problem: MultiProblem):
        self.problem = problem
        self.robot_nlps = [NLP(p) for p in problem.robot_problems()]
        R, T = problem.n_robots, problem.steps
        self.R, self.T, self.N = R, T, T + 1
        self.nr = 2 * self.N
        self.n = R * self.nr
        self.offsets = np.arange(R) * self.nr
        self.H_f = sp.block_diag([q.H_f for q in self.robot_nlps], format="csr")
        self.hf_absmax = max((q.hf_absmax for q in self.robot_nlps), default=0.0)
        self.A_eq = sp.block_diag([q.A_eq for q in self.robot_nlps], format="csr")
        self.b_eq = np.concatenate([q.b_eq for q in self.robot_nlps])
        self.n_speed = R * T
        self.Q = self.robot_nlps[0].Q  # one T and beta for the team
        self.speed_pattern = SpeedPattern.of_robots(self.N, [q.problem.v_max for q in self.robot_nlps])
        speeds = [SpeedLimit(T, q.problem.v_max, int(off)) for q, off in zip(self.robot_nlps, self.offsets)]
        self.keepouts = []  # each robot's keep-out family at its block of z
        for q, off in zip(self.robot_nlps, self.offsets):
            ko = copy.copy(q.keepout)
            ko.offset = int(off)
            self.keepouts.append(ko)
        self.separation = PairSeparation(problem)
        self.n_keepout = int(sum(ko.size for ko in self.keepouts))
        self.n_sep = self.separation.size
        self.m = self.n_speed + self.n_keepout + self.n_sep
        self.rows = [*speeds, *self.keepouts, self.separation]
        self.prefixes = [f"robot[{r}]." for r in range(R)] * 2 + [""]

    def block(self, z: np.ndarray, r: int) -> np.ndarray:
        return z[self.offsets[r] : self.offsets[r] + self.nr]

    def objective(self, z: np.ndarray) -> float:
        return float(sum(q.objective(self.block(z, r)) for r, q in enumerate(self.robot_nlps)))

    def gradient(self, z: np.ndarray) -> np.ndarray:
        return np.concatenate([q.gradient(self.block(z, r)) for r, q in enumerate(self.robot_nlps)])

    def families(self) -> list:
        """The linearized row families, in row order after the speed rows (the subproblem reads these)."""
        return [f for f in (*self.keepouts, self.separation) if f.size]
