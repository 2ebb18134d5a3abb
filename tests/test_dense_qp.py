"""The compiled working-set QP (``kernels.projection_qp``, ``solver="compiled"``) against its
oracles: daqp and clarabel on random feasible problems (the filter's sparse rows and dense
ones), infeasible problems left to daqp, and the whole filter with either solver."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp

from mlccst_env import kernels as K
from mlccst_env.errors import ConfigError
from mlccst_env.experiments import RolloutConfig, run_rollout
from mlccst_env.kernels.dense_qp import INFEASIBLE, ITERATION_LIMIT, OPTIMAL
from mlccst_env.scenarios import load_scenario
from mlccst_env.shield import MLCCSTFilter, ShieldParams
from mlccst_env.shield.qp.active_set import _dense_solve
from mlccst_env.shield.qp.backends import check_solver, solve_daqp_bounds
from mlccst_env.shield.qp.results import INFEASIBLE as QP_INFEASIBLE
from mlccst_env.shield.qp.results import SOLVED


def _problem(rng, k: int, m: int, sparse: bool, slack_zero: float = 0.3):
    """A feasible projection QP in daqp's layout: k robots (2k variables) in the box
    |u| <= 0.2, m unit rows that a random point satisfies (a share of them with equality)."""
    n = 2 * k
    A = np.zeros((m, n))
    for r in range(m):
        if sparse:  # one or two robots per row, as the filter's safety / range / LOS rows
            i, j = rng.choice(k, 2, replace=k < 2)
            A[r, 2 * i:2 * i + 2] = rng.normal(size=2)
            if rng.random() < 0.7 and j != i:
                A[r, 2 * j:2 * j + 2] = rng.normal(size=2)
        else:
            A[r] = rng.normal(size=n)
    A /= np.linalg.norm(A, axis=1, keepdims=True)
    feasible = rng.uniform(-0.15, 0.15, n)
    slack = np.where(rng.random(m) < slack_zero, 0.0, rng.exponential(0.05, m))
    q = -rng.normal(0.0, 0.3, n)
    bu = np.concatenate([np.full(n, 0.2), A @ feasible + slack])
    bl = np.concatenate([np.full(n, -0.2), np.full(m, -1e30)])
    return q, np.ascontiguousarray(A), bu, bl


@pytest.mark.parametrize("sparse", [True, False])
def test_matches_daqp_and_clarabel_on_random_feasible_problems(sparse):
    rng = np.random.default_rng(1 if sparse else 2)
    worst_daqp = worst_clarabel = 0.0
    active = 0
    for trial in range(400):
        k = int(rng.integers(1, 17))
        q, A, bu, bl = _problem(rng, k, int(rng.integers(0, 4 * k)), sparse)
        n = len(q)
        x, status, _ = K.projection_qp(q, A, bu, bl, 1e-12, 20 * (n + len(A)) + 50)
        assert status == OPTIMAL, trial
        ref = solve_daqp_bounds(np.eye(n), q, A, bu, bl)
        assert ref.status == SOLVED
        worst_daqp = max(worst_daqp, float(np.abs(x - ref.x).max()))
        active += int(np.any(A @ x > bu[n:] - 1e-9))
        if trial % 8 == 0:  # the second oracle, an interior-point method
            G = np.vstack([A, np.eye(n), -np.eye(n)])
            h = np.concatenate([bu[n:], bu[:n], -bl[:n]])
            xc = qpsolvers.solve_qp(sp.identity(n, format="csc"), q, sp.csc_matrix(G), h,
                                    solver="clarabel", tol_feas=1e-11,
                                    tol_gap_abs=1e-11, tol_gap_rel=1e-11)
            worst_clarabel = max(worst_clarabel, float(np.abs(x - xc).max()))
        # feasible to the tolerance, and optimal: no row-respecting step improves it
        assert (A @ x <= bu[n:] + 1e-11).all() and (np.abs(x) <= 0.2 + 1e-12).all()
    assert worst_daqp < 1e-9 and worst_clarabel < 1e-7
    assert active > 200  # most problems have rows at the optimum: not just the box


def test_degenerate_rows_duplicates_and_no_rows():
    q = np.array([-1.0, -1.0, 0.5, 0.0])
    # the same row three times, one twice as long (normalised inside), a row it implies
    A = np.array([[1.0, 1.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0], [2.0, 2.0, 0.0, 0.0],
                  [1.0, 0.0, 0.0, 0.0]])
    bu = np.array([1, 1, 1, 1, 1.0, 1.0, 2.0, 5.0])
    bl = np.array([-1, -1, -1, -1, -1e30, -1e30, -1e30, -1e30])
    x, status, _ = K.projection_qp(q, A, bu, bl, 1e-12, 200)
    ref = solve_daqp_bounds(np.eye(4), q, A, bu, bl)
    assert status == OPTIMAL
    np.testing.assert_allclose(x, ref.x, atol=1e-12)
    np.testing.assert_allclose(x, [0.5, 0.5, -0.5, 0.0], atol=1e-12)
    # no rows: the box projection of -q
    x, status, it = K.projection_qp(q, np.zeros((0, 4)), bu[:4], bl[:4], 1e-12, 200)
    assert status == OPTIMAL
    np.testing.assert_allclose(x, np.clip(-q, -1, 1), atol=0)


def test_infeasible_problems_are_never_optimal_and_daqp_decides():
    rng = np.random.default_rng(3)
    seen_infeasible = 0
    for _ in range(200):
        k = int(rng.integers(1, 9))
        q, A, bu, bl = _problem(rng, k, int(rng.integers(2, 3 * k + 3)), True)
        n = len(q)
        A[1] = -A[0]  # a^T x <= b and -a^T x <= -b - 0.01: empty
        bu[n + 1] = -bu[n] - 0.01
        x, status, _ = K.projection_qp(q, A, bu, bl, 1e-12, 20 * (n + len(A)) + 50)
        assert status in (INFEASIBLE, ITERATION_LIMIT)
        seen_infeasible += status == INFEASIBLE
        sol = _dense_solve(q, A, bu, bl, compiled=True)  # falls back to daqp
        assert sol.x is None and sol.status == QP_INFEASIBLE
    assert seen_infeasible > 100
    # an empty row that cannot hold
    x, status, _ = K.projection_qp(np.zeros(2), np.zeros((1, 2)), np.array([1, 1, -1.0]),
                                   np.array([-1, -1, -1e30]), 1e-12, 50)
    assert status == INFEASIBLE


def test_an_iteration_limit_falls_back_to_daqp():
    rng = np.random.default_rng(4)
    q, A, bu, bl = _problem(rng, 8, 30, True)
    x, status, it = K.projection_qp(q, A, bu, bl, 1e-12, 2)
    assert status == ITERATION_LIMIT and it == 2
    sol = _dense_solve(q, A, bu, bl, compiled=True)
    ref = solve_daqp_bounds(np.eye(len(q)), q, A, bu, bl)
    assert sol.status == SOLVED  # the compiled solver with its own limit: optimal
    np.testing.assert_allclose(sol.x, ref.x, atol=1e-9)


def _filter_states(n: int, seed: int):
    """Random commands on the paper start, then the team packed toward its centroid."""
    sc = load_scenario("paper", num_robots=n)
    rng = np.random.default_rng(seed)
    x = sc.sample_positions(rng)
    lim = sc.limits
    f = MLCCSTFilter.from_scenario(sc)
    out = []
    for step in range(60):
        if step < 30:
            ang = rng.uniform(0, 2 * np.pi, n)
            u_hat = lim.u_max * np.sqrt(rng.uniform(0, 1, n))[:, None] * np.stack(
                [np.cos(ang), np.sin(ang)], 1)
        else:
            d = x.mean(0) - x
            u_hat = lim.u_max * d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        out.append((x.copy(), u_hat))
        x = x + lim.dt * f(x, u_hat)[0]
    return sc, out


@pytest.mark.parametrize("n", [8, 40])
def test_the_filter_gives_the_same_answer_with_either_solver(n):
    sc, states = _filter_states(n, seed=n)
    daqp = MLCCSTFilter.from_scenario(sc, solver="auto")
    compiled = MLCCSTFilter.from_scenario(sc, solver="compiled")
    reached = 0
    for x, u_hat in states:
        u1, r1 = daqp(x, u_hat)
        u2, r2 = compiled(x, u_hat)
        assert r1.status == r2.status
        np.testing.assert_allclose(u2, u1, atol=1e-9, rtol=0)
        reached += r1.rows_kept > 0
    assert reached > 10  # the QP was really solved, not skipped


def test_solver_compiled_is_a_known_name_and_a_rollout_with_it_is_safe():
    check_solver("compiled")
    assert ShieldParams(solver="compiled").solver == "compiled"
    with pytest.raises(ConfigError, match="not installed"):
        check_solver("no-such-solver")
    res = run_rollout(RolloutConfig(num_robots=8, steps=120, animation=False,
                                    params={"solver": "compiled"}), out_dir=None,
                      progress=False)
    agg = res.summary["aggregates"]
    assert res.summary["shield_params"]["solver"] == "compiled"
    assert agg["collision_steps"] == agg["disconnected_steps"] == agg["fallbacks"] == 0
    assert agg["intervened_steps"] > 0  # the filter (and its QP) acted
