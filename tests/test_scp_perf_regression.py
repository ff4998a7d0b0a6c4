"""The fast SCP path (compiled CVXPY data -> Clarabel / OSQP directly, exact screening)
must give the same answers as the reference SLSQP solve on the paper's problems.

Tolerances: SCP-Clarabel objective within 1e-7 relative of SLSQP (SLSQP's own
ftol is 1e-10 and both are certified KKT points of the same NLP), violation
<= 1e-9, stationarity (SCP's multipliers) <= 1e-8.  SCP-OSQP solves the
polygon QP form (speed cone -> inscribed 16-gon, conservative), so only 1e-3
relative on the objective; the speed limit is inactive here, so it is much
closer in practice.
"""

from __future__ import annotations

import numpy as np
import pytest

from scp_planner.model.scenarios import scenario
from scp_planner.nlp.program import NLP
from scp_planner.reference.slsqp import solve_slsqp
from scp_planner.scp.restarts import solve_scp
from scp_planner.scp.subproblem import ConvexSubproblem

CASES = [(p, b) for p in ("table1", "paper-text", "tables2-5") for b in (0.01, 0.1, 1.0)]


@pytest.fixture(scope="module")
def references():
    return {(p, b): solve_slsqp(scenario("baseline", p, beta=b)) for p, b in CASES}


@pytest.mark.parametrize("preset,beta", CASES)
def test_clarabel_matches_slsqp(preset, beta, references):
    pb = scenario("baseline", preset, beta=beta)
    ref = references[(preset, beta)]
    res = solve_scp(pb)
    assert res.status.value == "converged", res.message
    assert ref.status.value == "converged", ref.message
    assert abs(res.objective - ref.objective) <= 1e-7 * abs(ref.objective)
    assert res.kkt.primal_feasibility <= 1e-9
    assert res.kkt.stationarity <= 1e-8
    # every subproblem went through the compiled-data path, not problem.solve()
    assert all(h["subproblem_path"] == "direct" for h in res.history)


@pytest.mark.parametrize("preset,beta", CASES)
def test_osqp_matches_slsqp(preset, beta, references):
    pb = scenario("baseline", preset, beta=beta)
    ref = references[(preset, beta)]
    res = solve_scp(pb, solver="OSQP")
    assert res.status.value == "converged", res.message
    assert abs(res.objective - ref.objective) <= 1e-3 * abs(ref.objective)
    assert res.kkt.primal_feasibility <= 1e-9


def _sub_solution(sub, z, delta, w, solver=None):
    sub.update(z, delta, w)
    return sub.solve(solver=solver)


@pytest.mark.parametrize("preset", ["table1", "tables2-5"])
def test_direct_path_equals_cvxpy_path(preset):
    """One subproblem solved on the compiled data equals the same model solved by problem.solve()."""
    pb = scenario("two-obstacles", preset, steps=12, beta=0.1)
    nlp = NLP(pb)
    rng = np.random.default_rng(3)
    sub = ConvexSubproblem(nlp, screening=False)
    assert sub.layout is not None, sub.layout_error
    from scp_planner.geometry.guesses import initial_guess

    z = pb.pack(initial_guess(pb)) + 0.05 * rng.standard_normal(nlp.n)
    z[[0, nlp.N, nlp.T, nlp.N + nlp.T]] = [0, 0, 10, 10]
    direct = _sub_solution(sub, z, 0.7, 1e3)
    # the same round data, now posed with the real numbers and solved by problem.solve()
    via = sub.solve_cvxpy("CLARABEL", dict(sub.options))
    assert direct.ok and via.ok and direct.path == "direct" and via.path == "cvxpy"
    assert abs(direct.model_value - via.model_value) <= 1e-7 * (1 + abs(via.model_value))
    assert np.max(np.abs(direct.z - via.z)) <= 1e-5
    assert np.max(np.abs(direct.dual_obs - via.dual_obs)) <= 1e-5 * (1 + np.max(via.dual_obs))
    assert np.max(np.abs(direct.dual_spd - via.dual_spd)) <= 1e-5 * (1 + np.max(via.dual_spd))


def test_screening_is_exact():
    """Dropping rows that cannot become active within the box leaves the subproblem's solution unchanged."""
    pb = scenario("two-obstacles", "tables2-5", steps=40, beta=0.1)
    nlp = NLP(pb)
    from scp_planner.geometry.guesses import initial_guess

    z = pb.pack(initial_guess(pb))
    full = ConvexSubproblem(nlp, screening=False)
    scr = ConvexSubproblem(nlp, screening=True)
    for delta in (0.05, 0.3, 1.0):
        a = _sub_solution(full, z, delta, 1e3)
        b = _sub_solution(scr, z, delta, 1e3)
        assert a.ok and b.ok
        assert b.rows_kept < nlp.checks.size  # something was screened
        assert abs(a.model_value - b.model_value) <= 1e-7 * (1 + abs(a.model_value))
        assert np.max(np.abs(a.z - b.z)) <= 1e-5
        # screened rows are satisfied by the solution of the full problem without slack
        geo = nlp.check_points(z)
        dropped = geo["dist"] - np.sqrt(2) * delta >= nlp.checks.R
        assert np.all(a.s_obs[dropped] <= 1e-8)
        assert np.all(b.dual_obs[dropped] == 0.0)


@pytest.mark.parametrize("steps,n_obs,delta", [(6, 1, 0.3), (40, 10, 0.2), (120, 50, 0.05), (40, 10, 5.0)])
def test_screened_assembly_is_the_full_matrix_sliced(steps, n_obs, delta):
    """A screened round's solver data are exactly the full compiled data with the dropped rows and slack
    columns removed: every matrix entry, index and bound bit for bit (the kept matrix is gathered in CSC
    order from precomputed positions, not sliced), and the nonnegative cone shrinks by two rows per drop."""
    from scp_planner.geometry.guesses import initial_guess
    from scp_planner.lab.scenes import make_scene

    pb, _ = make_scene(steps, n_obs, seed=2)
    nlp = NLP(pb)
    scr = ConvexSubproblem(nlp, screening=True)
    full = ConvexSubproblem(nlp, screening=False)
    z = pb.pack(initial_guess(pb))
    for sub in (scr, full):
        sub.update(z, delta, 1e3)
    P, q, A, b, n_nonneg, rows, cols = scr.assemble()
    Pf, qf, Af, bf, nf, _, _ = full.assemble()
    n_drop = int((~scr.data.keep).sum())
    assert n_drop > 0 and rows is not None  # every case screens rows (from 29 of 29 to 605 of 1990)
    assert rows.size == Af.shape[0] - 2 * n_drop and cols.size == Af.shape[1] - n_drop
    assert n_nonneg == nf - 2 * n_drop
    ref = Af.tocsr()[rows][:, cols].tocsc()
    ref.sort_indices()
    assert A.shape == ref.shape
    assert np.array_equal(A.indptr, ref.indptr) and np.array_equal(A.indices, ref.indices)
    assert np.array_equal(A.data, ref.data)
    refP = Pf.tocsr()[cols][:, cols].tocsc()
    refP.sort_indices()
    Pc = P.tocsc()
    Pc.sort_indices()
    assert (abs(Pc - refP)).nnz == 0
    assert np.array_equal(q, qf[cols]) and np.array_equal(b, bf[rows])


def test_fallback_solver_uses_cvxpy_path():
    """A solver without a direct interface still works through problem.solve()."""
    pb = scenario("baseline", "table1", beta=0.1)
    res = solve_scp(pb, solver="SCS", solver_options={"eps_abs": 1e-9, "eps_rel": 1e-9})
    assert all(h["subproblem_path"] == "cvxpy" for h in res.history)
    ref = solve_slsqp(pb)
    # SCS is a first-order solver; the Newton polish makes the end point exact anyway
    assert res.status.value == "converged", res.message
    assert abs(res.objective - ref.objective) <= 1e-7 * abs(ref.objective)
    assert res.kkt.primal_feasibility <= 1e-9
