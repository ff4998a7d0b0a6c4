"""The SQP curvature term (scp_planner.scp.curvature), the banded KKT solve and the restricted NLP view."""

import numpy as np
import pytest
import scipy.sparse as sp

from scp_planner import certify, scenario
from scp_planner.lab.scenes import make_scene
from scp_planner.nlp.program import NLP
from scp_planner.scp.curvature import keepout_curvature
from scp_planner.scp.polish import polish, solve_kkt
from scp_planner.scp.restarts import solve_scp
from scp_planner.scp.subproblem import ConvexSubproblem


def _iterate_and_duals(problem, rounds=2):
    """A mid-run SCP iterate with the keep-out duals of its round (from a short run)."""
    nlp = NLP(problem)
    sub = ConvexSubproblem(nlp)
    z = problem.pack(solve_scp(problem, max_iterations=rounds, polish_kkt=False).trajectory)
    sub.update(z, 0.5, 1e4 * max(1.0, float(np.max(np.abs(nlp.gradient(z))))))
    sol = sub.solve()
    assert sol.ok
    return nlp, sol.z, sol.dual_obs


@pytest.mark.parametrize("name, steps, n_obs", [("bench", 40, 10), ("bench", 25, 1), ("two-obstacles", 20, 0)])
def test_curvature_term_keeps_the_subproblem_convex(name, steps, n_obs):
    pb = make_scene(steps, n_obs, 3)[0] if name == "bench" else scenario(name, "tables2-5", steps=steps)
    nlp, z, mu = _iterate_and_duals(pb)
    assert np.max(mu) > 0  # some keep-out row is active, so there is curvature to add
    curv = keepout_curvature(nlp, z, mu)
    assert curv is not None and 0 < curv.theta <= 1
    Q = curv.Q.toarray()
    assert np.allclose(Q, Q.T, atol=1e-12)
    # the subproblem's quadratic H_f + Q is PSD on the whole space (Clarabel / OSQP need it)
    w = np.linalg.eigvalsh(nlp.H_f.toarray() + Q)
    assert w.min() >= -1e-8 * max(1.0, w.max())
    # the keep-out part is the Lagrangian curvature: negative along some tangent direction
    M = (nlp.lagrangian_hessian(z, np.concatenate([np.zeros(nlp.T), mu])) - nlp.H_f).toarray()
    assert np.linalg.eigvalsh(M).min() < 0
    # Q off the endpoints is exactly theta * M + rho * G^T diag(mu/dist) G, rebuilt here from the NLP's
    # own sparse Hessian and Jacobian (the module assembles it in band storage, separately)
    k = mu > 0
    G = nlp.ineq_jac(z)[nlp.T:].toarray()[k]
    wk = mu[k] / nlp.check_points(z)["dist"][k]
    ref = curv.theta * M + curv.rho * (G.T * wk) @ G
    ends = [0, nlp.T, nlp.N, nlp.N + nlp.T]
    off = np.ones_like(Q, dtype=bool)
    off[ends, ends] = False
    assert np.max(np.abs(Q - ref)[off]) <= 1e-12 * max(1.0, np.max(np.abs(ref)))
    assert np.all(np.diag(Q)[ends] - np.diag(ref)[ends] > 0)  # the endpoint term is a positive diagonal


def test_no_curvature_without_positive_multipliers():
    pb = scenario("baseline", "tables2-5")
    nlp = NLP(pb)
    z = pb.pack(solve_scp(pb).trajectory)
    assert keepout_curvature(nlp, z, np.zeros(nlp.checks.size)) is None


@pytest.mark.parametrize("solver", ["CLARABEL"])
@pytest.mark.parametrize("case", ["baseline", "two-obstacles", "bench25x10", "bench100x10"])
def test_second_order_reaches_a_certified_point_no_worse(case, solver):
    if case.startswith("bench"):
        T, n = (int(v) for v in case[5:].split("x"))
        pb = make_scene(T, n, 0)[0]
    else:
        pb = scenario(case, "tables2-5")
    off = solve_scp(pb, solver=solver, second_order=False)
    on = solve_scp(pb, solver=solver, second_order=True)
    assert on.info["second_order"] is True and off.info["second_order"] is False
    assert on.status.value == "converged", on.message
    assert on.kkt.primal_feasibility <= 1e-9
    indep = certify(NLP(pb), pb.pack(on.trajectory))
    assert indep.stationarity <= 1e-8 * indep.grad_scale
    # the same local minimum here (both start from the sine guess); SQP may pick a better one elsewhere
    assert on.objective <= off.objective * (1 + 1e-8)
    assert any(h["curvature_theta"] for h in on.history)


@pytest.mark.parametrize("solver", ["SCS", "OSQP"])
def test_second_order_is_ignored_off_the_direct_clarabel_path(solver):
    pb = scenario("baseline", "tables2-5")
    res = solve_scp(pb, solver=solver, second_order=True)
    assert res.status.value == "converged", res.message
    assert res.info["second_order"] is False
    assert all(h["curvature_theta"] is None for h in res.history)


def test_banded_kkt_solve_matches_dense_and_flags_singular():
    pb = make_scene(60, 10, 1)[0]
    nlp = NLP(pb)
    res = solve_scp(pb)
    z = pb.pack(res.trajectory)
    act = np.flatnonzero(nlp.ineq(z) >= -1e-7)
    G = nlp.ineq_jac(z)[act]
    H = nlp.lagrangian_hessian(z, res.kkt.mu)
    A = nlp.eq_jac()
    K = sp.bmat([[H, A.T, G.T], [A, None, None], [G, None, None]], format="csc")
    rhs = np.random.default_rng(0).normal(size=K.shape[0])
    d = solve_kkt(K, rhs)
    assert np.max(np.abs(K @ d - rhs)) <= 1e-9 * np.max(np.abs(rhs))
    assert np.allclose(d, np.linalg.solve(K.toarray(), rhs), atol=1e-8)
    # a duplicated active row makes the matrix singular: an error, never a silent garbage step
    Gd = sp.vstack([G, G[:1]])
    Kd = sp.bmat([[H, A.T, Gd.T], [A, None, None], [Gd, None, None]], format="csc")
    with pytest.raises(np.linalg.LinAlgError):
        solve_kkt(Kd, np.random.default_rng(1).normal(size=Kd.shape[0]))


def test_restricted_view_is_the_row_subset_and_polish_agrees():
    pb = make_scene(50, 10, 2)[0]
    nlp = NLP(pb)
    z = pb.pack(solve_scp(pb, max_iterations=6, polish_kkt=False).trajectory)
    rows = np.flatnonzero(nlp.ineq(z)[nlp.T:] >= -1.0)
    view = nlp.restricted(rows)
    T = nlp.T
    assert np.array_equal(view.ineq(z), np.concatenate([nlp.ineq(z)[:T], nlp.ineq(z)[T + rows]]))
    assert (view.ineq_jac(z) != nlp.ineq_jac(z)[np.concatenate([np.arange(T), T + rows])]).nnz == 0
    # polish with and without the restriction (max_move large enough that nothing is dropped) agree
    lam = np.zeros(4)
    mu = np.zeros(nlp.m)
    act = np.flatnonzero(nlp.ineq(z) >= -1e-6)
    a = polish(nlp, z, lam, mu, active=act, max_move=0.5, rounds=30)
    b = polish(nlp, z, lam, mu, active=act, max_move=1e6, rounds=30)
    assert a.ok == b.ok
    if a.ok:
        assert np.max(np.abs(a.z - b.z)) <= 1e-9
        assert a.mu.size == nlp.m and np.max(np.abs(a.mu - b.mu)) <= 1e-7 * max(1.0, np.max(b.mu))


def test_banded_newton_matches_the_general_sparse_newton():
    from scp_planner.scp.polish import newton_generic, newton_kkt

    pb = make_scene(60, 10, 1)[0]
    nlp = NLP(pb)
    z = pb.pack(solve_scp(pb, max_iterations=8, polish_kkt=False).trajectory)
    res = solve_scp(pb)
    act = np.flatnonzero(nlp.ineq(pb.pack(res.trajectory)) >= -1e-9)
    mu = res.kkt.mu
    a = newton_kkt(nlp, z, act, np.zeros(4), mu, max_move=1.0)
    b = newton_generic(nlp, z, act, np.zeros(4), mu, max_move=1.0)
    assert a.ok and b.ok
    assert np.max(np.abs(a.z - b.z)) <= 1e-9
    assert np.max(np.abs(a.mu - b.mu)) <= 1e-7 * max(1.0, np.max(np.abs(b.mu)))
    assert np.max(np.abs(a.lam - b.lam)) <= 1e-7 * max(1.0, np.max(np.abs(b.lam)))
    # and the point is a KKT point of its active set to Newton's tolerance
    rep = certify(nlp, a.z, a.lam, a.mu)
    assert rep.stationarity <= 1e-10 and rep.primal_feasibility <= 1e-9


def test_obstacle_free_box_round_is_exact_and_stays_outside_the_disks():
    pb = make_scene(100, 1, 0)[0]
    nlp = NLP(pb)
    res = solve_scp(pb, store_iterates=True)
    assert res.status.value == "converged"
    dist = float(np.hypot(pb.goal[0] - pb.start[0], pb.goal[1] - pb.start[1]))
    h0 = res.history[0]
    # the sine guess is clear of the disk: round 1 uses the widest box no checked point can leave clear
    assert h0["trust_radius"] > 2 * dist / pb.steps
    assert h0["keepout_rows_kept"] == 0
    assert abs(h0["ratio"] - 1.0) <= 1e-6  # the model is the problem inside that box
    z1 = pb.pack(np.asarray(h0["iterate"]))
    assert np.max(nlp.ineq(z1)[nlp.T:]) < 0  # every checked point still outside the disk


def test_polish_drops_the_strongly_negative_rows_together():
    # from a perturbed solution with extra near-boundary rows in the working set, the polish must drop
    # several rows; dropping all those at least half as negative as the worst reaches the same certified
    # point as dropping one per restart, in fewer Newton steps
    from scp_planner.scp import polish as P

    pb, _ = make_scene(100, 1, seed=0)
    res = solve_scp(pb)
    nlp = NLP(pb)
    z = pb.pack(res.trajectory)
    act = np.flatnonzero(nlp.ineq(z) >= -1e-4)
    z0 = z + 1e-3 * np.random.default_rng(0).standard_normal(z.size)
    steps = {}
    for rule, frac in (("together", P.PolishRules().drop_fraction), ("one per restart", 1.0)):
        out = P.polish(nlp, z0, np.zeros(4), np.zeros(nlp.m), active=act, feas_tol=1e-9, max_move=1.0, rounds=30,
                       rules=P.PolishRules(drop_fraction=frac))
        assert out.ok, out.reason
        assert certify(nlp, out.z, out.lam, out.mu).satisfied(1e-8, 1e-9)
        assert np.max(np.abs(out.z - z)) <= 1e-9
        steps[rule] = out.newton_steps
    assert steps["together"] < steps["one per restart"]


def test_five_rows_on_one_segment_are_rejected_as_singular_before_assembly():
    # every row on segment t touches only x_t, x_t+1, y_t, y_t+1, so five of them are dependent and the KKT
    # matrix is singular whatever z: newton_kkt says so without a Newton step, and the matrix it would have
    # factorized is indeed rank-deficient
    from scp_planner.scp.polish import DENSE_LSTSQ_MAX, BandedKKT, newton_kkt

    pb = make_scene(100, 1, 0)[0]
    nlp = NLP(pb)
    z = pb.pack(solve_scp(pb).trajectory)
    ch = nlp.checks
    seg = int(ch.seg[np.argmin(nlp.check_points(z)["dist"] - ch.R)])  # a segment touching the disk
    rows = nlp.T + np.flatnonzero(ch.seg == seg)
    assert rows.size >= 5
    act = np.sort(np.concatenate([rows[:5], nlp.T + np.flatnonzero(np.abs(ch.seg - seg) == 3)]))
    kkt = BandedKKT(nlp, act)
    assert kkt.size > DENSE_LSTSQ_MAX and kkt.max_rows_per_segment == 5
    out = newton_kkt(nlp, z, act, np.zeros(4), np.full(nlp.m, 0.1))
    assert not out.ok and out.reason == "singular KKT matrix" and out.newton_steps == 0
    ev = nlp.restricted(kkt.ko)
    R, C, V, _, _ = kkt.assemble(nlp, z, np.zeros(kkt.spd.size), np.full(kkt.ko.size, 0.1), ev)
    s = np.linalg.svd(kkt.dense(R, C, V), compute_uv=False)
    assert s[-1] <= 1e-12 * s[0]


def test_a_restart_adds_one_violated_row_per_segment_and_obstacle():
    # sampled points of one segment next to a binding one are violated together after a Newton step; the
    # restart adds only the most violated of each (segment, obstacle) group, none to a group that already
    # has PolishRules.group_cap active rows, and every violated speed row
    from scp_planner.scp import polish as P

    pb = make_scene(40, 10, 0)[0]
    nlp = NLP(pb)
    ch, T = nlp.checks, nlp.T
    g = np.full(nlp.m, -1.0)

    def rows(seg, obs):
        return T + np.flatnonzero((ch.seg == seg) & (ch.obs == obs))

    a, b, full = rows(7, 2), rows(12, 5), rows(20, 1)
    assert a.size == b.size == full.size == 5  # the waypoint and 4 interpolation points
    g[a[[1, 2, 3]]] = [1e-4, 3e-4, 2e-4]  # three violated points on one segment: a[2] is the worst
    g[b[4]] = 5e-5
    g[full[[0, 1]]] = 1e-3
    g[3] = 1e-6  # a speed row
    active = np.sort(np.concatenate([full[[2, 3]], [0]]))  # two active rows on segment 20 (obstacle 1)
    viol = np.setdiff1d(np.flatnonzero(g > 1e-9), active)
    added = P.violated_to_add(nlp, g, viol, active)
    assert sorted(added.tolist()) == sorted([3, int(a[2]), int(b[4])])
    # continuous mode (one row per segment and obstacle) and other NLPs: every violated row
    from dataclasses import replace

    from scp_planner.model.problem import Collision

    cont = NLP(replace(pb, collision=Collision("continuous", 0, pb.collision.margin)))
    gc = np.full(cont.m, -1.0)
    gc[[cont.T + 4, cont.T + 5, 2]] = 1e-4
    vc = np.flatnonzero(gc > 0)
    assert np.array_equal(P.violated_to_add(cont, gc, vc, np.zeros(0, dtype=int)), vc)


@pytest.mark.slow
@pytest.mark.parametrize("steps, seed", [(400, 4), (1000, 1)])
def test_tail_polish_on_significant_rows_cuts_the_linear_tail(steps, seed):
    # 10 obstacles, paper's sine start, no restarts: the subproblem's significant multipliers with the grouped
    # restarts identify the active set rounds earlier than the SCP tail converges (measured: T=400 seed 4
    # 22 -> 15 rounds; T=1000 seed 1 ended not_converged after 35 rounds, stationarity 3.9e-8, now certified
    # in 9).  Same certified KKT point: the objective agrees to 1e-9 relative.
    from scp_planner.scp.loop import SCPSettings, TailRules
    from scp_planner.scp.polish import PolishRules

    pb = make_scene(steps, 10, seed)[0]
    new = solve_scp(pb, fallback=False)
    old = solve_scp(pb, fallback=False, settings=SCPSettings(polish_rules=PolishRules(grouped_adds=False),
                                                             tail_rules=TailRules(significant=0.0)))
    assert new.status.value == "converged", new.message
    assert new.kkt.satisfied(1e-8, 1e-9)
    assert new.iterations <= 15 < old.iterations
    assert abs(new.objective - old.objective) <= 1e-9 * abs(old.objective)


def test_a_certified_polish_point_with_a_lower_cost_is_no_worse():
    from scp_planner.scp.loop import _no_worse

    assert _no_worse(1.0, 1.0, 1.0, 1.0)  # equal
    assert not _no_worse(1.0, 1.0 + 1e-6, 1.0, 1.0)  # higher merit, same cost: rejected
    assert _no_worse(1.0, 1.0 + 3e-7, 0.9, 0.9 - 1e-8)  # merit up by the tolerated violation's penalty, cost down
    assert not _no_worse(1.0, 1.0 + 3e-7, 0.9, 0.9 - 1e-14)  # a cost decrease at round-off does not count


# a random scene of experiments/fallback_check.py (index 44) whose polish tries stall on wrong active sets
_STALL_SCENE = (
    '{"start": [0.0, 0.0], "goal": [-5.023689472015243, -11.816607907531214], "steps": 18, "beta": 0.03948332169224856,'
    ' "v_max": 1.2674718862400693, "obstacles": [{"center": [-1.786454473033594, -1.271179675866484], "radius":'
    ' 1.2376460359268715}, {"center": [-0.983644930987242, -1.740917337722284], "radius": 1.5495157004857525},'
    ' {"center": [-2.3409731340474327, -8.084264717348768], "radius": 0.7713844128692974}, {"center":'
    ' [-1.672143201813277, -1.2254082799390689], "radius": 1.0056418384063082}, {"center": [-3.0058333588677457,'
    ' -6.4451602658949145], "radius": 1.0924271420747274}, {"center": [-0.5089658881663923, -7.743734363659658],'
    ' "radius": 0.858578083025402}, {"center": [-1.151994785341366, -11.629087644000059], "radius": 0.9124700942227427},'
    ' {"center": [-0.8022234866843422, -2.5897366151666095], "radius": 0.8465241298783466}], "collision": {"mode":'
    ' "waypoints", "points_per_segment": 0, "margin": 0.05}}'
)


def test_newton_gives_up_early_on_a_stalled_active_set_without_changing_the_result(monkeypatch):
    # Newton on a wrong active set keeps its KKT residual near the first step's; after PolishRules.newton_patience steps
    # it stops ("Newton stalled") instead of running all 30: fewer Newton steps, the same SCP run
    from scp_planner import Problem
    from scp_planner.scp import polish as P

    pb = Problem.from_json(_STALL_SCENE)
    from scp_planner.scp.loop import SCPSettings

    patience_default = P.PolishRules().newton_patience
    runs = {}
    for rule, patience in (("stall rule", patience_default), ("off", 10**9)):
        calls = []
        orig = P.newton_kkt

        def rec(*a, _orig=orig, _calls=calls, **k):
            out = _orig(*a, **k)
            _calls.append((out.reason, out.newton_steps))
            return out

        monkeypatch.setattr(P, "newton_kkt", rec)
        res = solve_scp(pb, fallback=False, settings=SCPSettings(polish_rules=P.PolishRules(newton_patience=patience)))
        monkeypatch.setattr(P, "newton_kkt", orig)
        runs[rule] = (res, calls)
    (res_a, calls_a), (res_b, calls_b) = runs["stall rule"], runs["off"]
    stalled = [s for r, s in calls_a if r == "Newton stalled"]
    assert stalled and all(s == patience_default + 1 for s in stalled)
    assert sum(s for r, s in calls_b if r == "Newton did not converge") >= 30 * len(stalled)
    assert sum(s for _, s in calls_a) < sum(s for _, s in calls_b)
    assert res_a.status == res_b.status and res_a.success
    assert res_a.iterations == res_b.iterations
    assert abs(res_a.objective - res_b.objective) <= 1e-12 * (1 + abs(res_b.objective))
