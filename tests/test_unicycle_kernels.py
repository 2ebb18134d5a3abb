"""The compiled unicycle figures (``kernels/unicycle.py``) against their numpy formulas.

The oracles below are the numpy code ``world.dynamics.Unicycle`` and
``shield.barriers.body_rows`` ran before the kernels became the definition. Everything but
``arcsin`` is the same IEEE arithmetic in the same order, so it must agree to the last bit;
numpy's ``arcsin`` and libm's differ in the last bit on a few percent of arguments, so the
figures downstream of it agree to round-off.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mlccst_env import kernels as K
from mlccst_env.shield import barriers as B
from mlccst_env.world.dynamics import Unicycle

L, W, DT = 0.05, 4.5, 0.033


def _h(th):
    return np.stack([np.cos(th), np.sin(th)], axis=1)


def np_velocities(th, u, dt, l, w_max):
    h = _h(th)
    n = np.stack([-h[:, 1], h[:, 0]], axis=1)
    s = np.clip(dt * np.einsum("ij,ij->i", u, n) / l, -1.0, 1.0)
    dtheta = np.arcsin(s)
    lim = w_max * dt
    clipped = int(np.count_nonzero(np.abs(dtheta) > lim))
    dtheta = np.clip(dtheta, -lim, lim)
    return np.einsum("ij,ij->i", u, h), dtheta / dt, clipped


def np_step(x, th, u, dt, l, w_max):
    h = _h(th)
    center = x - l * h
    v, omega, clipped = np_velocities(th, u, dt, l, w_max)
    center = center + dt * v[:, None] * h
    th = np.mod(th + dt * omega + np.pi, 2 * np.pi) - np.pi
    return center + l * _h(th), th, clipped


def np_body_rows(rows: B.Rows, dirs: np.ndarray) -> B.Rows:
    hi = dirs[rows.i]
    ci_h = np.einsum("rk,rk->r", rows.ci, hi)
    two = rows.j >= 0
    hj = dirs[np.where(two, rows.j, 0)]
    cj_h = np.where(two, np.einsum("rk,rk->r", rows.cj, hj), 0.0)
    before = np.sqrt((rows.ci**2).sum(1) + (rows.cj**2).sum(1))
    keep = (np.abs(ci_h) + np.abs(cj_h) > 1e-9 * before) | (rows.b < 0)
    return B.Rows(rows.i[keep], hi[keep] * ci_h[keep, None], rows.j[keep],
                  hj[keep] * cj_h[keep, None], rows.b[keep], rows.kind[keep], rows.edge[keep])


def _inputs(seed: int, n: int = 400):
    rng = np.random.default_rng(seed)
    x = rng.uniform(-2, 2, (n, 2))
    th = rng.uniform(-np.pi, np.pi, n)
    th[:4] = [-np.pi, np.pi, 0.0, np.pi / 2]  # the wrap's edges
    u = rng.uniform(-0.3, 0.3, (n, 2))
    u[4:8] = 0.0
    u[8] = [0.0, 5.0]  # saturates arcsin and the angular clip
    return x, th, u


@pytest.mark.parametrize("seed", [0, 1])
def test_heading_figures_are_numpys_bit_for_bit(seed):
    x, th, u = _inputs(seed)
    h = _h(th)
    assert np.array_equal(K.heading_dirs(th), h)
    assert np.array_equal(K.body_centers(x, th, L), x - L * h)
    assert np.array_equal(K.controlled_points(x, th, L), x + L * h)
    assert np.array_equal(K.body_velocity(h, u), h * np.einsum("ik,ik->i", h, u)[:, None])


@pytest.mark.parametrize("seed", [0, 1])
def test_unicycle_step_is_the_numpy_model(seed):
    x, th, u = _inputs(seed)
    v, omega, clipped = K.unicycle_velocities(th, u, DT, L, W)
    v0, omega0, clipped0 = np_velocities(th, u, DT, L, W)
    assert np.array_equal(v, v0) and clipped == clipped0 >= 1
    np.testing.assert_allclose(omega, omega0, rtol=1e-14, atol=1e-14)
    xs, ts, c = K.unicycle_step(x, th, u, DT, L, W)
    x0, t0, c0 = np_step(x, th, u, DT, L, W)
    assert c == c0
    np.testing.assert_allclose(xs, x0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ts, t0, rtol=0, atol=1e-14)
    assert np.all((ts >= -np.pi) & (ts < np.pi))
    # where numpy's arcsin agrees with libm's (most robots), every bit agrees
    n = np.stack([-np.sin(th), np.cos(th)], axis=1)
    arg = np.clip(DT * np.einsum("ij,ij->i", u, n) / L, -1.0, 1.0)
    same = np.arcsin(arg) == np.array([math.asin(a) for a in arg.tolist()])
    assert same.mean() > 0.5
    assert np.array_equal(xs[same], x0[same]) and np.array_equal(ts[same], t0[same])
    # the body moves exactly dt (u . h) h along the heading of the start of the step
    body0 = K.body_centers(x, th, L)
    body1 = K.body_centers(xs, ts, L)
    h = _h(th)
    np.testing.assert_allclose(body1 - body0, DT * v[:, None] * h, atol=1e-15)


def test_the_dynamics_class_is_the_kernels():
    x, th, u = _inputs(2, 16)
    dyn = Unicycle(projection_distance=L, max_angular_velocity=W)
    xs, ts = dyn.step(x, th, u, DT)
    k = K.unicycle_step(x, th, u, DT, L, W)
    assert np.array_equal(xs, k[0]) and np.array_equal(ts, k[1])
    assert dyn.last_clipped == k[2] >= 1
    v, omega = dyn.velocities(th, u, DT)
    assert np.array_equal(omega, K.unicycle_velocities(th, u, DT, L, W)[1])
    assert np.array_equal(dyn.controlled_points(dyn.body_centers(x, th), th),
                          K.controlled_points(K.body_centers(x, th, L), th, L))


def _rows(seed: int, n: int = 12, r: int = 300) -> tuple[B.Rows, np.ndarray]:
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, r)
    j = np.where(rng.random(r) < 0.5, rng.integers(0, n, r), -1)
    ci = rng.normal(size=(r, 2))
    cj = np.where((j >= 0)[:, None], rng.normal(size=(r, 2)), 0.0)
    b = rng.normal(size=r)
    kind = rng.integers(0, len(B.KIND_NAMES), r).astype(np.int8)
    dirs = _h(rng.uniform(-np.pi, np.pi, n))
    ci[:5] = np.stack([-dirs[i[:5], 1], dirs[i[:5], 0]], 1)  # orthogonal to the heading
    cj[:5] = 0.0
    j[:5] = -1
    b[:3] = 0.5  # dropped
    b[3:5] = -0.1  # kept: u = 0 violates them
    return B.Rows(i, ci, j, cj, b, kind, rng.integers(-1, 5, r)), dirs


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_body_rows_are_the_numpy_map(seed):
    rows, dirs = _rows(seed)
    got, want = B.body_rows(rows, dirs), np_body_rows(rows, dirs)
    assert len(want) < len(rows)  # the orthogonal rows with b >= 0 went
    for f in B.Rows._fields():
        a, w = getattr(got, f), getattr(want, f)
        assert a.dtype == w.dtype and np.array_equal(a, w), f


@pytest.mark.parametrize("box", [0.2, 0.0])
def test_unicycle_rows_hold_clamp_and_prune_as_the_python_steps(box):
    rows, dirs = _rows(3)
    verts = 0.2 * _h(np.linspace(0, 2 * np.pi, 8, endpoint=False))
    rate = 0.05
    got = B.Rows(*K.unicycle_rows(*rows.kernel_args(), dirs, B.LOS, B.RECOVERY, rate, True,
                                  box, verts))
    want = np_body_rows(rows, dirs)
    norm = np.sqrt((want.ci**2).sum(1) + (want.cj**2).sum(1))
    b = want.b.copy()
    held = (want.kind == B.LOS) & (b < 0)
    b[held] = np.maximum(b[held], -0.0 * norm[held])
    rec = want.kind == B.RECOVERY
    b[rec] = np.maximum(b[rec], -rate * norm[rec])
    assert held.any() and rec.any()

    def support(c):
        return box * np.abs(c).sum(1) if box else np.max(
            c[:, :1] * verts[:, 0] + c[:, 1:] * verts[:, 1], axis=1)

    s = support(want.ci) + np.where(want.j >= 0, support(want.cj), 0.0)
    keep = ~(s <= b)
    assert 0 < keep.sum() < len(keep)
    want = B.Rows(want.i, want.ci, want.j, want.cj, b, want.kind, want.edge).select(keep)
    for f in B.Rows._fields():
        assert np.array_equal(getattr(got, f), getattr(want, f)), f


def test_the_kernels_row_kind_codes_are_the_barriers_codes():
    """The compiled code cannot import ``shield``: its kind codes (``kernels.rows``, the LOS
    code the unicycle fast path holds) must be ``barriers``' own."""
    from mlccst_env.kernels import rows as KR

    assert (KR.SAFETY, KR.OBSTACLE, KR.WALL, KR.RANGE, KR.LOS) == (
        B.SAFETY, B.OBSTACLE, B.WALL, B.RANGE, B.LOS)
