"""Free space of a workspace at a clearance, on an occupancy grid: :func:`free_space`.

A grid cell of side ``cell`` is free when its centre lies in the workspace shrunk by
``r_wall`` and its exact distance to every obstacle is at least ``clearance + cell / 2``.
Two free cells sharing a side are linked (4-connectivity, one ``scipy.ndimage.label`` pass).
The half cell makes the grid conservative: every point of the segment between two linked
centres is within ``cell / 2`` of one of them, so a path of linked cells is a path of the
robots' centres at clearance >= ``clearance`` in the continuous workspace. The grid may miss a
passage narrower than ``2 clearance + 2 cell``; the generator then redraws, so it never
reports a connected free space that is not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..geometry import Obstacles

__all__ = ["FreeSpace", "free_space"]


@dataclass(frozen=True)
class FreeSpace:
    """The free cells of a workspace: ``labels`` (ny, nx) int (0 blocked, 1..``components``
    by component), the grid's lower-left cell centre ``origin`` (2,) and ``cell`` (m)."""

    labels: np.ndarray
    components: int
    origin: np.ndarray
    cell: float

    @property
    def free(self) -> np.ndarray:
        """Bool (ny, nx): free cells."""
        return self.labels > 0

    def cell_of(self, x: np.ndarray) -> np.ndarray:
        """Grid index (n, 2) as (row, column) of the cell holding each point of ``x`` (n, 2),
        clipped to the grid."""
        ij = np.rint((np.asarray(x, dtype=float) - self.origin) / self.cell).astype(np.int64)
        ny, nx = self.labels.shape
        return np.stack([np.clip(ij[:, 1], 0, ny - 1), np.clip(ij[:, 0], 0, nx - 1)], axis=1)

    def label_at(self, x: np.ndarray) -> np.ndarray:
        """Component label (n,) of the cell of each point (0: a blocked cell)."""
        rc = self.cell_of(np.atleast_2d(x))
        return self.labels[rc[:, 0], rc[:, 1]]


def free_space(obstacles: Obstacles, workspace: np.ndarray, r_wall: float, clearance: float,
               cell: float = 0.02) -> FreeSpace:
    """The free cells of ``workspace`` (2, 2) at ``clearance`` (module docstring)."""
    ws = np.asarray(workspace, dtype=float)
    lo, hi = ws[0] + r_wall, ws[1] - r_wall
    nx, ny = (np.floor((hi - lo) / cell).astype(int) + 1).tolist()
    origin = lo + 0.5 * ((hi - lo) - (np.array([nx, ny]) - 1) * cell)  # centred grid
    gx = origin[0] + cell * np.arange(nx)
    gy = origin[1] + cell * np.arange(ny)
    pts = np.stack(np.meshgrid(gx, gy), axis=-1).reshape(-1, 2)
    need = clearance + 0.5 * cell
    if obstacles.num_polygons:
        ok = obstacles.distance(pts, cap=need) >= need
    else:
        ok = np.ones(len(pts), dtype=bool)
    labels, count = ndimage.label(ok.reshape(ny, nx))
    return FreeSpace(labels, int(count), origin, float(cell))
