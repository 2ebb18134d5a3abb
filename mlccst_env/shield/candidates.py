"""Stage 1 of the filter: the candidate graph, a frozen :class:`CandidateGraph`.

Candidate edges are the pairs within the *true* ``r_comm`` that are exactly occlusion-free
(``mccst``: range only). Each LOS candidate gets its own ellipsoid thickness
``delta_ij = clip(clearance_fraction * clearance_ij, delta_floor, delta)`` from its exact
clearance to the obstacles (:func:`edge_thickness`), so an edge that is really clear (a door
narrower than 2 delta) holds no sample in its ellipsoid and is not penalised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import kernels as K
from .setup import FilterSetup

__all__ = ["CandidateGraph", "candidate_graph", "edge_thickness", "rows_in"]


@dataclass(frozen=True)
class CandidateGraph:
    """Candidate edges (E, 2) i < j, their ellipsoid thickness (E,) and penalised flags (E,)."""

    edges: np.ndarray
    delta: np.ndarray
    penalised: np.ndarray

    def __len__(self) -> int:
        return len(self.edges)

    def without(self, drop: np.ndarray) -> CandidateGraph:
        """The graph without the edges (D, 2) in ``drop``."""
        keep = ~rows_in(self.edges, drop)
        return CandidateGraph(self.edges[keep], self.delta[keep], self.penalised[keep])

    def thickness_of(self, subset: np.ndarray) -> np.ndarray:
        """Thickness (T,) of the edges ``subset`` (T, 2), all of which must be candidates."""
        return self.delta[index_of(self.edges, subset)]


def candidate_graph(x: np.ndarray, setup: FilterSetup) -> CandidateGraph:
    """The candidate graph at positions x (N, 2) (module docstring), in one compiled pass
    (:func:`mlccst_env.kernels.candidate_graph`)."""
    p = setup.params
    edges, delta, penalised, _ = K.candidate_graph(
        x, setup.limits.r_comm, setup.kernel_obstacles, setup.kernel_samples, setup.uses_los,
        p.delta / p.clearance_fraction, p.clearance_fraction, setup.delta_floor, p.delta)
    return CandidateGraph(edges, delta, penalised)


def edge_thickness(x: np.ndarray, edges: np.ndarray,
                   setup: FilterSetup) -> tuple[np.ndarray, np.ndarray]:
    """Per-edge ellipsoid thickness (E,) and whether a sample is inside it (E,).

    ``delta_ij = clip(clearance_fraction * clearance, delta_floor, delta)``. Every point of
    an ellipsoid of half-width delta_ij is within delta_ij of the segment, so unless the
    thickness was raised to ``delta_floor`` (the thinnest ellipsoid the sample spacing can
    see an obstacle corner through, about 2 cm by default) no boundary sample is inside;
    only those clamped edges are tested sample by sample. An edge with a sample inside is
    penalised (the paper's epsilon): ranked last in its block, and its LOS rows push the
    segment away from that sample. (Compiled: :func:`mlccst_env.kernels.edge_thickness`.)
    """
    p = setup.params
    _, delta, penalised = K.edge_thickness(
        x, np.ascontiguousarray(edges, dtype=np.int64), setup.kernel_obstacles,
        setup.kernel_samples, p.delta / p.clearance_fraction, p.clearance_fraction,
        setup.delta_floor, p.delta, setup.uses_los)
    return delta, penalised


def index_of(edges: np.ndarray, subset: np.ndarray) -> np.ndarray:
    """Row index in ``edges`` (E, 2) of every row of ``subset`` (T, 2) (all must be present)."""
    if len(subset) == 0:
        return np.zeros(0, dtype=np.int64)
    key = edges[:, 0] * (edges.max() + 1) + edges[:, 1]
    sub = subset[:, 0] * (edges.max() + 1) + subset[:, 1]
    order = np.argsort(key)
    return order[np.searchsorted(key, sub, sorter=order)]


def rows_in(edges: np.ndarray, subset: np.ndarray) -> np.ndarray:
    """Bool (E,): row of ``edges`` occurs in ``subset``."""
    if len(subset) == 0:
        return np.zeros(len(edges), dtype=bool)
    return (edges[:, None, :] == subset[None, :, :]).all(-1).any(1)
