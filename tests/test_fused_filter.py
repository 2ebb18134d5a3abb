"""The filter's compiled fast path (``shield/fast.py``, ``kernels/fused_filter.py``) and its daqp
bridge (``kernels/daqp_bridge.py``) against the Python path, bit for bit.

Every state is filtered twice, by a filter with its fast path and by the same filter with
``fast_path = None`` (every stage in Python); the answers, every figure of the reports and the
filters' state afterwards (the ``fixed`` tree, the warm start) must be identical. States come
from shielded rollouts of every method (scripted, adversarial and random commands), packed
clusters, unsafe starts and QPs the fast path cannot solve; the calls that leave the common
case must reach the Python path (``slow_calls``) and still agree.
"""

from __future__ import annotations

import numpy as np
import pytest

import mlccst_env
from mlccst_env import kernels as K
from mlccst_env.agents import TaskPolicy
from mlccst_env.agents.stress import RandomHeadingPolicy, ScatterPolicy, TowardObstaclesPolicy
from mlccst_env.scenarios import load_scenario
from mlccst_env.shield import MLCCSTFilter
from mlccst_env.wrappers import MLCCSTShield

_FIELDS = ("status", "rows_total", "rows_kept", "row_counts", "deviation", "intervened",
           "spans_team", "num_candidates", "num_penalised", "backtracks", "message",
           "solver_failures")
_ARRAYS = ("edges", "broken_edges", "deviation_per_robot", "corrected", "spans_subgroups",
           "unsafe_pairs", "unsafe_obstacle", "unsafe_wall")


def assert_same_call(fast: MLCCSTFilter, slow: MLCCSTFilter, x, u_hat, headings=None) -> None:
    """One state through both filters: identical u, report and filter state."""
    uf, rf = fast.filter_checked(x, u_hat, headings)
    us, rs = slow.filter_checked(x, u_hat, headings)
    assert uf.dtype == us.dtype and np.array_equal(uf, us), (rf.status, rs.status)
    for name in _FIELDS:
        assert getattr(rf, name) == getattr(rs, name), name
    for name in _ARRAYS:
        a, b = getattr(rf, name), getattr(rs, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    assert np.array_equal(fast._last_u, slow._last_u)
    assert (fast._fixed_tree is None) == (slow._fixed_tree is None)
    if fast._fixed_tree is not None:
        assert np.array_equal(fast._fixed_tree, slow._fixed_tree)


def pair(scenario, method: str, **kw) -> tuple[MLCCSTFilter, MLCCSTFilter]:
    fast = MLCCSTFilter.from_scenario(scenario, method=method, **kw)
    slow = MLCCSTFilter.from_scenario(scenario, method=method, **kw)
    slow.fast_path = None
    assert fast.fast_path is not None
    return fast, slow


def rollout_states(method: str, policy: str, n: int, steps: int, seed: int, **kw):
    """(scenario, [(x, u_hat, headings)]) along a shielded rollout of the paper scenario
    (``kw``: the env's and filter's options, e.g. ``dynamics="unicycle"``)."""
    env = MLCCSTShield(mlccst_env.parallel_env(scenario="paper", num_robots=n, **kw),
                       method=method)
    env.reset(seed=seed)
    base = env.unwrapped
    pol = {"scripted": lambda: TaskPolicy(base.scenario),
           "obstacles": lambda: TowardObstaclesPolicy(base.scenario),
           "scatter": lambda: ScatterPolicy(base.scenario),
           "random": lambda: RandomHeadingPolicy(base.scenario, seed=seed)}[policy]()
    out = []
    for _ in range(steps):
        if not env.agents:
            break
        u_hat = np.ascontiguousarray(pol.team_action(base.world), dtype=np.float64)
        out.append((base.world.positions.copy(), u_hat, base.world.headings.copy()))
        env.step(base.velocity_to_action(u_hat))
    return base.scenario, out


@pytest.mark.parametrize("method", ["mlccst", "fixed", "mccst"])
@pytest.mark.parametrize("policy", ["scripted", "obstacles", "scatter", "random"])
def test_fast_path_is_the_python_path_along_rollouts(method, policy):
    sc, states = rollout_states(method, policy, 8, 120, seed=3)
    fast, slow = pair(sc, method)
    for x, u_hat, _ in states:
        assert_same_call(fast, slow, x, u_hat)
    assert sum(fast.fast_path.slow_calls.values()) < len(states)  # mostly compiled


@pytest.mark.parametrize("method", ["mlccst", "fixed", "mccst"])
@pytest.mark.parametrize("policy", ["scripted", "obstacles", "random"])
@pytest.mark.parametrize("rows", ["body", "body_direct"])
def test_unicycle_fast_path_is_the_python_path_along_rollouts(method, policy, rows):
    """Unicycle bodies: the body map, the sliding target (``"body"``) and the check of the
    bodies' motion compiled, the same bits as the Python stages."""
    sc, states = rollout_states(method, policy, 8, 120, seed=4, dynamics="unicycle")
    fast, slow = pair(sc, method, dynamics="unicycle", unicycle_rows=rows)
    intervened = 0
    for x, u_hat, th in states:
        assert_same_call(fast, slow, x, u_hat, th)
        intervened += slow.filter_checked(x, u_hat, th)[1].intervened
    assert sum(fast.fast_path.slow_calls.values()) < len(states) / 2  # mostly compiled
    assert intervened > 0


@pytest.mark.parametrize("speed_limit", ["polygon", "box"])
def test_fast_path_on_random_commands_and_packed_clusters(speed_limit):
    sc = load_scenario("paper", num_robots=16)
    rng = np.random.default_rng(11)
    lim = sc.limits
    fast, slow = pair(sc, "mlccst", speed_limit=speed_limit)
    x = sc.sample_positions(rng)
    intervened = 0
    for step in range(400):
        if step < 200:  # pull toward the centroid: a packed cluster
            d = x.mean(0) - x
            u_hat = lim.u_max * d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        else:  # then full-speed random headings from the packed state
            ang = rng.uniform(0, 2 * np.pi, len(x))
            u_hat = lim.u_max * np.stack([np.cos(ang), np.sin(ang)], 1)
        u_hat = np.ascontiguousarray(u_hat)
        assert_same_call(fast, slow, x, u_hat)
        intervened += fast.filter_checked(x, u_hat)[1].intervened
        x = x + lim.dt * slow._last_u.reshape(-1, 2)
    assert intervened > 200  # the states are ones the filter has to work on


def test_unsafe_states_take_the_python_path():
    sc = load_scenario("paper", num_robots=8)
    fast, slow = pair(sc, "mlccst")
    x = sc.sample_positions(np.random.default_rng(0))
    x[1] = x[0] + [0.01, 0.0]  # closer than r_safe
    u_hat = np.ascontiguousarray(np.random.default_rng(1).uniform(-0.1, 0.1, x.shape))
    assert_same_call(fast, slow, x, u_hat)
    assert fast.fast_path.slow_calls == {"unsafe state": 1}
    _, rep = fast.filter_checked(x, u_hat)
    assert rep.status == "recovering" and len(rep.unsafe_pairs) == 1


@pytest.mark.parametrize("switch, reason", [(12, "working-set QP not solved"),
                                            (7, "block beyond daqp's size")])
def test_qps_the_fast_path_cannot_solve_take_the_python_path(switch, reason):
    """With the daqp bridge switched off (ip[12]) or daqp limited to two variables (ip[7]),
    every call that needs a QP goes to Python and still agrees."""
    sc, states = rollout_states("mlccst", "scripted", 8, 60, seed=5)
    fast, slow = pair(sc, "mlccst")
    ip = fast.fast_path.args[3]
    assert K.fused_filter.IP_FIELDS[switch] in ("bridge_ok", "max_daqp_vars")
    ip[switch] = 0 if switch == 12 else 2
    for x, u_hat, _ in states:
        assert_same_call(fast, slow, x, u_hat)
    assert fast.fast_path.slow_calls.get(reason, 0) > 0


def test_compiled_solver_fast_path_is_its_python_path():
    sc, states = rollout_states("mlccst", "scatter", 8, 80, seed=2)
    fast, slow = pair(sc, "mlccst", solver="compiled")
    for x, u_hat, _ in states:
        assert_same_call(fast, slow, x, u_hat)


def test_configurations_without_a_fast_path():
    sc = load_scenario("paper", num_robots=8)
    assert MLCCSTFilter.from_scenario(sc, method="mlccst", dynamics="unicycle",
                                      unicycle_rows="inflate").fast_path is None
    assert MLCCSTFilter.from_scenario(sc, method="none").fast_path is None
    assert MLCCSTFilter.from_scenario(sc, method="mlccst", prune=False).fast_path is None
    assert MLCCSTFilter.from_scenario(sc, method="mlccst", verify=False).fast_path is None


def test_daqp_bridge_is_daqp_bit_for_bit():
    """The C call from compiled code against ``daqp.solve`` on random QPs of the filter's
    kind (H = I, simple bounds; feasible and infeasible), beyond the first-use self-test."""
    import daqp

    assert K.daqp_bridge_ready()
    settings = K.daqp_settings()
    rng = np.random.default_rng(99)
    flags = set()
    for _ in range(500):
        n, m = int(rng.integers(1, 25)), int(rng.integers(0, 40))
        f, A = rng.normal(size=n), rng.normal(size=(m, n))
        bound = rng.uniform(0.05, 1.0)
        bu = np.concatenate([np.full(n, bound), rng.normal(size=m)])
        bl = np.concatenate([np.full(n, -bound), np.full(m, -1e30)])
        x1, _, e1, _ = daqp.solve(np.eye(n), f, A, bu.copy(), bl.copy(),
                                  np.zeros(n + m, dtype=np.intc), primal_tol=1e-10,
                                  iter_limit=5000)
        x2, e2 = K.daqp_solve(np.eye(n), f, A, bu.copy(), bl.copy(), settings)
        assert e1 == e2
        if e1 > 0:
            assert np.array_equal(x1, x2)
        flags.add(int(e1))
    assert 1 in flags and -1 in flags  # both optimal and infeasible problems were compared


@pytest.mark.parametrize("method", ["mlccst", "fixed", "mccst"])
def test_an_infeasible_qp_takes_the_python_path_and_its_fallback(method):
    """Subgroup 0's only edge (0, 4) is at the range limit, so its range row asks the two to
    approach, and subgroup 1's robots packed at r_safe in between forbid it: the QP as posed
    (and held) is infeasible; the fast path hands the call to Python, which relaxes it."""
    from mlccst_env.geometry import Obstacles
    from mlccst_env.world import WorldLimits

    gap = 0.1 + 1e-5
    x = np.array([[k * gap, 0.0] for k in range(5)])
    groups = np.array([0, 1, 1, 1, 0])
    lim = WorldLimits(r_comm=4 * gap + 1e-6, r_safe=0.1)
    fast = MLCCSTFilter(Obstacles.empty(), groups, limits=lim, method=method)
    slow = MLCCSTFilter(Obstacles.empty(), groups, limits=lim, method=method)
    slow.fast_path = None
    u_hat = np.zeros((5, 2))
    u_hat[0, 0], u_hat[4, 0] = -0.1, 0.1
    assert_same_call(fast, slow, x, u_hat)
    _, rep = fast.filter_checked(x, u_hat)
    assert rep.status == "relaxed" and rep.message.startswith("QP infeasible")
    assert [0, 4] in rep.edges.tolist()
    assert fast.fast_path.slow_calls == {"working-set QP not solved": 2}


_BROKEN_DAQP = """
import json, sys, warnings
import daqp
real = daqp.solve
def broken(*args, **kwargs):
    if sys.argv[1] == "raise":
        raise RuntimeError("daqp is broken")
    return real(*args, **kwargs)[:2]  # an answer of another shape
daqp.solve = broken  # before the first filter of the process is built
import mlccst_env
from mlccst_env.agents import TaskPolicy
from mlccst_env.wrappers import MLCCSTShield
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    env = MLCCSTShield(mlccst_env.parallel_env(scenario="paper", num_robots=8))
    env.reset(seed=0)
    policy = TaskPolicy(env.unwrapped.scenario)
    fallbacks = 0
    for _ in range(40):
        u = policy.team_action(env.unwrapped.world)
        _, _, _, _, infos = env.step(env.unwrapped.velocity_to_action(u))
        fallbacks += bool(infos["robot_0"]["shield_fallback"])
mine = [str(w.message) for w in caught if "daqp" in str(w.message)]
print(json.dumps({"warnings": mine, "fallbacks": fallbacks, "stats": env.stats.as_dict()}))
"""


@pytest.mark.parametrize(("mode", "reason"), [("raise", "RuntimeError: daqp is broken"),
                                              ("shape", "ValueError")])
def test_a_broken_daqp_turns_the_bridge_off_and_the_env_still_steps(mode, reason):
    """``daqp.solve`` raising, or answering in another shape, before the first filter is
    built: the bridge's self-test turns it off with one warning naming the reason, and a
    shielded env steps; the QPs daqp cannot solve are reported fallbacks, nothing raises."""
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _BROKEN_DAQP, mode], capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert len(res["warnings"]) == 1, res["warnings"]
    assert "bridge is off" in res["warnings"][0] and reason in res["warnings"][0]
    assert res["stats"]["steps"] == 40
    assert res["fallbacks"] > 0 and res["stats"]["solver_failures"] > 0
    assert res["stats"]["collisions"] == 0
