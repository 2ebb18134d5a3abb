"""The v2 task: holdable circle slots, the reward that is the metric, the team term, and the
observation blocks residual and size-independent policies use."""

from __future__ import annotations

import warnings

import numpy as np
import oracles as O
import pytest

import mlccst_env
from mlccst_env import los_coordination_v1
from mlccst_env.agents import TaskPolicy
from mlccst_env.errors import ConfigError
from mlccst_env.scenarios import load_scenario
from mlccst_env.scenarios.builtin import FILE_SCENARIOS
from mlccst_env.world.tasks import (
    SLOT_SLACK,
    assign_targets,
    task_configuration,
    task_configuration_score,
)
from mlccst_env.wrappers import MLCCSTShield

# every built-in scenario and size whose task region admits a holdable configuration:
# ``paper`` from N = 6 (with one robot per circle, N = 4 and 5, no robot on circle 4 can link
# to the rest within 0.95 r_comm: the nearest links of the region are 0.47-0.50 m), ``scale``
# at the sizes RL uses (from N ~ 100 on its strips' task regions are too far apart)
HOLDABLE = [("paper", n) for n in (6, 7, 8, 9, 10, 12, 16, 20, 24, 32, 40, 64)] + \
    [("scale", n) for n in (4, 8, 12, 16, 24, 40, 64, 100)]


@pytest.mark.parametrize("name, n", HOLDABLE)
def test_slots_form_a_configuration_the_team_can_hold(name, n):
    sc = load_scenario(name, n)
    lim = sc.limits
    lo, hi = sc.inner_workspace
    for seed in range(40):
        x0 = sc.sample_positions(np.random.default_rng(seed))
        t = assign_targets(sc, x0)
        config = task_configuration(sc, t)
        assert task_configuration_score(sc, config) == 1, (name, n, seed)
        # the same by the numpy oracle of the LOS graph, at (1 - SLOT_SLACK) r_comm
        assert O.configuration_scores(config, [], np.zeros((1, 0, 2)), sc.groups,
                                      sc.obstacles, (1 - SLOT_SLACK) * lim.r_comm)[0] == 1
        rz = ~(sc.radii[sc.groups] > 0)  # rendezvous robots: packed, collision-free
        assert O.team_min_distance(config[rz]) >= lim.r_safe
        circle = sc.radii[sc.groups] > 0
        r = np.linalg.norm(t - sc.sites[sc.groups], axis=1)
        np.testing.assert_allclose(r[circle], sc.radii[sc.groups][circle], atol=1e-12)
        assert np.all((t >= lo) & (t <= hi))
        if sc.obstacles.num_polygons:
            assert sc.obstacles.distance(t[circle]).min() >= 2 * lim.r_obs


def test_v1s_even_slots_at_n8_are_not_holdable_and_the_search_changes_only_what_it_must():
    sc = load_scenario("paper", 8)
    for seed in range(10):
        x0 = sc.sample_positions(np.random.default_rng(seed))
        even = assign_targets(sc, x0, "even")
        # antipodal pairs exactly r_comm apart
        assert task_configuration_score(sc, task_configuration(sc, even)) > 1
    sc40 = load_scenario("paper", 40)  # holdable as it is: the paper's figures keep their slots
    for seed in range(10):
        x0 = sc40.sample_positions(np.random.default_rng(seed))
        np.testing.assert_array_equal(assign_targets(sc40, x0), assign_targets(sc40, x0, "even"))


@pytest.mark.parametrize("name", FILE_SCENARIOS)
def test_stress_maps_get_valid_slots_though_their_sites_are_too_far_apart(name):
    """The shipped stress maps put their sites farther apart than any layout can link; the
    slots stay on the circles, valid, and the score says how far from held they are."""
    sc = load_scenario(name)
    x0 = sc.sample_positions(np.random.default_rng(0))
    t = assign_targets(sc, x0)
    circle = sc.radii[sc.groups] > 0
    r = np.linalg.norm(t - sc.sites[sc.groups], axis=1)
    np.testing.assert_allclose(r[circle], sc.radii[sc.groups][circle], atol=1e-12)
    assert task_configuration_score(sc, task_configuration(sc, t)) > 1


def test_slot_assignment_refuses_an_unknown_layout():
    sc = load_scenario("paper", 8)
    with pytest.raises(ConfigError, match="slot layout"):
        assign_targets(sc, sc.sample_positions(np.random.default_rng(0)), "antipodal")


def test_configuration_scores_kernel_matches_the_oracle():
    rng = np.random.default_rng(3)
    for name, n in (("paper", 8), ("paper", 16), ("scale", 16)):
        sc = load_scenario(name, n)
        x = sc.sample_positions(rng)
        # the kernel joins the unmoved robots' pairs once: moved rows of one subgroup, of
        # two (unsorted) and none
        mixed = rng.permutation(np.flatnonzero((sc.groups == 0) | (sc.groups == 2)))[:3]
        for rows in (np.flatnonzero(sc.groups == 1), mixed, np.zeros(0, dtype=np.int64)):
            _compare_scores(sc, x, rows, rng)


def _compare_scores(sc, x, rows, rng):
    """configuration_scores of 25 jittered candidates for ``rows`` against the oracle, at
    three link ranges, with and without the early stop."""
    from mlccst_env.geometry import _kernels

    n = len(x)
    cands = x[rows][None] + rng.normal(0, 0.3, size=(25, len(rows), 2))
    args = (np.ascontiguousarray(x), rows.astype(np.int64), np.ascontiguousarray(cands),
            sc.groups.astype(np.int64), sc.num_subgroups, sc.obstacles.kernel_arrays())
    for r_link in (0.3, 0.5, 0.8):
        got = _kernels().configuration_scores(*args, r_link, 0)
        want = O.configuration_scores(x, rows, cands, sc.groups, sc.obstacles, r_link)
        np.testing.assert_array_equal(got, want)
        # stop = 1: scored up to the first 1 (the least score), the rest above any score
        cut = _kernels().configuration_scores(*args, r_link, 1)
        ones = np.flatnonzero(want == 1)
        end = ones[0] + 1 if len(ones) else len(want)
        np.testing.assert_array_equal(cut[:end], want[:end])
        assert np.all(cut[end:] == 2 * n) and want.max() < 2 * n
        assert int(np.argmin(cut)) == int(np.argmin(want))


def test_reward_is_progress_on_the_metric_and_v1_keeps_the_slot_reward():
    """One definition of task distance: the reward's, the infos' and the rollout metric's."""
    from mlccst_env import metrics

    for module, kind in ((mlccst_env, "task"), (los_coordination_v1, "slot")):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            env = module.parallel_env(num_robots=8, max_cycles=20)
        env.reset(seed=1)
        w = env.world
        policy = TaskPolicy(env.scenario)
        total = np.zeros(8)
        d_start = (w.task_distances() if kind == "task" else w.target_distances()).copy()
        for _ in range(20):
            _, rew, _, _, infos = env.step(env.velocity_to_action(policy.team_action(w)))
            total += [rew[a] for a in env.possible_agents]
        d_end = w.task_distances() if kind == "task" else w.target_distances()
        np.testing.assert_allclose(total, (d_start - d_end) / (0.033 * 0.2), atol=1e-9)
        np.testing.assert_array_equal(w.task_distances(),
                                      metrics.task_distances(w.positions, env.scenario))
        assert infos["robot_0"]["task_distance"] == w.task_distances()[0]
        assert w.task_distance() == pytest.approx(w.task_distances().mean(), abs=1e-15)


@pytest.mark.parametrize("scope", ["subgroup", "team"])
def test_team_reward_shares_the_mean_progress(scope):
    kw = {"num_robots": 8, "max_cycles": 10}
    own = mlccst_env.parallel_env(**kw)
    shared = mlccst_env.parallel_env(**kw, team_reward=0.25, team_reward_scope=scope)
    own.reset(seed=4)
    shared.reset(seed=4)
    groups = own.world.groups
    for _ in range(5):
        u = TaskPolicy(own.scenario).team_action(own.world)
        r0 = np.array(list(own.step(own.velocity_to_action(u))[1].values()))
        r1 = np.array(list(shared.step(shared.velocity_to_action(u))[1].values()))
        if scope == "team":
            mean = np.full(8, r0.mean())
        else:
            mean = np.array([r0[groups == g].mean() for g in groups])
        np.testing.assert_allclose(r1, 0.75 * r0 + 0.25 * mean, atol=1e-12)
    with pytest.raises(ConfigError, match="team_reward"):
        mlccst_env.parallel_env(team_reward=1.5)
    with pytest.raises(ConfigError, match="team_reward_scope"):
        mlccst_env.parallel_env(team_reward_scope="everyone")


def test_subgroup_neighbour_blocks_match_the_loop_oracle_and_do_not_grow_with_n():
    from mlccst_env.envs.observation import subgroup_neighbour_features

    rng = np.random.default_rng(0)
    for n in (2, 5, 8, 16):
        x = rng.uniform(0, 1, (n, 2))
        groups = rng.integers(0, 3, n)
        edges = np.array([(i, j) for i in range(n) for j in range(i + 1, n)
                          if rng.random() < 0.4], dtype=np.int64).reshape(-1, 2)
        for k_own, k_other in ((0, 3), (3, 0), (2, 4), (6, 6)):
            got = subgroup_neighbour_features(x, groups, edges, k_own, k_other)
            want = O.subgroup_neighbour_features(x, groups, edges, k_own, k_other)
            for g, w in zip(got, want, strict=True):
                np.testing.assert_allclose(g, w, atol=1e-7)
    dims = {mlccst_env.parallel_env(num_robots=n, neighbours=0, own_neighbours=3,
                                    other_neighbours=3).observation_space("robot_0").shape
            for n in (8, 16, 40)}
    assert dims == {(6 + 4 + 3 * 4 + 5 * 6,)}  # no K-nearest block: the same at every N
    env = mlccst_env.parallel_env(num_robots=16, neighbours=0, own_neighbours=3,
                                  other_neighbours=3)
    obs, _ = env.reset(seed=0)
    v = env.obs_layout.split(obs["robot_5"])
    assert np.all(v["own_neighbours"][:, 3] == 1) and np.all(v["other_neighbours"][:, 3] == 0)
    assert obs["robot_5"] in env.observation_space("robot_5")


def test_scripted_block_is_the_task_policys_command_as_an_action():
    env = MLCCSTShield(mlccst_env.parallel_env(num_robots=8, max_cycles=30, scripted=True,
                                               held_edges=2))
    obs, _ = env.reset(seed=2)
    base = env.unwrapped
    policy = TaskPolicy(base.scenario)
    for _ in range(30):
        want = base.velocity_to_action(policy.team_action(base.world))
        np.testing.assert_allclose(obs["robot_3"][-2:], want["robot_3"], atol=1e-6)
        np.testing.assert_allclose(base.scripted_command, np.stack(list(want.values())),
                                   atol=1e-6)
        obs, *_ = env.step(want)
    assert mlccst_env.parallel_env(num_robots=8).scripted_command is None


def test_cost_counts_collisions_and_disconnections_raw_and_corrections_shielded():
    from mlccst_env.metrics import collided_robots

    raw = mlccst_env.parallel_env(num_robots=8, max_cycles=120)
    _, infos = raw.reset(seed=0)
    assert all(i["cost"] == 0.0 for i in infos.values())  # a valid start
    rng = np.random.default_rng(0)
    seen = 0.0
    for _ in range(120):
        _, _, _, _, infos = raw.step({a: rng.uniform(-1, 1, 2) for a in raw.agents})
        w = raw.world
        c = w.connectivity()
        hit = collided_robots(w.bodies, raw.scenario.obstacles, raw.limits)
        for i, a in enumerate(raw.possible_agents):
            cut = not (c.connected and c.subgroup_connected[w.groups[i]])
            assert infos[a]["cost"] == float(hit[i]) + float(cut)
        seen += sum(i["cost"] for i in infos.values())
    assert seen > 0  # random commands collide and disconnect
    sh = MLCCSTShield(mlccst_env.parallel_env(num_robots=8, max_cycles=60))
    _, infos = sh.reset(seed=0)
    assert infos["robot_0"]["cost"] == 0.0
    corrected = 0
    for _ in range(60):
        _, _, _, _, infos = sh.step({a: rng.uniform(-1, 1, 2) for a in sh.agents})
        for a in sh.possible_agents:
            assert infos[a]["cost"] == float(infos[a]["shield_corrected"])
        corrected += sum(i["shield_corrected"] for i in infos.values())
    assert corrected > 0


def test_render_takes_and_checks_a_mode_argument():
    pytest.importorskip("matplotlib")
    env = MLCCSTShield(mlccst_env.parallel_env(num_robots=4, max_cycles=5))
    env.reset(seed=0)
    frame = env.render("rgb_array")  # RLlib's call shape, on an env built without a mode
    assert frame.shape == (420, 640, 3) and frame.dtype == np.uint8
    with pytest.raises(ConfigError, match="render mode must be one of"):
        env.render("ascii")
    env.close()


def test_regions_too_far_apart_keep_the_even_slots_without_a_search():
    """scale at N = 256: the strips' circles are 1.2 m apart with radius 0.3, so no layout
    links them; the necessary test says so and the even layout is kept."""
    from mlccst_env.world import tasks as T

    sc = load_scenario("scale", 256)
    x0 = sc.sample_positions(np.random.default_rng(0))
    even = assign_targets(sc, x0, "even")
    assert not T._regions_linkable(sc, T.task_configuration(sc, even),
                                   (1 - SLOT_SLACK) * sc.limits.r_comm)
    np.testing.assert_array_equal(assign_targets(sc, x0), even)
    paper = load_scenario("paper", 8)
    x0 = paper.sample_positions(np.random.default_rng(0))
    assert T._regions_linkable(paper, T.task_configuration(paper, assign_targets(paper, x0)),
                               (1 - SLOT_SLACK) * paper.limits.r_comm)


def _candidates_oracle(site, radius, n, phi0, r_link):
    """The candidate slot sets, each built in full (world.tasks before its pattern cache)."""
    import math

    from mlccst_env.world.tasks import _CHORDS, _ROTATIONS, _SHARES, _TURN

    full = 2 * np.pi / n
    turns = phi0 + _ROTATIONS * _TURN
    keep = np.abs(_ROTATIONS) * _TURN <= full / 2 + 1e-12
    sets = [turns[keep][:, None] + full * np.arange(n)]
    if n >= 2:
        steps = [2 * math.asin(c * r_link / (2 * radius)) for c in _CHORDS
                 if c * r_link < 2 * radius]
        steps = [s for s in steps if s < full] + [f * full for f in _SHARES]
        for step in steps:
            sets.append(turns[:, None] + (np.arange(n) - (n - 1) / 2) * step)
    phi = np.concatenate(sets)
    return site + radius * np.stack([np.cos(phi), np.sin(phi)], axis=-1)


def test_candidate_slot_sets_are_built_in_full_bit_for_bit():
    """_candidates adds phi0's rotations to a pattern kept per (n, radius, link): the same
    sets, to the last bit, as building each set in full."""
    from mlccst_env.world.tasks import _candidates

    rng = np.random.default_rng(8)
    for n in (1, 2, 3, 5, 12):
        for radius in (0.2, 0.45, 1.3):
            for phi0 in rng.uniform(-np.pi, np.pi, 3):
                site = rng.uniform(-1, 1, 2)
                got = _candidates(site, radius, n, phi0, 0.475)
                np.testing.assert_array_equal(got, _candidates_oracle(site, radius, n, phi0,
                                                                      0.475))
