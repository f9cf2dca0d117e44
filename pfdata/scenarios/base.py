"""The ``Scenario`` protocol: a robot in a scene, seen as a configuration space.

Every planner, expert and model talks to a scenario through this one interface:

- ``dof``, ``bounds`` (low, high arrays), ``continuous`` (which joints wrap at ±π);
- ``distance(a, b)``: over all dimensions, the shortest way round on continuous joints (Euclidean
  unless a scenario documents otherwise; it is always the metric OMPL's planners optimise);
- ``interpolate(a, b, t)``: along that shortest way, result wrapped back into the bounds;
- ``is_valid(Q)``: a batch ``(N, dof)`` -> ``(N,)`` bool (in bounds and collision-free);
- ``edge_valid(a, b)``: the straight (geodesic) motion is collision-free, checked at
  ``resolution`` (a scenario-specific default fine enough that no obstacle can be jumped);
- ``point_cloud``: the obstacle point cloud ω of fixed size used as the model's condition.

Concrete scenarios implement ``_valid_batch`` and ``_edge`` with compiled (numba) kernels and
reuse everything else here.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from pfdata.errors import PFError

#: Number of points in every obstacle point cloud ω (fixed size so that a model can batch them).
POINT_CLOUD_SIZE = 512


@runtime_checkable
class Scene(Protocol):
    """A workspace: what the robot must not touch. Serialisable to one Parquet row."""

    kind: ClassVar[str]

    def to_record(self) -> dict[str, Any]:
        """A flat dict of Arrow-friendly values (bytes, lists, numbers, strings)."""
        ...

    def obstacle_points(self, n: int, seed: int = 0) -> np.ndarray:
        """``(n, workspace_dim)`` float32 points on (or in) the obstacles, deterministic in seed."""
        ...


def wrap_angle(x: np.ndarray) -> np.ndarray:
    """Wrap angles to [-π, π)."""
    return (np.asarray(x) + np.pi) % (2.0 * np.pi) - np.pi


class Scenario(ABC):
    """A robot in a scene. Subclasses set ``name``, ``dof``, bounds and the compiled kernels."""

    name: ClassVar[str]
    #: Workspace dimension of the point cloud (2 for maps, 3 for the 6-D world).
    workspace_dim: ClassVar[int]

    def __init__(
        self,
        scene: Scene,
        low: np.ndarray,
        high: np.ndarray,
        continuous: np.ndarray | None = None,
        resolution: float | None = None,
    ) -> None:
        self.scene = scene
        self._low = np.asarray(low, dtype=np.float64)
        self._high = np.asarray(high, dtype=np.float64)
        self.dof = int(self._low.shape[0])
        if continuous is None:
            continuous = np.zeros(self.dof, dtype=bool)
        self.continuous = np.asarray(continuous, dtype=bool)
        self.resolution = float(resolution) if resolution is not None else self.default_resolution()
        if not self.resolution >= 0:
            raise PFError(f"edge resolution must be >= 0 (0 = exact where supported), got {resolution}")
        self._cloud: np.ndarray | None = None

    # ------------------------------------------------------------------ space
    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` arrays of shape ``(dof,)``."""
        return self._low.copy(), self._high.copy()

    @property
    def low(self) -> np.ndarray:
        return self._low

    @property
    def high(self) -> np.ndarray:
        return self._high

    def default_resolution(self) -> float:
        """The default edge-checking resolution of this scenario (see subclasses; 0 = exact)."""
        return 1.0

    def difference(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``b - a`` per dimension, the shortest way round on continuous joints."""
        d = np.asarray(b, dtype=np.float64) - np.asarray(a, dtype=np.float64)
        if self.continuous.any():
            d = np.where(self.continuous, wrap_angle(d), d)
        return d

    def distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray | float:
        """Euclidean distance over all dimensions (wrapped on continuous joints); broadcasts."""
        d = np.linalg.norm(self.difference(a, b), axis=-1)
        return float(d) if np.ndim(d) == 0 else d

    def wrap(self, q: np.ndarray) -> np.ndarray:
        """Map continuous joints back into [-π, π)."""
        q = np.asarray(q, dtype=np.float64)
        if self.continuous.any():
            q = np.where(self.continuous, wrap_angle(q), q)
        return q

    def interpolate(self, a: np.ndarray, b: np.ndarray, t: float | np.ndarray) -> np.ndarray:
        """The configuration a fraction ``t`` of the way from ``a`` to ``b`` (geodesic)."""
        a = np.asarray(a, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64)
        if t.ndim == 1:
            t = t[:, None]
        return self.wrap(a + t * self.difference(a, b))

    def in_bounds(self, Q: np.ndarray) -> np.ndarray:
        """``(N,)`` bool: every coordinate inside ``[low, high]``."""
        Q = np.atleast_2d(np.asarray(Q, dtype=np.float64))
        return np.all((Q >= self._low) & (Q <= self._high), axis=1)

    def sample_uniform(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``(n, dof)`` configurations drawn uniformly inside the bounds."""
        return rng.uniform(self._low, self._high, size=(n, self.dof))

    # --------------------------------------------------------------- checking
    def is_valid(self, Q: np.ndarray) -> np.ndarray:
        """``(N,)`` bool for a batch ``Q`` of shape ``(N, dof)``: in bounds and collision-free."""
        Q = np.ascontiguousarray(np.atleast_2d(Q), dtype=np.float64)
        if Q.shape[-1] != self.dof:
            raise PFError(f"{self.name}: configurations must have {self.dof} values, got {Q.shape[-1]}")
        return self._valid_batch(Q)

    def is_valid_one(self, q: np.ndarray) -> bool:
        """Validity of one configuration (fast path used by planner callbacks)."""
        return bool(self.is_valid(np.asarray(q, dtype=np.float64)[None])[0])

    def edge_valid(self, a: np.ndarray, b: np.ndarray, resolution: float | None = None) -> bool:
        """The motion from ``a`` to ``b`` (both included) is collision-free."""
        res = self.resolution if resolution is None else float(resolution)
        a = np.ascontiguousarray(a, dtype=np.float64)
        b = np.ascontiguousarray(b, dtype=np.float64)
        return bool(self._edge(a, b, res))

    def edge_valid_xy(self, *coords: float) -> bool:
        """``edge_valid`` taking the 2·dof coordinates as floats (no array building).

        Planner callbacks read states element by element; this avoids allocating arrays
        per call. Subclasses override it with a direct kernel call.
        """
        d = self.dof
        return self.edge_valid(np.array(coords[:d]), np.array(coords[d:]))

    @abstractmethod
    def _valid_batch(self, Q: np.ndarray) -> np.ndarray:
        """Compiled batch validity check of a contiguous float64 ``(N, dof)`` array."""

    @abstractmethod
    def _edge(self, a: np.ndarray, b: np.ndarray, resolution: float) -> bool:
        """Compiled edge check at the given resolution."""

    # --------------------------------------------------------------- condition
    def point_cloud(self) -> np.ndarray:
        """The obstacle point cloud ω, ``(POINT_CLOUD_SIZE, workspace_dim)`` float32 (cached)."""
        if self._cloud is None:
            self._cloud = np.asarray(self.scene.obstacle_points(POINT_CLOUD_SIZE), dtype=np.float32)
        return self._cloud

    # --------------------------------------------------------------- checks
    def check_configuration(self, q: np.ndarray, what: str = "configuration") -> np.ndarray:
        """Validate a user-given configuration: right size, finite, in bounds, collision-free.

        Returns it as a float64 array; raises :class:`PFError` with a one-line message otherwise.
        """
        try:
            q = np.asarray(q, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise PFError(f"{what}: not a list of numbers") from exc
        if q.shape[0] != self.dof:
            raise PFError(f"{what} must have {self.dof} values for scenario {self.name}, got {q.shape[0]}")
        if not np.all(np.isfinite(q)):
            raise PFError(f"{what} has non-finite values: {q.tolist()}")
        if not self.in_bounds(q)[0]:
            raise PFError(
                f"{what} {np.round(q, 4).tolist()} is outside the bounds "
                f"{np.round(self._low, 4).tolist()} .. {np.round(self._high, 4).tolist()}"
            )
        if not self.is_valid(q[None])[0]:
            raise PFError(f"{what} {np.round(q, 4).tolist()} is in collision")
        return q

    def describe(self) -> dict[str, Any]:
        """Metadata written into datasets and model cards."""
        return {
            "scenario": self.name,
            "dof": self.dof,
            "bounds": [self._low.tolist(), self._high.tolist()],
            "continuous": self.continuous.tolist(),
            "resolution": self.resolution,
        }
