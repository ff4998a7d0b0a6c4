"""Analytic derivatives of the NLP against central finite differences, in every collision mode."""

import numpy as np
import pytest

from scp_planner import Collision, Obstacle, Problem
from scp_planner.nlp.program import NLP


def make(mode, moving=False, k=3, margin=0.1):
    vel = (0.2, -0.1) if moving else (0.0, 0.0)
    return Problem(
        (0, 0), (10, 10), steps=7, beta=0.4, v_max=3.0,
        obstacles=(Obstacle((5, 5), 2.0, velocity=vel), Obstacle((3, 7), 1.0)),
        collision=Collision(mode, k if mode == "sampled" else 0, margin),
    )


def random_point(p, seed):
    rng = np.random.default_rng(seed)
    P = np.linspace(p.start, p.goal, p.steps + 1) + rng.normal(0, 1.0, (p.steps + 1, 2))
    P[0], P[-1] = p.start, p.goal
    return p.pack(P)


CASES = [(m, mv) for m in ("waypoints", "sampled", "continuous") for mv in (False, True)]


@pytest.mark.parametrize("mode, moving", CASES)
def test_gradient_and_jacobian(mode, moving):
    p = make(mode, moving)
    nlp = NLP(p)
    z = random_point(p, 1)
    h = 1e-6
    E = np.eye(nlp.n)
    fd_grad = np.array([(nlp.objective(z + h * e) - nlp.objective(z - h * e)) / (2 * h) for e in E])
    assert np.max(np.abs(fd_grad - nlp.gradient(z))) < 1e-5
    J = nlp.ineq_jac(z).toarray()
    fd_J = np.array([(nlp.ineq(z + h * e) - nlp.ineq(z - h * e)) / (2 * h) for e in E]).T
    assert np.max(np.abs(fd_J - J)) < 1e-6
    fd_A = np.array([(nlp.eq(z + h * e) - nlp.eq(z - h * e)) / (2 * h) for e in E]).T
    assert np.max(np.abs(fd_A - nlp.eq_jac().toarray())) < 1e-8
    # the row-subset triplets (used by the multiplier estimate) against the finite-difference rows
    rows = np.random.default_rng(2).choice(nlp.m, size=min(nlp.m, 9), replace=False)
    i, c, v = nlp.ineq_jac_triplets(z, rows)
    Jr = np.zeros((rows.size, nlp.n))
    np.add.at(Jr, (i, c), v)
    assert np.max(np.abs(fd_J[rows] - Jr)) < 1e-6


@pytest.mark.parametrize("mode, moving", CASES)
def test_lagrangian_hessian(mode, moving):
    p = make(mode, moving)
    nlp = NLP(p)
    z = random_point(p, 2)
    mu = np.random.default_rng(3).uniform(0.1, 2.0, nlp.m)
    lam = np.ones(4)
    h = 1e-6
    H = nlp.lagrangian_hessian(z, mu).toarray()
    E = np.eye(nlp.n)
    fd = np.array([(nlp.lagrangian_gradient(z + h * e, lam, mu) - nlp.lagrangian_gradient(z - h * e, lam, mu)) / (2 * h) for e in E]).T
    assert np.max(np.abs(fd - H)) < 1e-4 * max(1.0, np.max(np.abs(H)))
    assert np.allclose(H, H.T, atol=1e-8)


def test_speed_row_zero_exactly_at_the_limit_and_unit_gradient():
    p = Problem((0, 0), (3, 0), steps=1, v_max=3.0)
    nlp = NLP(p)
    z = p.pack([[0, 0], [3, 0]])
    assert abs(nlp.ineq(z)[0]) < 1e-15
    # gradient wrt the end point is d/v = unit vector (same as ||d|| - v)
    assert np.allclose(nlp.ineq_jac(z).toarray()[0], [-1, 1, 0, 0])


def test_row_counts_per_mode():
    for mode, expected in (("waypoints", 7 + 6 * 2), ("sampled", 7 + (6 + 7 * 3) * 2), ("continuous", 7 + 7 * 2)):
        assert NLP(make(mode)).m == expected


@pytest.mark.parametrize("mode, moving", CASES)
def test_one_robots_fast_paths_agree_with_the_stacked_assembly(mode, moving):
    # NLP keeps numerical paths written for one robot's layout; the families' general assembly
    # (StackedProgram, what a team uses) must give the same rows, Jacobian and Lagrangian derivatives
    from scp_planner.nlp.stacked import StackedProgram

    p = make(mode, moving)
    nlp = NLP(p)
    for seed in range(3):
        z = random_point(p, 10 + seed)
        rng = np.random.default_rng(seed)
        mu = np.where(rng.random(nlp.m) < 0.5, rng.random(nlp.m), 0.0)
        lam = rng.normal(size=4)
        assert np.allclose(nlp.ineq(z), StackedProgram.ineq(nlp, z), rtol=1e-12, atol=1e-12)
        J, Jg = nlp.ineq_jac(z).toarray(), StackedProgram.ineq_jac(nlp, z).toarray()
        assert np.max(np.abs(J - Jg)) <= 1e-12
        H, Hg = nlp.lagrangian_hessian(z, mu).toarray(), StackedProgram.lagrangian_hessian(nlp, z, mu).toarray()
        assert np.max(np.abs(H - Hg)) <= 1e-9 * max(1.0, np.max(np.abs(H)))
        g, gg = nlp.lagrangian_gradient(z, lam, mu), StackedProgram.lagrangian_gradient(nlp, z, lam, mu)
        assert np.max(np.abs(g - gg)) <= 1e-12 * max(1.0, np.max(np.abs(g)))
