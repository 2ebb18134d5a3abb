"""Exact geometry against brute force (dense sampling) on random polygons and segments."""

import numpy as np
import pytest

from mlccst_env.errors import ScenarioError
from mlccst_env.geometry import Obstacles, box, point_segment_distance
from mlccst_env.graph import algebraic_connectivity, is_connected, laplacian, los_edges


def random_star_polygon(rng, center, n=7):
    """A simple (star-shaped) polygon with n vertices around center."""
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    rad = rng.uniform(0.2, 0.6, n)
    return center + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)


def dense_occluded(obs, p, q, m=4000):
    t = np.linspace(0, 1, m)[:, None]
    pts = p[None] * (1 - t) + q[None] * t
    return bool(obs.contains(pts).any())


@pytest.mark.parametrize("seed", range(6))
def test_occlusion_matches_dense_sampling(seed):
    rng = np.random.default_rng(seed)
    obs = Obstacles.from_polygons(
        [random_star_polygon(rng, c) for c in rng.uniform(-1, 1, (3, 2))]
    )
    p = rng.uniform(-1.5, 1.5, (150, 2))
    q = rng.uniform(-1.5, 1.5, (150, 2))
    exact = obs.segments_occluded(p, q)
    clearance = obs.segment_clearance(p, q)
    dense = np.array([dense_occluded(obs, a, b) for a, b in zip(p, q, strict=True)])
    # dense sampling can miss a crossing thinner than its step: only then may they disagree
    step = np.linalg.norm(q - p, axis=1) / 4000
    agree = (exact == dense) | (exact & ~dense & (clearance == 0) & (step > 0))
    assert exact.any() and (~exact).any()
    assert np.mean(exact == dense) > 0.97
    assert agree.all()
    # a clear segment's clearance is positive, an occluded one's is 0
    assert np.all(clearance[~exact] > 0) and np.all(clearance[exact] == 0)


def test_distance_matches_brute_force():
    rng = np.random.default_rng(3)
    poly = random_star_polygon(rng, np.zeros(2), 9)
    obs = Obstacles.from_polygons([poly])
    x = rng.uniform(-1, 1, (300, 2))
    b = obs.sample_boundary(1e-4)
    brute = np.min(np.linalg.norm(x[:, None] - b[None], axis=2), axis=1)
    d = obs.distance(x)
    inside = obs.contains(x)
    assert inside.any() and (~inside).any()
    np.testing.assert_allclose(d[~inside], brute[~inside], atol=1e-4)
    assert np.all(d[inside] == 0)


def test_boundary_samples_cover_every_edge_at_spacing():
    obs = Obstacles.from_polygons([box([0, 0], [1, 0.3]), [[2, 0], [3, 0], [2.5, 0.7]]])
    s = obs.sample_boundary(0.07)
    assert all(any(np.allclose(v, t) for t in s) for v in obs.vertices)  # vertices are samples
    # every boundary point is within spacing/2 of a sample
    b = obs.sample_boundary(0.001)
    gap = np.min(np.linalg.norm(b[:, None] - s[None], axis=2), axis=1)
    assert gap.max() <= 0.035 + 1e-9


def test_point_segment_distance_endpoints_and_interior():
    a, b = np.array([0.0, 0.0]), np.array([1.0, 0.0])
    x = np.array([[0.5, 2.0], [-1.0, 0.0], [3.0, 4.0]])
    np.testing.assert_allclose(point_segment_distance(x, a, b), [2.0, 1.0, np.hypot(2, 4)])


@pytest.mark.parametrize(
    "poly, msg",
    [
        ([[0, 0], [1, 1], [1, 0], [0, 1]], "not a simple polygon"),
        ([[0, 0], [1, 0]], "at least 3"),
        ([[0, 0], [1, 0], [2, 0]], "zero area"),
        ([[0, 0], [1, np.nan], [0, 1]], "non-finite"),
    ],
)
def test_bad_polygons_are_refused_with_a_reason(poly, msg):
    with pytest.raises(ScenarioError, match=msg):
        Obstacles.from_polygons([poly])


def test_concatenated_sets_are_the_set_of_their_polygons():
    """Obstacles.concatenate (the map generator's: no second validation) gives what
    from_polygons gives on the same polygons, clockwise ones included, empty parts too."""
    ccw = [box([k, 0.0], [k + 0.5, 0.4 + 0.1 * k]) for k in range(4)]
    raw = [v[::-1] if k % 2 else v for k, v in enumerate(ccw)]  # two of them clockwise
    raw.append(np.array([[5.0, 0.0], [5.0, 1.0], [6.0, 0.5]]))  # clockwise triangle
    parts = [Obstacles.from_polygons(raw[:2]), Obstacles.empty(),
             Obstacles.from_polygons(raw[2:3]), Obstacles.from_polygons(raw[3:])]
    assert not np.array_equal(parts[0].polygon(1), raw[1])  # stored counter-clockwise
    got, want = Obstacles.concatenate(parts), Obstacles.from_polygons(raw)
    for field in ("vertices", "offsets", "edge_start", "edge_end", "edge_polygon"):
        np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
        assert not getattr(got, field).flags.writeable
    assert Obstacles.concatenate([]).num_polygons == 0


@pytest.mark.parametrize("seed", range(20))
def test_lambda2_positive_exactly_when_connected(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 12))
    x = rng.uniform(0, 1, (n, 2))
    obs = Obstacles.from_polygons([box([0.45, 0.0], [0.55, 0.8])])
    e = los_edges(x, obs, float(rng.uniform(0.2, 0.7)))
    lam = algebraic_connectivity(n, e)
    assert (lam > 0) == is_connected(n, e)
    lap = laplacian(n, e)
    assert np.allclose(lap.sum(1), 0) and np.allclose(lap, lap.T)
