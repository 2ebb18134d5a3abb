r"""The LOS ellipsoid of an edge and its barrier function, vectorised over (edge, point) pairs.

For an edge (x_i, x_j) with midpoint p_0 = (x_i + x_j)/2, length L = |x_j - x_i|, axis
e = (x_j - x_i)/L and unit normal n, the paper's minimum-volume enclosing ellipsoid of the
2d points {x_i, x_j, p_0 +- delta n} has the closed form

.. math::  Q = \frac{4}{L^2} e e^T + \frac{1}{\delta^2} (I - e e^T)

(semi-axes L/2 along e and delta across; ``tests/test_ellipsoid.py`` checks it against a
Khachiyan MVEE). For an obstacle sample x_o, with s = x_o - p_0, a = e^T s, b = n^T s:

.. math::  h^{los}_{ijo} = s^T Q s - 1 = \frac{4 a^2}{L^2} + \frac{b^2}{\delta^2} - 1.

Its gradients with respect to x_i and x_j:

- ``"paper"`` (Q held constant, the paper's Lemma 2): dh/dx_i = dh/dx_j = -Q s.
- ``"exact"`` (Q moves with the endpoints): in the (e, n) frame

  .. math::
     \partial h/\partial x_i &= (-4a/L^2 + 8a^2/L^3)\, e
                               + (-b/\delta^2 + 2ab/(L\delta^2) - 8ab/L^3)\, n \\
     \partial h/\partial x_j &= (-4a/L^2 - 8a^2/L^3)\, e
                               + (-b/\delta^2 - 2ab/(L\delta^2) + 8ab/L^3)\, n

  (``tests/test_barriers.py`` checks both against finite differences of h).
"""

from __future__ import annotations

import numpy as np

__all__ = ["edge_frames", "ellipsoid_matrix", "los_barrier"]


def edge_frames(xi: np.ndarray, xj: np.ndarray):
    """Midpoint (E,2), length (E,), unit axis e (E,2) and unit normal n (E,2) of each edge."""
    d = xj - xi
    length = np.linalg.norm(d, axis=-1)
    e = d / np.maximum(length, 1e-12)[..., None]
    n = np.stack([-e[..., 1], e[..., 0]], axis=-1)
    return 0.5 * (xi + xj), length, e, n


def ellipsoid_matrix(xi: np.ndarray, xj: np.ndarray, delta) -> np.ndarray:
    """Closed-form Q (E, 2, 2) of each edge; ``delta`` scalar or (E,)."""
    _, length, e, _ = edge_frames(xi, xj)
    delta = np.broadcast_to(np.asarray(delta, dtype=float), length.shape)
    eet = e[:, :, None] * e[:, None, :]
    eye = np.eye(2)[None]
    return (4.0 / length**2)[:, None, None] * eet + (1.0 / delta**2)[:, None, None] * (eye - eet)


def los_barrier(xo, xi, xj, delta, derivative: str = "paper"):
    """h (P,) and gradients dh/dx_i, dh/dx_j (P, 2) for P (point, edge) pairs.

    ``xo``, ``xi``, ``xj`` are (P, 2) (the edge's endpoints repeated per point) and ``delta``
    is (P,) or a scalar. ``derivative`` is ``"paper"`` or ``"exact"`` (module docstring).
    """
    p0, length, e, n = edge_frames(xi, xj)
    s = xo - p0
    a = np.einsum("pk,pk->p", s, e)
    b = np.einsum("pk,pk->p", s, n)
    L = np.maximum(length, 1e-12)
    inv_d2 = 1.0 / np.asarray(delta, dtype=float) ** 2
    h = 4.0 * a**2 / L**2 + b**2 * inv_d2 - 1.0
    ge = -4.0 * a / L**2  # -Q s in the (e, n) frame
    gn = -b * inv_d2
    if derivative == "paper":
        gi = ge[:, None] * e + gn[:, None] * n
        return h, gi, gi.copy()
    ee = 8.0 * a**2 / L**3
    en = 2.0 * a * b * inv_d2 / L - 8.0 * a * b / L**3
    gi = (ge + ee)[:, None] * e + (gn + en)[:, None] * n
    gj = (ge - ee)[:, None] * e + (gn - en)[:, None] * n
    return h, gi, gj
