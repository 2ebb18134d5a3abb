"""Communication graphs: the LOS graph as an edge array, Laplacians, connectivity, lambda_2.

Edges are int arrays of shape (E, 2) with ``i < j`` in each row, sorted lexicographically.
Connectivity is decided combinatorially (``scipy.sparse.csgraph.connected_components``), and
:func:`algebraic_connectivity` returns exactly 0.0 for a disconnected graph, so
``lambda_2 > 0`` holds exactly when the graph is connected.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .geometry import Obstacles, _kernels, _points

__all__ = [
    "algebraic_connectivity",
    "components",
    "is_connected",
    "laplacian",
    "los_edges",
    "range_edges",
    "subgroup_connectivity",
    "subgraph_edges",
]


def range_edges(x: np.ndarray, r_comm: float) -> np.ndarray:
    """Pairs (E, 2) with ``|x_i - x_j| <= r_comm`` (a compiled grid search, O(N))."""
    return _kernels().pairs_within(_points(x), float(r_comm))


def los_edges(x: np.ndarray, obstacles: Obstacles, r_comm: float) -> np.ndarray:
    """Edges (E, 2) of the LOS graph: within ``r_comm`` and not occluded (exact test), in one
    compiled pass."""
    return _kernels().candidate_edges(_points(x), float(r_comm), obstacles.kernel_arrays(), True)


def laplacian(n: int, edges: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Dense graph Laplacian (n, n) = D - A of an undirected graph (unit weights by default)."""
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    w = np.ones(len(edges)) if weights is None else np.asarray(weights, dtype=float)
    lap = np.zeros((n, n))
    i, j = edges[:, 0], edges[:, 1]
    np.add.at(lap, (i, j), -w)
    np.add.at(lap, (j, i), -w)
    lap[np.diag_indices(n)] = -lap.sum(axis=1)
    return lap


def components(n: int, edges: np.ndarray) -> tuple[int, np.ndarray]:
    """Number of connected components and the label (n,) of each vertex."""
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    adj = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return connected_components(adj, directed=False)


def is_connected(n: int, edges: np.ndarray) -> bool:
    """True if the graph on n vertices is connected (a graph of 0 or 1 vertex is)."""
    return n <= 1 or components(n, edges)[0] == 1


def algebraic_connectivity(n: int, edges: np.ndarray, connected: bool | None = None) -> float:
    """Second-smallest Laplacian eigenvalue lambda_2; exactly 0.0 when disconnected.

    For n <= 1 there is no second eigenvalue; 0.0 is returned (such a graph is connected,
    use :func:`is_connected` for the flag). ``connected`` skips the components test when the
    caller already knows the answer.
    """
    if connected is None:
        connected = is_connected(n, edges)
    if n <= 1 or not connected:
        return 0.0
    vals = np.linalg.eigvalsh(laplacian(n, edges))
    return float(max(vals[1], np.finfo(float).tiny))


def subgraph_edges(edges: np.ndarray, members: np.ndarray) -> tuple[np.ndarray, int]:
    """Edges of the subgraph induced by vertex indices ``members``, relabelled 0..len-1."""
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    n_all = int(max(edges.max(initial=-1), members.max(initial=-1))) + 1
    relabel = np.full(n_all, -1, dtype=np.int64)
    relabel[members] = np.arange(len(members))
    keep: np.ndarray | list[int] = (
        (relabel[edges[:, 0]] >= 0) & (relabel[edges[:, 1]] >= 0) if len(edges) else [])
    return relabel[edges[keep]].reshape(-1, 2), len(members)


def subgroup_connectivity(groups: np.ndarray, edges: np.ndarray,
                          lambda2: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Per-subgroup (connected flags (M,), lambda_2 (M,)) of the induced subgraphs.

    ``groups`` (N,) holds subgroup labels 0..M-1. One components call for all subgroups: the
    components of the graph without cross-subgroup edges are the components of the
    subgroups' induced subgraphs, so subgroup g is connected iff its members share one label.
    ``lambda2=False`` skips the eigenvalues (returned as zeros).
    """
    groups = np.asarray(groups)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    m = int(groups.max()) + 1 if len(groups) else 0
    intra = edges[groups[edges[:, 0]] == groups[edges[:, 1]]] if len(edges) else edges
    _, labels = components(len(groups), intra)
    flags = np.zeros(m, dtype=bool)
    lam = np.zeros(m)
    for g in range(m):  # loop over subgroups, not pairs
        members = np.flatnonzero(groups == g)
        flags[g] = len(np.unique(labels[members])) == 1
        if flags[g] and lambda2:
            sub, k = subgraph_edges(intra, members)
            lam[g] = algebraic_connectivity(k, sub, connected=True)
    return flags, lam
