"""Metrics against brute force."""

import numpy as np
import pytest

from mlccst_env import graph, metrics
from mlccst_env.errors import InputError
from mlccst_env.scenarios import load_scenario


def test_min_robot_distance_brute_force():
    rng = np.random.default_rng(0)
    for n in (2, 5, 60):
        x = rng.uniform(-1, 1, (n, 2))
        d = np.linalg.norm(x[:, None] - x[None], axis=2)
        d[np.diag_indices(n)] = np.inf
        assert metrics.min_robot_distance(x) == pytest.approx(d.min())
    assert metrics.min_robot_distance(np.zeros((1, 2))) == np.inf


def test_obstacle_distance_and_task_distance():
    sc = load_scenario("paper")
    x = sc.sample_positions(np.random.default_rng(0))
    assert metrics.min_obstacle_distance(x, sc.obstacles) == pytest.approx(
        sc.obstacles.distance(x).min())
    d = metrics.task_distances(x, sc)
    g = sc.groups
    want = np.abs(np.linalg.norm(x - sc.sites[g], axis=1) - sc.radii[g])
    assert np.allclose(d, want)
    per = metrics.task_distance(x, sc, per_subgroup=True)
    assert per.shape == (4,)
    assert np.allclose(per, [want[g == k].mean() for k in range(4)])
    assert metrics.task_distance(x, sc) == pytest.approx(want.mean())
    # on the circle the circle distance is zero
    y = x.copy()
    y[g == 1] = sc.sites[1] + [sc.radii[1], 0.0]
    assert np.allclose(metrics.task_distances(y, sc)[g == 1], 0.0)


def test_lambda2_and_perturbation():
    sc = load_scenario("paper")
    x = sc.sample_positions(np.random.default_rng(0))
    e = graph.los_edges(x, sc.obstacles, 0.5)
    assert metrics.lambda2(x, sc.obstacles, 0.5) == graph.algebraic_connectivity(40, e) > 0
    far = np.array([[-1.5, 0.0], [1.5, 0.0]])
    assert metrics.lambda2(far, sc.obstacles, 0.5) == 0.0
    assert metrics.subgroup_lambda2(x, sc.groups, sc.obstacles, 0.5).min() > 0
    u = np.ones((4, 2))
    assert metrics.control_perturbation(u, np.zeros((4, 2))) == pytest.approx(2.0)
    with pytest.raises(InputError, match="u_hat"):
        metrics.control_perturbation(u, np.zeros((3, 2)))
