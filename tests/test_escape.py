"""The deadlock-aware scripted controller (``agents/escape.py``): its parts against plain
numpy / brute force, the plain law kept bit for bit until a stall, an escape started by a
stall, and a team the shield deadlocks under the plain policy getting home with it."""

from __future__ import annotations

import numpy as np
import oracles as O
import pytest

import mlccst_env
from mlccst_env.agents import EscapePolicy, TaskPolicy
from mlccst_env.agents.escape import chain_parents, nearest_slots
from mlccst_env.errors import ConfigError
from mlccst_env.wrappers import MLCCSTShield


@pytest.mark.parametrize("seed", range(20))
def test_nearest_slots_lie_on_the_circle_in_order_and_keep_the_gap(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 7))
    site, radius, gap = rng.normal(size=2), rng.uniform(0.1, 0.5), rng.uniform(0.0, 0.4)
    x = site + rng.normal(scale=0.6, size=(n, 2))
    slots = nearest_slots(x, site, radius, gap)
    assert np.allclose(np.linalg.norm(slots - site, axis=1), radius)
    step = 2 * np.arcsin(min(gap / (2 * radius), 1.0))
    chords = np.linalg.norm(slots[:, None] - slots[None], axis=2)[np.triu_indices(n, 1)]
    if n * step < 2 * np.pi:  # they fit: every pair at least the gap apart
        assert np.all(chords >= gap - 1e-7)
    else:  # the even spread
        assert np.allclose(np.sort(chords)[:n], 2 * radius * np.sin(np.pi / n))
    ang = lambda p: np.arctan2(*(p - site).T[::-1])  # noqa: E731
    order = np.argsort(ang(x), kind="stable")
    a = np.mod(ang(slots)[order] - ang(slots)[order[0]] + 1e-9, 2 * np.pi)
    assert np.all(np.diff(a) > 0)  # the robots' cyclic order around the site is kept


def test_nearest_slots_are_the_radial_projections_when_far_enough_apart():
    site = np.array([0.5, -0.2])
    phi = np.array([0.1, 2.0, 4.0])
    x = site + np.stack([np.cos(phi), np.sin(phi)], axis=1) * np.array([[0.9], [0.1], [0.4]])
    slots = nearest_slots(x, site, 0.25, 0.2)
    assert np.allclose(slots, site + 0.25 * np.stack([np.cos(phi), np.sin(phi)], axis=1))


def _bfs_depth(n, edges, groups, leader):
    adj = {i: set() for i in range(n)}
    for i, j in edges:
        if groups[i] == groups[j]:
            adj[i].add(j)
            adj[j].add(i)
    depth = {}
    frontier = sorted(set(leader.tolist()))
    for d in range(n + 1):
        for i in frontier:
            depth.setdefault(i, d)
        frontier = sorted({j for i in frontier for j in adj[i] if j not in depth})
    return adj, depth


@pytest.mark.parametrize("seed", range(10))
def test_chain_parents_is_a_breadth_first_tree_toward_each_leader(seed):
    rng = np.random.default_rng(seed)
    n = 12
    groups = rng.integers(0, 3, n)
    edges = np.array([(i, j) for i in range(n) for j in range(i + 1, n)
                      if rng.random() < 0.3], dtype=np.int64).reshape(-1, 2)
    lead_of = {g: int(rng.choice(np.flatnonzero(groups == g))) for g in set(groups.tolist())}
    leader = np.array([lead_of[g] for g in groups.tolist()])
    parent = chain_parents(edges, groups, leader)
    adj, depth = _bfs_depth(n, edges.tolist(), groups, leader)
    for i in range(n):
        if i == leader[i] or i not in depth:
            assert parent[i] == leader[i]
        else:  # one step closer to the leader, over an edge of the own subgroup
            assert parent[i] in adj[i] and depth[int(parent[i])] == depth[i] - 1


def _scipy_chain_parents(edges, groups, leader):
    """The scipy search ``chain_parents`` ran before its kernel (the oracle)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order

    n = len(groups)
    e = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    e = e[groups[e[:, 0]] == groups[e[:, 1]]]
    heads = np.unique(leader)
    rows = np.concatenate([e[:, 0], e[:, 1], np.full(len(heads), n)])
    cols = np.concatenate([e[:, 1], e[:, 0], heads])
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n + 1, n + 1)).tocsr()
    _, pred = breadth_first_order(graph, n, directed=True, return_predecessors=True)
    pred = pred[:n]
    return np.where((pred < 0) | (pred == n), leader, pred).astype(np.int64)


@pytest.mark.parametrize("seed", range(30))
def test_chain_parents_are_scipys_breadth_first_parents(seed):
    """The compiled search picks the parents scipy's did (ties among equally near parents
    by neighbour index), on graphs with shuffled edge lists, unreached robots and one
    leader for the whole team."""
    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(2, 40))
    groups = rng.integers(0, 1 if seed % 5 == 0 else 4, n)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if rng.random() < 0.15]
    edges = np.array(pairs, dtype=np.int64).reshape(-1, 2)[rng.permutation(len(pairs))]
    lead_of = {g: int(rng.choice(np.flatnonzero(groups == g))) for g in set(groups.tolist())}
    leader = np.array([lead_of[g] for g in groups.tolist()])
    np.testing.assert_array_equal(chain_parents(edges, groups, leader),
                                  _scipy_chain_parents(edges, groups, leader))


def _numpy_relax(a, step):
    """The numpy relaxation ``nearest_slots`` ran before its kernel (the oracle)."""
    n = len(a)
    wrap = np.where(np.arange(n) == n - 1, 2 * np.pi, 0.0)
    for _ in range(200):
        short = np.maximum(step - (np.roll(a, -1) + wrap - a), 0.0)
        if not short.any():
            break
        push = 0.5 * short + 1e-12
        a = a - push + np.roll(push, 1)
    return a


@pytest.mark.parametrize("seed", range(20))
def test_slot_relaxation_is_the_numpy_loop_bit_for_bit(seed):
    from mlccst_env import kernels as K

    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 12))
    a = np.sort(rng.uniform(-np.pi, np.pi, n))
    if seed % 4 == 0:
        a[: n // 2] = a[0]  # coincident robots
    step = float(rng.uniform(0.05, 0.9 * 2 * np.pi / n))
    np.testing.assert_array_equal(K.relax_angles(a, step, 200), _numpy_relax(a, step))


def _team(seed, n=8, scenario="paper"):
    env = MLCCSTShield(mlccst_env.parallel_env(scenario=scenario, num_robots=n,
                                               max_cycles=1500))
    env.reset(seed=seed)
    return env, env.unwrapped


@pytest.mark.parametrize("name", ["paper", "concave", "random:3"])
def test_chain_targets_are_the_numpy_form_bit_for_bit(name):
    """kernels.chain_targets (EscapePolicy._targets and the batched controllers) against the
    numpy form it replaced (tests/oracles.py), every mode, on random chains and states; and
    the escape modes' codes are the kernel's."""
    from mlccst_env import kernels as K
    from mlccst_env.agents.escape import ESCAPE_MODES, _hub
    from mlccst_env.kernels.nominal import MODES
    from mlccst_env.scenarios import load_scenario
    from mlccst_env.world import World

    assert ESCAPE_MODES == MODES
    sc = load_scenario(name, num_robots=12)
    w = World.from_scenario(sc, np.random.default_rng(0))
    rng = np.random.default_rng(7)
    hub = _hub(sc)
    for step in range(30):
        x = w.positions + rng.normal(0, 0.1, w.positions.shape)
        wk = World(sc, x, w.headings, check=False)
        edges = np.ascontiguousarray(wk.los_edges(), dtype=np.int64)
        d = wk.task_distances()
        chain = rng.random(12) < 0.6
        base = w.targets + rng.normal(0, 0.05, w.targets.shape)
        off = rng.normal(0, 0.2, (12, 2))
        for code, mode in enumerate(ESCAPE_MODES):
            got = K.chain_targets(x, d, wk.groups, sc.num_subgroups, chain, base,
                                  np.int64(code), hub, off, edges)
            want = O.escape_chain_targets(x, d, wk.groups, sc.num_subgroups, chain, base, mode,
                                          hub, off, edges)
            assert np.array_equal(got, want), (step, mode)


def test_the_plain_law_bit_for_bit_until_the_first_escape():
    env, base = _team(1000)
    escape, plain = EscapePolicy(base.scenario), TaskPolicy(base.scenario)
    steps = 0
    while not escape.escapes:
        u = escape.team_action(base.world)
        if escape.escapes:
            break
        assert np.array_equal(u, plain.team_action(base.world))
        env.step(base.velocity_to_action(u))
        steps += 1
    assert steps > escape.window  # a stall is measured over a whole window first
    assert escape.escaping and not np.array_equal(u, plain.team_action(base.world))


def test_a_stall_starts_an_escape_with_slots_on_the_circles():
    """A world that does not move has stalled after one window: the next plan is an
    escape's, every circle robot's kept slot is on its circle, the far robots move."""
    _, base = _team(3)
    w, sc = base.world, base.scenario
    policy = EscapePolicy(sc, window=10)
    for _ in range(10):
        policy.plan(w)
        assert not policy.escaping
    targets, waypoints = policy.plan(w)
    assert policy.escaping and policy.escapes == 1
    circle = sc.radii[w.groups] > 0
    r = np.linalg.norm(policy._slots - sc.sites[w.groups], axis=1)
    assert np.allclose(r[circle], sc.radii[w.groups][circle])
    assert not np.array_equal(targets, w.targets) and waypoints.shape == (8, 2)
    for _ in range(policy.duration - 1):
        policy.plan(w)
    policy.plan(w)
    assert not policy.escaping  # the escape's steps are over; the clock restarts
    base.reset(seed=4)  # a new world: a new episode
    policy.plan(base.world)
    assert policy.escapes == 0 and policy._slots is None


def test_bad_settings_are_named():
    sc = mlccst_env.parallel_env(num_robots=8).scenario
    with pytest.raises(ConfigError, match="mode"):
        EscapePolicy(sc, mode="jump")
    with pytest.raises(ConfigError, match="window"):
        EscapePolicy(sc, window=0)
    with pytest.raises(ConfigError, match="slot_choice"):
        EscapePolicy(sc, slot_choice="far")
    assert EscapePolicy(sc, mode="follow,team").modes == ("follow", "team")


@pytest.mark.expensive
def test_a_team_the_plain_policy_leaves_deadlocked_gets_home():
    """Selection seed 1002 at N = 8: the plain team stalls 0.43 m away (the rendezvous pair
    split round the door column as the team's only relay); the escape takes every robot
    into its region, safely."""
    from mlccst_env.experiments import RolloutConfig, run_rollout

    out = {}
    for policy in ("scripted", "escape"):
        res = run_rollout(RolloutConfig(num_robots=8, seed=1002, policy=policy,
                                        animation=False), progress=False)
        out[policy] = res.summary["aggregates"]
    assert out["scripted"]["team_success"] is False
    assert out["escape"]["team_success"] is True
    assert out["escape"]["first_success_step"] <= 1500
    for key in ("collision_steps", "disconnected_steps", "fallbacks"):
        assert out["escape"][key] == 0


def test_rollout_policy_escape_from_the_command_line_and_its_rerun(tmp_path, capsys):
    import json

    from mlccst_env.cli import main

    out = tmp_path / "r"
    assert main(["rollout", "--num-robots", "8", "--steps", "80", "--seed", "1000",
                 "--policy", "escape", "--no-animation", "--quiet", "--out", str(out)]) == 0
    assert "mlccst, escape" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["policy"] == "escape"
    again = tmp_path / "again"
    assert main(["rollout", "--config", str(out / "summary.json"), "--quiet",
                 "--out", str(again)]) == 0
    rerun = json.loads((again / "summary.json").read_text())
    assert rerun["aggregates"]["final_task_distance"] == \
        summary["aggregates"]["final_task_distance"]
    with pytest.raises(SystemExit) as bad:
        main(["rollout", "--policy", "smart", "--out", str(tmp_path / "x")])
    assert bad.value.code == 2 and "'escape'" in capsys.readouterr().err


def test_eval_against_both_scripted_baselines():
    """``mlccst eval --baselines scripted escape``: each baseline's rows under its own
    name, a paired comparison with each, ``stats`` the first one's."""
    from pathlib import Path

    from mlccst_env.training.evaluate import evaluate, format_table

    model = Path(__file__).parents[1] / "models" / "ppo_mlccst_n8"
    res = evaluate(model, seeds=[1000, 1001], horizons=[90], animation=False, progress=False,
                   baselines=("escape", "scripted"))
    assert {r["policy"] for r in res["per_seed"]} == {"trained", "scripted", "escape"}
    assert list(res["comparisons"]) == ["escape", "scripted"]
    assert res["stats"] is res["comparisons"]["escape"]
    for name, stats in res["comparisons"].items():
        s = stats[90]["final_task_distance"]
        rows = {r["seed"]: r["final_task_distance"] for r in res["per_seed"]
                if r["policy"] == name}
        assert s[name] == s["baseline"] == pytest.approx(np.mean(list(rows.values())))
    table = format_table(res)
    assert "learned - escape" in table and "learned - scripted" in table
    with pytest.raises(ConfigError, match="baselines"):
        evaluate(model, seeds=[1000], horizons=[5], baselines=("plain",))


def test_a_baseline_ignores_the_trained_policys_action_options():
    """policy_rows: the scripted baselines run in the env without the options that change
    how an action is applied (hold_in_region, the escape nominal, sub-goal actions), which
    would replace their own commands; the trained policy's observation options are harmless
    to them and stay."""
    from mlccst_env.experiments import RolloutConfig
    from mlccst_env.training.evaluate import policy_rows

    base = RolloutConfig(num_robots=8, steps=120)
    plain = policy_rows(base, [1002], {"scripted": None}, [120], progress=False)
    options = {"hold_in_region": True, "hold_fade": 0.1, "hold_escape": True,
               "nominal": "escape", "scripted": True, "held_edges": 3, "time_left": True}
    with_options = policy_rows(base, [1002], {"scripted": None}, [120], progress=False,
                               env_options=options)
    assert plain == with_options
    sub = policy_rows(base, [1002], {"scripted": None}, [120], progress=False,
                      env_options={"action_mode": "subgoal", "subgoal_range": 0.25})
    assert sub == plain
