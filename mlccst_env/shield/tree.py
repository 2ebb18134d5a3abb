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

DESIGN.md lists penalised edges after *all* unpenalised ones; we keep penalised intra-subgroup
edges ahead of cross-subgroup ones, because otherwise a subgroup whose only internal link is a
penalised edge gets joined through another subgroup and its induced subtree stops spanning.
Kruskal over blocks 1-2 builds a maximum spanning forest of every subgroup; blocks 3-4 then join
the forests. Any tree whose induced subtrees span the subgroups is exactly such a forest plus a
spanning tree of the quotient graph, so this greedy order is optimal among them for the
objective ``sum(w) - BIG * #penalised`` (BIG -> infinity).

The greedy run is delegated to ``scipy.sparse.csgraph.minimum_spanning_tree`` with the edges'
*ranks* 1..E as weights: an MST depends only on the order of the weights, and ranks are
positive and distinct, which sidesteps csgraph's rule that zero weights are missing edges.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import minimum_spanning_tree

from .ellipsoid import edge_frames

if TYPE_CHECKING:  # pragma: no cover
    from .candidates import CandidateGraph
    from .setup import FilterSetup

__all__ = ["connectivity_weights", "los_weights", "select_tree", "spanning_tree", "tree_order"]


def connectivity_weights(x, u_hat, edges, r_comm, gamma) -> np.ndarray:
    """w^d (E,) of each edge (E, 2)."""
    i, j = edges[:, 0], edges[:, 1]
    d = x[i] - x[j]
    return -2 * np.einsum("ek,ek->e", d, u_hat[i] - u_hat[j]) + gamma * (
        r_comm**2 - (d * d).sum(1)
    )


def los_weights(x, u_hat, edges, delta_e, sample_mean, sample_cov, gamma) -> np.ndarray:
    """w^los (E,) from the samples' mean (2,) and population covariance (2, 2)."""
    xi, xj = x[edges[:, 0]], x[edges[:, 1]]
    p0, length, e, n = edge_frames(xi, xj)
    m = sample_mean[None] - p0
    inv_a2 = 4.0 / np.maximum(length, 1e-12) ** 2
    inv_b2 = 1.0 / np.asarray(delta_e, dtype=float) ** 2

    def qform(v, w):  # v^T Q w for rows of v, w
        return inv_a2 * np.einsum("ek,ek->e", v, e) * np.einsum("ek,ek->e", w, e) + inv_b2 * (
            np.einsum("ek,ek->e", v, n) * np.einsum("ek,ek->e", w, n)
        )

    tr_q_sigma = inv_a2 * np.einsum("ek,kl,el->e", e, sample_cov, e) + inv_b2 * np.einsum(
        "ek,kl,el->e", n, sample_cov, n
    )
    mean_h = tr_q_sigma + qform(m, m) - 1.0
    return -qform(m, u_hat[edges[:, 0]] + u_hat[edges[:, 1]]) + gamma * mean_h


def tree_order(edges, groups, weights, penalised) -> np.ndarray:
    """Indices of ``edges`` in the lexicographic Kruskal order described in the module doc."""
    cross = groups[edges[:, 0]] != groups[edges[:, 1]]
    block = 2 * cross.astype(np.int64) + penalised.astype(np.int64)
    return np.lexsort((np.arange(len(edges)), -weights, block))


def spanning_tree(n: int, edges, groups, weights, penalised) -> np.ndarray:
    """Subgroup-first maximum spanning tree (or forest) of the candidate graph.

    :param n: number of robots.
    :param edges: candidate edges (E, 2), i < j.
    :param groups: subgroup label of each robot (n,).
    :param weights: w (E,), higher is preferred; any sign.
    :param penalised: bool (E,), edges ranked after the unpenalised ones of their block.
    :returns: tree edges (T, 2) sorted, T = n - components.
    """
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    if len(edges) == 0 or n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    order = tree_order(edges, np.asarray(groups), np.asarray(weights), np.asarray(penalised))
    rank = np.empty(len(edges))
    rank[order] = np.arange(1, len(edges) + 1, dtype=float)
    graph = coo_matrix((rank, (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()
    mst = minimum_spanning_tree(graph).tocoo()
    tree = np.sort(np.stack([mst.row, mst.col], axis=1).astype(np.int64), axis=1)
    return tree[np.lexsort((tree[:, 1], tree[:, 0]))]


def select_tree(x: np.ndarray, u_hat: np.ndarray, graph: CandidateGraph, groups: np.ndarray,
                setup: FilterSetup) -> np.ndarray:
    """Stage 2 of the filter: the subgroup-first tree (T, 2) of the candidate graph, weighted
    by w^d (+ w^los for the LOS methods) under the nominal control ``u_hat``."""
    p, lim = setup.params, setup.limits
    w = connectivity_weights(x, u_hat, graph.edges, lim.r_comm, p.gamma)
    if setup.uses_los and setup.has_samples:
        w = w + los_weights(x, u_hat, graph.edges, graph.delta, setup.sample_mean,
                            setup.sample_cov, p.gamma)
    return spanning_tree(len(x), graph.edges, groups, w, graph.penalised)
