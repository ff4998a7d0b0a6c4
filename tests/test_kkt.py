"""KKT certificate on points where the answer is known analytically.

Problem: T = 2, start (0,0), goal (2,0), one obstacle centred at (1,-0.5) with
radius 1, waypoint checks only.  The cost is (2 + 4 beta) |p1 - (1,0)|^2 + const,
so the unconstrained optimum (1,0) is inside the circle and the constrained optimum
is its projection (1, 0.5) onto the circle, with keep-out multiplier mu = 2 + 4 beta.
"""

import numpy as np
import pytest

from scp_planner import Collision, Obstacle, Problem, certify, solve
from scp_planner.nlp.program import NLP

BETA = 0.3


def known():
    return Problem((0, 0), (2, 0), steps=2, beta=BETA, v_max=5.0, obstacles=(Obstacle((1, -0.5), 1.0),),
                   collision=Collision("waypoints", 0, 0.0))


def test_active_obstacle_optimum_and_multiplier():
    p = known()
    nlp = NLP(p)
    z = p.pack([[0, 0], [1, 0.5], [2, 0]])
    rep = certify(nlp, z)
    assert rep.stationarity < 1e-12
    assert rep.primal_feasibility < 1e-15
    assert rep.complementarity < 1e-12
    assert rep.active_set == ["point[t=1]~obstacle[0]"]
    assert rep.mu[-1] == pytest.approx(2 + 4 * BETA, rel=1e-10)
    assert np.all(rep.mu[:2] == 0)  # speed rows inactive


def test_non_optimal_feasible_point_has_stationarity_residual():
    p = known()
    # on the circle but rotated by 0.2 rad: feasible, active, not stationary
    a = np.pi / 2 - 0.2
    z = p.pack([[0, 0], [1 + np.cos(a), -0.5 + np.sin(a)], [2, 0]])
    rep = certify(NLP(p), z)
    assert rep.primal_feasibility < 1e-12
    assert rep.stationarity > 0.1


def test_infeasible_point_reports_violation():
    p = known()
    rep = certify(NLP(p), p.pack([[0, 0], [1, 0], [2, 0]]))
    assert rep.primal_feasibility == pytest.approx(0.5, abs=1e-12)


def test_interior_optimum_has_no_active_rows():
    p = Problem((0, 0), (4, 0), steps=4, beta=1.0, v_max=5.0)
    z = p.pack(np.linspace([0, 0], [4, 0], 5))
    rep = certify(NLP(p), z)
    assert rep.stationarity < 1e-13 and rep.active_set == []


def test_given_negative_multiplier_is_dual_infeasible():
    p = known()
    nlp = NLP(p)
    z = p.pack([[0, 0], [1, 0.5], [2, 0]])
    mu = np.zeros(nlp.m)
    mu[-1] = -1.0
    rep = certify(nlp, z, np.zeros(4), mu)
    assert rep.dual_feasibility == pytest.approx(1.0)
    assert rep.multiplier_source == "given"


@pytest.mark.parametrize("method", ["scp", "slsqp"])
def test_solvers_find_the_known_optimum(method):
    res = solve(known(), method=method)
    assert res.status.value == "converged"
    assert np.allclose(res.trajectory[1], [1, 0.5], atol=1e-6)
    assert res.kkt_estimate.mu[-1] == pytest.approx(2 + 4 * BETA, rel=1e-5)


def test_estimate_on_touched_coordinates_equals_full_least_squares():
    """The estimate solves its least squares on the coordinates the active columns touch only; that must
    give the multipliers (and residual) of the least squares over all 2(T+1) coordinates, computed here
    independently with a dense solve, at a converged point and at a perturbed one."""
    from scipy.optimize import lsq_linear

    from scp_planner.lab.bench import make_scene
    from scp_planner.verify.kkt import estimate_multipliers

    rng = np.random.default_rng(3)
    for seed in range(4):
        p, _ = make_scene(40, 4, seed)
        res = solve(p, method="scp")
        nlp = NLP(p)
        z0 = p.pack(res.trajectory)
        for z in (z0, z0 + 1e-5 * rng.standard_normal(z0.size)):
            act = np.flatnonzero(nlp.ineq(z) >= -1e-6)
            M = np.hstack([nlp.eq_jac().T.toarray(), nlp.ineq_jac(z)[act].T.toarray()])
            lb = np.r_[np.full(4, -np.inf), np.zeros(act.size)]
            x = lsq_linear(M, -nlp.gradient(z), bounds=(lb, np.inf), method="bvls", tol=1e-14, lsmr_tol=None).x
            lam, mu = estimate_multipliers(nlp, z)
            r_ref = np.abs(nlp.gradient(z) + M @ x).max()
            r_new = np.abs(nlp.lagrangian_gradient(z, lam, mu)).max()
            assert r_new <= r_ref + 1e-12 * (1 + r_ref)
            assert np.max(np.abs(mu[act] - x[4:]), initial=0.0) <= 1e-9 * (1 + np.max(np.abs(x)))
            assert np.max(np.abs(lam - x[:4])) <= 1e-9 * (1 + np.max(np.abs(x)))


def test_estimate_with_every_speed_row_at_the_limit_matches_bvls():
    """An adversarial sweep's scene: T = 150, no obstacle, v_max just above |goal - start| / T, so all 150
    speed rows are active and the unconstrained least squares has negative multipliers.  The bounded least
    squares (NNLS on the split problem; BVLS needed 152 dense solves, 0.3 s, 22-88 s on busy cores) must
    reach the residual of an independent dense BVLS over all coordinates, with every mu >= 0."""
    from scipy.optimize import lsq_linear

    from scp_planner.verify.kkt import estimate_multipliers

    p = Problem.from_dict({"start": [0.0, 0.0], "goal": [0.02512787172891161, 0.13434878289672336], "steps": 150,
                           "beta": 100.0, "v_max": 0.0009112809492710136, "obstacles": [],
                           "collision": {"mode": "continuous", "margin": 1.0}})
    res = solve(p, method="scp")
    assert res.status.value == "converged"
    nlp = NLP(p)
    z = p.pack(res.trajectory)
    act = np.flatnonzero(nlp.ineq(z) >= -1e-6)
    assert act.size == 150
    M = np.hstack([nlp.eq_jac().T.toarray(), nlp.ineq_jac(z)[act].T.toarray()])
    x_ls = np.linalg.lstsq(M, -nlp.gradient(z), rcond=None)[0]
    assert np.any(x_ls[4:] < 0)  # the bounded solve is really exercised
    lb = np.r_[np.full(4, -np.inf), np.zeros(act.size)]
    x = lsq_linear(M, -nlp.gradient(z), bounds=(lb, np.inf), method="bvls", tol=1e-14, lsmr_tol=None).x
    lam, mu = estimate_multipliers(nlp, z)
    assert np.all(mu >= 0)
    r_ref = np.abs(nlp.gradient(z) + M @ x).max()
    r_new = np.abs(nlp.lagrangian_gradient(z, lam, mu)).max()
    assert r_new <= r_ref + 1e-12 * (1 + np.abs(nlp.gradient(z)).max())


# ---------------------------------------------------------------------- the sparse path (large active sets)
def test_sparse_bounded_lstsq_recovers_an_exact_nonnegative_solution():
    import scipy.sparse as sp

    from scp_planner.verify.kkt import sparse_bounded_lstsq

    rng = np.random.default_rng(0)
    M = rng.standard_normal((60, 12))
    x_true = np.concatenate([rng.standard_normal(4), rng.uniform(0.1, 2.0, 8)])  # 4 free, 8 >= 0
    x = sparse_bounded_lstsq(sp.csc_matrix(M), M @ x_true, 4)
    assert np.max(np.abs(x - x_true)) <= 1e-10


def test_sparse_bounded_lstsq_drops_negative_entries_like_nnls_on_orthogonal_columns():
    # orthogonal columns: the bounded problem separates, so dropping the negative entries is its exact optimum
    import scipy.sparse as sp
    from scipy.optimize import nnls

    from scp_planner.verify.kkt import sparse_bounded_lstsq

    rng = np.random.default_rng(1)
    Q, _ = np.linalg.qr(rng.standard_normal((40, 10)))
    rhs = Q @ np.array([1.0, -2.0, 0.5, -0.1, 3.0, 0.0, -1.0, 2.0, -4.0, 1.0]) + 0.01 * rng.standard_normal(40)
    x = sparse_bounded_lstsq(sp.csc_matrix(Q), rhs, 0)
    ref, _ = nnls(Q, rhs)
    assert np.all(x >= 0)
    assert np.max(np.abs(x - ref)) <= 1e-10


def test_sparse_bounded_lstsq_survives_dependent_columns():
    import scipy.sparse as sp

    from scp_planner.verify.kkt import sparse_bounded_lstsq

    rng = np.random.default_rng(2)
    A = rng.standard_normal((30, 5))
    M = np.hstack([A, A[:, [2]]])  # a duplicated constraint gradient (LICQ fails)
    rhs = A @ np.array([0.3, 1.0, 2.0, 0.5, 1.5])
    x = sparse_bounded_lstsq(sp.csc_matrix(M), rhs, 0)
    assert np.all(x >= 0)
    assert np.max(np.abs(M @ x - rhs)) <= 1e-9  # one of the minimisers: the residual is the optimum's (0)


@pytest.mark.parametrize("T,obstacle", [(2000, False), (1000, True)])  # the obstacle: keep-out rows, none active
def test_every_speed_row_active_at_large_T_is_certified_by_the_sparse_estimate(T, obstacle, monkeypatch):
    # v_max 1e-9 above what the path needs: every speed row active, so the estimate's matrix is 2(T+1) x T;
    # the dense least squares took 2 s at T=1000 and 16 s at T=2000 (65 GiB at T=100000)
    from scp_planner.verify import kkt

    calls = []
    real = kkt.sparse_bounded_lstsq
    monkeypatch.setattr(kkt, "sparse_bounded_lstsq", lambda *a: calls.append(a[0].shape) or real(*a))
    obs = (Obstacle((5.0, 1.5), 1.0),) if obstacle else ()
    pb = Problem(start=(0, 0), goal=(10, 0), steps=T, beta=0.1, v_max=10.0 / T * (1 + 1e-9), obstacles=obs,
                 collision=Collision("sampled", 4, 0.1))
    res = solve(pb)
    assert calls, "the estimate should have taken the sparse path"
    assert res.success
    est = res.kkt_estimate
    assert est.stationarity <= 1e-10 and est.dual_feasibility == 0.0
    assert est.primal_feasibility <= 1e-9


def test_sparse_bounded_lstsq_finds_the_nonnegative_solution_of_rank_deficient_systems():
    # review: more active rows than the coordinates they touch; dropping negatives alone missed an exact
    # nonnegative solution on ~30% of such systems (residual up to 3.4) -- the add-back step finds it
    import scipy.sparse as sp

    from scp_planner.verify.kkt import sparse_bounded_lstsq

    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(200):
        m, k = int(rng.integers(5, 15)), int(rng.integers(8, 25))
        M = rng.standard_normal((m, k))
        x = np.abs(rng.standard_normal(k)) * (rng.random(k) < 0.5)
        est = sparse_bounded_lstsq(sp.csc_matrix(M), M @ x, 0)
        assert np.all(est >= 0)
        worst = max(worst, float(np.linalg.norm(M @ est - M @ x)))
    assert worst <= 1e-8
