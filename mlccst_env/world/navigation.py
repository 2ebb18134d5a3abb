"""Obstacle-aware waypoints for the scripted task policies (a small visibility roadmap).

A straight pull toward a task target that lies behind an obstacle drives a safety-filtered
robot into the obstacle's face, where the filter stops it (a deadlock). The scripted policies
therefore pull toward the *next waypoint* of a shortest path instead:

- roadmap nodes: every polygon vertex pushed outward by ``margin`` along the sum of the
  outward normals of its two edges (a box corner moves ``margin`` away from both sides); nodes
  inside an obstacle, closer than ``clearance`` to one, or outside the workspace shrunk by
  ``clearance`` are dropped;
- two points *see* each other when the segment between them keeps an exact clearance
  ``>= clearance`` from every obstacle (:meth:`Obstacles.segment_clearance`);
- shortest paths between nodes over visible pairs (Dijkstra, once per scenario); the
  cost-to-go of node v to target t is ``min_w D[v, w] + |w - t|`` over nodes w that see t;
- a robot that sees its target pulls straight at it; otherwise toward the visible node that
  minimises ``|x - v| + cost-to-go(v)``. When it sees no node with full clearance (pressed
  against an obstacle), non-occluded nodes are used; failing that, the target itself.

Defaults: ``margin = 0.1`` m, ``clearance = 0.05`` m (r_obs plus 1 cm).
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import shortest_path

from ..geometry import Obstacles, _kernels

__all__ = ["Roadmap", "unique_rows"]


#: how many target sets :meth:`Roadmap.target_table` keeps
_TABLES = 256


def unique_rows(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.unique(a, axis=0, return_inverse=True)`` of points (N, 2) in one stable sort:
    the distinct rows in lexicographic order and each row's index among them (int64)."""
    if len(a) == 0:
        return a.copy(), np.zeros(0, dtype=np.int64)
    order = np.lexsort((a[:, 1], a[:, 0]))
    s = a[order]
    new = np.empty(len(s), dtype=bool)
    new[0] = True
    np.any(s[1:] != s[:-1], axis=1, out=new[1:])
    inv = np.empty(len(s), dtype=np.int64)
    inv[order] = np.cumsum(new) - 1
    return s[new], inv


class Roadmap:
    """Visibility roadmap around ``obstacles`` inside ``workspace`` (2, 2)."""

    def __init__(self, obstacles: Obstacles, workspace: np.ndarray, margin: float = 0.1,
                 clearance: float = 0.05):
        self.obstacles = obstacles
        self.clearance = float(clearance)
        ws = np.asarray(workspace, dtype=float)
        offsets: list[np.ndarray] = []
        for poly in obstacles.polygons():  # loop over polygons (a handful)
            e_next = np.roll(poly, -1, axis=0) - poly
            e_prev = poly - np.roll(poly, 1, axis=0)
            # outward normal of a CCW edge (dx, dy) is (dy, -dx)
            n_next = np.stack([e_next[:, 1], -e_next[:, 0]], 1) / np.linalg.norm(e_next, axis=1)[
                :, None]
            n_prev = np.stack([e_prev[:, 1], -e_prev[:, 0]], 1) / np.linalg.norm(e_prev, axis=1)[
                :, None]
            offsets.append(poly + margin * (n_next + n_prev))
        nodes = np.concatenate(offsets) if offsets else np.zeros((0, 2))
        lo, hi = ws[0] + clearance, ws[1] - clearance
        keep = np.all((nodes >= lo) & (nodes <= hi), axis=1)
        if len(nodes):
            keep &= obstacles.distance(nodes, cap=clearance) >= clearance
        self.nodes = nodes[keep]
        v = len(self.nodes)
        i, j = np.triu_indices(v, k=1)
        w = np.zeros((v, v))
        if len(i):
            vis = self._sees(self.nodes[i], self.nodes[j], self.clearance)
            d = np.linalg.norm(self.nodes[i] - self.nodes[j], axis=1)
            w[i[vis], j[vis]] = d[vis]
            w[j[vis], i[vis]] = d[vis]
        self.dist = shortest_path(w, directed=False) if v else np.zeros((0, 0))
        self._targets: np.ndarray | None = None
        self._cost: np.ndarray | None = None
        # target_table of the last target sets: the copies of a batched env share this
        # roadmap, each with its own targets (the escape controller's change every stall)
        self._tables: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def _sees(self, p: np.ndarray, q: np.ndarray, clearance: float) -> np.ndarray:
        """Bool (S,): segments [p, q] (S, 2) keep clearance >= ``clearance`` (> 0 if 0)."""
        if self.obstacles.num_polygons == 0:
            return np.ones(len(p), dtype=bool)
        return self._clear(p, q, clearance) & ~self.obstacles.contains(p)

    def _clear(self, p: np.ndarray, q: np.ndarray, c: float) -> np.ndarray:
        """Bool (S,): segment [p_s, q_s] keeps distance >= c (c > 0) / is unoccluded (c = 0)."""
        if c > 0:
            return self.obstacles.segment_clearance(p, q, cap=c) >= c
        return ~self.obstacles.segments_occluded(p, q)

    def cost_to_go(self, targets: np.ndarray) -> np.ndarray:
        """Path length (V, T) from every node to every target (inf where unreachable)."""
        targets = np.asarray(targets, dtype=float)
        if (self._targets is not None and self._cost is not None
                and np.array_equal(self._targets, targets)):
            return self._cost
        # compiled (kernels.cost_to_go): the visibility of every node-target pair as _sees
        # tests it, then the min-plus product with the node-to-node paths
        cost = _kernels().cost_to_go(
            np.ascontiguousarray(self.nodes, dtype=np.float64).reshape(-1, 2),
            np.ascontiguousarray(targets, dtype=np.float64).reshape(-1, 2),
            np.ascontiguousarray(self.dist, dtype=np.float64).reshape(len(self.nodes),
                                                                      len(self.nodes)),
            self.obstacles.kernel_arrays(), float(self.clearance),
            self.obstacles.num_polygons > 0)
        self._targets, self._cost = targets.copy(), cost
        return cost

    def target_table(self, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(column (N,) int64 of each target in the cost table, cost-to-go (V, T) of every
        node to every distinct target): what :meth:`waypoints` needs about ``targets`` (N, 2);
        compute it once while the targets stay the same (the last :data:`_TABLES` target
        sets are kept: the same arrays for the same targets)."""
        targets = np.ascontiguousarray(targets, dtype=float)
        key = targets.tobytes() + bytes(str(targets.shape), "ascii")
        hit = self._tables.pop(key, None)
        if hit is None:
            uniq, inv = unique_rows(targets)
            hit = (inv,
                   np.ascontiguousarray(self.cost_to_go(uniq), dtype=np.float64))
            if len(self._tables) >= _TABLES:
                del self._tables[next(iter(self._tables))]  # the least recently used
        self._tables[key] = hit
        return hit

    def waypoints(self, x: np.ndarray, targets: np.ndarray,
                  table: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """Next waypoint (N, 2) for robots ``x`` (N, 2) heading for ``targets`` (N, 2), in
        one compiled call (:func:`mlccst_env.kernels.waypoints`); ``table`` is
        :meth:`target_table` of ``targets`` (computed here when not given)."""
        x = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 2)
        targets = np.ascontiguousarray(targets, dtype=np.float64).reshape(-1, 2)
        if table is None:
            table = self.target_table(targets)
        tidx, cost = table
        return _kernels().waypoints(x, targets, tidx, self.nodes, cost,
                                    self.obstacles.kernel_arrays(), self.clearance)

    def new_target_waypoints(self, x: np.ndarray, targets: np.ndarray,
                             hints: np.ndarray) -> np.ndarray:
        """:meth:`waypoints` toward targets that change every step (an escape's chain), in
        one compiled call that computes the cost-to-go of only the robots that do not see
        their target (:func:`mlccst_env.kernels.new_target_waypoints`; the same waypoints,
        no table kept). ``hints`` (N, V + 1) int64: the caller's waypoint hints, updated
        (start with -1; any values give the same waypoints)."""
        x = np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 2)
        targets = np.ascontiguousarray(targets, dtype=np.float64).reshape(-1, 2)
        v = len(self.nodes)
        want = (len(x), v + 1)
        if (len(targets) != len(x) or not isinstance(hints, np.ndarray)
                or hints.shape != want or hints.dtype != np.int64
                or not hints.flags.c_contiguous or not hints.flags.writeable):
            from ..errors import InputError

            raise InputError(f"new_target_waypoints needs {len(x)} targets and writable "
                             f"C-contiguous int64 hints of shape {want}, got {len(targets)} "
                             f"targets and hints {getattr(hints, 'shape', type(hints))} "
                             f"{getattr(hints, 'dtype', '')}")
        return _kernels().new_target_waypoints(
            x, targets, self.nodes, np.ascontiguousarray(self.dist, dtype=np.float64).reshape(v, v),
            self.obstacles.kernel_arrays(), self.clearance, hints)
