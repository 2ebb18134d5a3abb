r"""Edge weights (paper eqs. wdweight / locweight / WLOSdefine) and the subgroup-first tree.

Weights, for a candidate edge (i, j) under the nominal control u_hat:

.. math::
    w^d_{ij} &= -2 d^T(\hat u_i - \hat u_j) + \gamma (R_c^2 - |d|^2), \quad d = x_i - x_j \\
    w^{los}_{ij} &= \frac{1}{F}\sum_o \left(-s_o^T Q_{ij} (\hat u_i + \hat u_j)
                    + \gamma (s_o^T Q_{ij} s_o - 1)\right), \quad s_o = x_o - p_0

The mean over all F samples has the closed form
``-(mu - p0)^T Q (u_i + u_j) + gamma (tr(Q Sigma) + (mu - p0)^T Q (mu - p0) - 1)`` from the
samples' mean mu and covariance Sigma, so it never touches the samples per edge.
An edge is *penalised* (the paper's epsilon) when a sample already lies inside its ellipsoid.

Tree: the paper multiplies intra-subgroup weights by a large lambda, which inverts the order
of negative weights. We use the lambda -> infinity limit as a lexicographic Kruskal order
instead; blocks, each by descending weight:

1. intra-subgroup, not penalised;  2. intra-subgroup, penalised;
3. cross-subgroup, not penalised;  4. cross-subgroup, penalised.

The design brief lists penalised edges after *all* unpenalised ones; we keep penalised
intra-subgroup edges ahead of cross-subgroup ones, because otherwise a subgroup whose only
internal link is a penalised edge gets joined through another subgroup and its induced subtree
stops spanning. Kruskal over blocks 1-2 builds a maximum spanning forest of every subgroup;
blocks 3-4 then join the forests. Any tree whose induced subtrees span the subgroups is exactly
such a forest plus a spanning tree of the quotient graph, so this greedy order is optimal among
them for the objective ``sum(w) - BIG * #penalised`` (BIG -> infinity).

The weights and the greedy run are compiled (:mod:`mlccst_env.kernels.tree`): two stable
sorts give the order, Kruskal's union-find the tree. (The numpy oracle in ``tests/oracles.py``
runs ``scipy.sparse.csgraph.minimum_spanning_tree`` on the edges' *ranks* 1..E, which gives the
same unique tree and sidesteps csgraph's rule that zero weights are missing edges.)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .. import kernels as K

if TYPE_CHECKING:  # pragma: no cover
    from .candidates import CandidateGraph
    from .setup import FilterSetup

__all__ = ["select_tree", "spanning_tree"]


def spanning_tree(n: int, edges, groups, weights, penalised) -> np.ndarray:
    """Subgroup-first maximum spanning tree (or forest) of the candidate graph (compiled:
    :func:`mlccst_env.kernels.spanning_tree`).

    :param n: number of robots.
    :param edges: candidate edges (E, 2), i < j.
    :param groups: subgroup label of each robot (n,).
    :param weights: w (E,), higher is preferred; any sign.
    :param penalised: bool (E,), edges ranked after the unpenalised ones of their block.
    :returns: tree edges (T, 2) sorted, T = n - components.
    """
    return K.spanning_tree(int(n), np.ascontiguousarray(edges, dtype=np.int64).reshape(-1, 2),
                           np.ascontiguousarray(groups, dtype=np.int64),
                           np.ascontiguousarray(weights, dtype=np.float64),
                           np.ascontiguousarray(penalised, dtype=np.bool_))[0]


def select_tree(x: np.ndarray, u_hat: np.ndarray, graph: CandidateGraph, groups: np.ndarray,
                setup: FilterSetup) -> tuple[np.ndarray, np.ndarray]:
    """Stage 2 of the filter: the subgroup-first tree (T, 2) of the candidate graph, weighted
    by w^d (+ w^los for the LOS methods) under the nominal control ``u_hat``, and the index
    (T,) of each tree edge among the candidates."""
    p, lim = setup.params, setup.limits
    w = K.tree_weights(x, np.ascontiguousarray(u_hat, dtype=np.float64), graph.edges,
                       graph.delta, lim.r_comm, p.gamma, setup.sample_mean, setup.sample_cov,
                       setup.uses_los and setup.has_samples)
    return K.spanning_tree(len(x), graph.edges, groups, w, graph.penalised)
