"""``2d``: a point robot (x, y) on an occupancy map."""

from __future__ import annotations

import numpy as np

from pfdata.scenarios import kernels2d as k
from pfdata.scenarios.base import Scenario
from pfdata.scenes.maps import OccupancyMap


class Point2D(Scenario):
    """Point robot; ``resolution == 0`` (the default) means exact cell traversal of edges."""

    name = "2d"
    workspace_dim = 2

    def __init__(self, scene: OccupancyMap, resolution: float | None = None) -> None:
        self._occ = scene.occupancy
        super().__init__(scene, np.zeros(2), np.array([scene.width, scene.height], float), resolution=resolution)

    def default_resolution(self) -> float:
        # 0 = exact traversal: every cell a segment touches is checked.
        return 0.0

    def _valid_batch(self, Q: np.ndarray) -> np.ndarray:
        return k.points_valid(self._occ, Q)

    def _edge(self, a: np.ndarray, b: np.ndarray, resolution: float) -> bool:
        return k.point_edge(self._occ, a[0], a[1], b[0], b[1], resolution)

    def edge_valid_xy(self, ax: float, ay: float, bx: float, by: float) -> bool:
        return k.point_edge(self._occ, ax, ay, bx, by, self.resolution)

    def valid_xy(self, x: float, y: float) -> bool:
        return k.point_free(self._occ, x, y)
