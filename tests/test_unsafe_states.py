"""States that are already unsafe, handed to the standalone filter: they are reported by
name, steered back, and never freeze the robots the violation does not involve."""

import numpy as np
import pytest

from mlccst_env.geometry import Obstacles, box
from mlccst_env.shield import MLCCSTFilter
from mlccst_env.world import Unicycle

OBS = Obstacles.from_polygons([box([0.3, -0.2], [0.6, 0.2])])
WS = np.array([[-1.5, -1.0], [1.5, 1.0]])
DT = 0.033


def run(filt, x, th, u_hat, steps):
    """Closed loop of the filter on its own dynamics; yields (t, u, report, bodies)."""
    dyn = filt.dynamics
    for t in range(steps):
        u, rep = filt(x, u_hat, th)
        yield t, u, rep, dyn.body_centers(x, th)
        x, th = dyn.step(x, th, u, DT) if th is not None else (x + DT * u, None)


@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
def test_coincident_robots_separate_and_the_others_keep_moving(dynamics):
    filt = MLCCSTFilter(OBS, [0, 0, 0, 1, 1], workspace=WS, dynamics=dynamics)
    uni = dynamics == "unicycle"
    th = np.array([0.0, 2.0, 0.3, 0.5, -0.5]) if uni else None
    bodies = np.array([[-0.5, 0.0], [-0.5, 0.0], [-0.7, 0.15], [-0.8, -0.3], [-0.6, -0.45]])
    x = Unicycle().controlled_points(bodies, th) if uni else bodies.copy()
    u_hat = np.tile([0.0, 0.1], (5, 1))  # nobody is asked to separate
    separated = None
    for t, u, rep, c in run(filt, x, th, u_hat, 80):
        gap = np.linalg.norm(c[0] - c[1])
        if t == 0:
            assert rep.status == "recovering" and rep.unsafe_pairs.tolist() == [[0, 1]]
            assert "robots 0 and 1" in rep.message
        if gap >= 0.04 - 1e-9 and separated is None:
            separated = t
        # the robots the violation does not involve move as asked
        np.testing.assert_allclose(u[2:], u_hat[2:], atol=1e-6)
        assert rep.status not in ("zero", "relaxed")
    assert separated is not None and separated <= 60  # measured: 40 (integrator), 8 (unicycle)


def test_robots_closer_than_r_safe_do_not_get_closer_and_recover():
    filt = MLCCSTFilter(Obstacles.empty(), [0, 0, 0], workspace=WS)
    x = np.array([[0.0, 0.0], [0.02, 0.0], [0.5, 0.5]])
    u_hat = np.array([[0.2, 0.0], [-0.2, 0.0], [0.1, 0.0]])  # driven into each other
    gaps = []
    for _, u, _rep, c in run(filt, x, None, u_hat, 40):
        gaps.append(np.linalg.norm(c[0] - c[1]))
        assert np.linalg.norm(u[2] - u_hat[2]) < 1e-6
    assert np.all(np.diff(gaps) >= -1e-12) and gaps[-1] >= 0.04 - 1e-9


@pytest.mark.parametrize("dynamics", ["single_integrator", "unicycle"])
def test_a_robot_inside_an_obstacle_is_named_and_leaves_it(dynamics):
    uni = dynamics == "unicycle"
    filt = MLCCSTFilter(OBS, [0, 0], workspace=WS, dynamics=dynamics)
    th = np.array([3.0, 0.0]) if uni else None
    bodies = np.array([[0.45, 0.05], [-0.6, 0.0]])
    x = Unicycle().controlled_points(bodies, th) if uni else bodies.copy()
    u_hat = np.array([[0.1, 0.0], [0.0, 0.0]])  # nominal drives it deeper
    depth = []
    out_at = None
    for t, _u, rep, c in run(filt, x, th, u_hat, 150):
        sd = OBS.signed_distance(c[:1])[0]
        depth.append(sd)
        if t == 0:
            assert rep.unsafe_obstacle.tolist() == [0] and "inside an obstacle" in rep.message
        if sd < 0:
            assert rep.status == "recovering"
        elif out_at is None:
            out_at = t
    assert np.all(np.diff(depth) >= -1e-9)  # never deeper
    assert out_at is not None and out_at <= 100  # measured: 66 steps (unicycle)


def test_a_robot_outside_the_workspace_comes_back():
    filt = MLCCSTFilter(Obstacles.empty(), [0, 0], workspace=WS)
    x = np.array([[1.6, 0.0], [0.0, 0.0]])
    xs = []
    for t, _, rep, c in run(filt, x, None, np.array([[0.2, 0.0], [0.0, 0.1]]), 60):
        xs.append(c[0, 0])
        if t == 0:
            assert rep.unsafe_wall.tolist() == [0] and rep.status == "recovering"
    # back at the recovery speed, then the barrier's own exponential approach to the limit
    assert np.all(np.diff(xs) <= 1e-12) and xs[-1] <= WS[1, 0] - filt.limits.r_wall + 1e-4
