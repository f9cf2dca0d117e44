"""``4d``: the paper's movable planar arm — base (x, y) and two revolute joints θ1, θ2.

θ1 is the first link's angle in the map frame, θ2 the second link's angle relative to the
first; both are continuous (wrap at ±π). Both links (default 35 units) are checked against the
map; a link leaving the map is in collision.

Metric: Euclidean distance of the base plus the shortest angular distance of each joint,
``‖Δ(x, y)‖ + |Δθ1| + |Δθ2|`` — exactly OMPL's compound R² × SO(2) × SO(2) metric, so that the
OMPL planners optimise the same path length that we report (OMPL cannot call a Python metric).
"""

from __future__ import annotations

import numpy as np

from pfdata.scenarios import kernels2d as k
from pfdata.scenarios.base import Scenario
from pfdata.scenes.maps import OccupancyMap


class Arm4D(Scenario):
    """Movable two-link arm on an occupancy map."""

    name = "4d"
    workspace_dim = 2

    def __init__(
        self,
        scene: OccupancyMap,
        link_lengths: tuple[float, float] = (35.0, 35.0),
        resolution: float | None = None,
    ) -> None:
        self._occ = scene.occupancy
        self.l1, self.l2 = (float(v) for v in link_lengths)
        low = np.array([0.0, 0.0, -np.pi, -np.pi])
        high = np.array([scene.width, scene.height, np.pi, np.pi], float)
        super().__init__(scene, low, high, continuous=np.array([False, False, True, True]), resolution=resolution)

    def distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | float:
        """``‖Δ(x, y)‖ + |Δθ1| + |Δθ2|`` with angles the shortest way round; broadcasts."""
        d = self.difference(a, b)
        out = np.linalg.norm(d[..., :2], axis=-1) + np.abs(d[..., 2]) + np.abs(d[..., 3])
        return float(out) if np.ndim(out) == 0 else out

    def default_resolution(self) -> float:
        # No point of the arm moves more than one cell (1 unit) between checked configurations.
        return 1.0

    def _valid_batch(self, Q: np.ndarray) -> np.ndarray:
        return k.arms_valid(self._occ, Q, self.l1, self.l2)

    def _edge(self, a: np.ndarray, b: np.ndarray, resolution: float) -> bool:
        return k.arm_edge(self._occ, a[0], a[1], a[2], a[3], b[0], b[1], b[2], b[3], self.l1, self.l2, resolution)

    def edge_valid_xy(self, ax, ay, a1, a2, bx, by, b1, b2) -> bool:  # noqa: D102
        return k.arm_edge(self._occ, ax, ay, a1, a2, bx, by, b1, b2, self.l1, self.l2, self.resolution)

    def link_points(self, Q: np.ndarray) -> np.ndarray:
        """``(N, 3, 2)`` base, elbow and tip positions (for drawing)."""
        Q = np.atleast_2d(Q)
        base = Q[:, :2]
        elbow = base + self.l1 * np.stack([np.cos(Q[:, 2]), np.sin(Q[:, 2])], axis=1)
        a = Q[:, 2] + Q[:, 3]
        tip = elbow + self.l2 * np.stack([np.cos(a), np.sin(a)], axis=1)
        return np.stack([base, elbow, tip], axis=1)
