"""The planning condition (ω, q_init, q_target) and its encoding.

ω is the obstacle point cloud of a scene (``scenario.point_cloud()``), normalised to
``[-1, 1]`` by the scene's workspace extent and encoded by a small PointNet (shared per-point
MLP + max pool). Configurations are embedded relative to the joint limits: bounded joints as
``2 (q - low) / (high - low) - 1``, continuous joints as ``(cos q, sin q)`` so that ±π is one
place. Partial conditioning zeroes q_init and/or q_target and says so in two mask flags.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from pfdata.errors import PFError
from pfmodels.heads import query_config

#: The four conditioning modes of the sampler, with their (use q_init, use q_target) flags.
CONDITIONS: dict[str, tuple[bool, bool]] = {
    "all": (True, True),
    "init": (True, False),
    "goal": (False, True),
    "none": (False, False),
}

#: Workspace box of the 6-D world (metres) when the scene does not state its own extent:
#: the TX90L's reach around its base at the origin, floor at z = 0.
DEFAULT_WORLD_EXTENT = (np.array([-1.5, -1.5, 0.0]), np.array([1.5, 1.5, 2.0]))


def check_condition(condition: str) -> tuple[bool, bool]:
    """The (use q_init, use q_target) flags of a condition name; one-line error otherwise."""
    if condition not in CONDITIONS:
        raise PFError(f"unknown condition {condition!r}: choose one of {', '.join(CONDITIONS)}")
    return CONDITIONS[condition]


def workspace_extent(scene: object) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` of the scene's workspace: the map's pixel box, a 3-D world's stated box,
    or :data:`DEFAULT_WORLD_EXTENT`."""
    if hasattr(scene, "width") and hasattr(scene, "height"):
        return np.zeros(2), np.array([float(scene.width), float(scene.height)])
    for attr in ("workspace_bounds", "extent"):
        ext = getattr(scene, attr, None)
        if callable(ext):
            ext = ext()
        if ext is not None:
            lo, hi = (np.asarray(v, dtype=np.float64) for v in ext)
            return lo, hi
    return DEFAULT_WORLD_EXTENT[0].copy(), DEFAULT_WORLD_EXTENT[1].copy()


def normalise_cloud(cloud: np.ndarray, extent: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Point cloud mapped to ``[-1, 1]`` per workspace axis (float32)."""
    lo, hi = extent
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    return (2.0 * (np.asarray(cloud, dtype=np.float64) - lo) / span - 1.0).astype(np.float32)


def scenario_cloud(scenario: object) -> np.ndarray:
    """The normalised obstacle cloud of a scenario, ``(P, workspace_dim)`` float32."""
    return normalise_cloud(scenario.point_cloud(), workspace_extent(scenario.scene))


class ConfigEmbedding(nn.Module):
    """Embeds configurations relative to the joint limits (continuous joints as cos/sin)."""

    def __init__(self, low: np.ndarray, high: np.ndarray, continuous: np.ndarray) -> None:
        super().__init__()
        continuous = np.asarray(continuous, dtype=bool)
        self.register_buffer("low", torch.as_tensor(np.asarray(low), dtype=torch.float32))
        self.register_buffer("span", torch.as_tensor(np.asarray(high) - np.asarray(low), dtype=torch.float32))
        self.register_buffer("lin", torch.as_tensor(np.nonzero(~continuous)[0], dtype=torch.long))
        self.register_buffer("circ", torch.as_tensor(np.nonzero(continuous)[0], dtype=torch.long))
        self.features = int((~continuous).sum() + 2 * continuous.sum())

    def forward(self, q: Tensor) -> Tensor:
        lin = 2.0 * (q[..., self.lin] - self.low[self.lin]) / self.span[self.lin] - 1.0
        ang = q[..., self.circ]
        return torch.cat([lin, torch.cos(ang), torch.sin(ang)], dim=-1)


class PointNetEncoder(nn.Module):
    """PointNet-style encoder of ω: shared per-point MLP, max pool, linear head."""

    def __init__(self, workspace_dim: int, widths: tuple[int, ...] = (64, 128), features: int = 64) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        d = workspace_dim
        for w in widths:
            layers += [nn.Linear(d, w), nn.ReLU()]
            d = w
        self.point_mlp = nn.Sequential(*layers)
        self.head = nn.Linear(d, features)
        self.features = features

    def forward(self, cloud: Tensor) -> Tensor:
        """``(..., P, workspace_dim)`` normalised clouds -> ``(..., features)``."""
        return self.head(self.point_mlp(cloud).amax(dim=-2))


def cloud_cells(cloud: Tensor, grid: int) -> Tensor:
    """Flat cell index (axis 0 slowest) of every point of ``(B, P, d)`` clouds in ``[-1, 1]`` on a
    ``grid`` cells-per-axis grid; points on or beyond the border go to the border cells."""
    idx = ((cloud + 1.0) * (0.5 * grid)).long().clamp_(0, grid - 1)
    flat = idx[..., 0]
    for k in range(1, cloud.shape[-1]):
        flat = flat * grid + idx[..., k]
    return flat


class GridEncoder(nn.Module):
    """Occupancy-grid encoder of ω: the cloud rasterised onto ``grid`` cells per axis, then a
    small CNN (2-D maps) or 3-D CNN (6-D worlds) and a linear head.

    Unlike PointNet's max-pooled global feature, the flattened feature map keeps *where* the
    obstacles are, which the coupling networks need to move mass off them.
    """

    def __init__(self, workspace_dim: int, grid: int = 32, channels: tuple[int, ...] = (16, 32), features: int = 128):
        super().__init__()
        if workspace_dim not in (2, 3):
            raise PFError(f"the grid encoder takes 2-D or 3-D clouds, not {workspace_dim}-D")
        if grid < 4 or grid % 4:
            raise PFError(f"grid size must be a multiple of 4 (>= 4), got {grid}")
        conv, pool = (nn.Conv2d, nn.MaxPool2d) if workspace_dim == 2 else (nn.Conv3d, nn.MaxPool3d)
        layers: list[nn.Module] = []
        c = 1
        for w in channels[:2]:
            layers += [conv(c, w, 3, padding=1), nn.ReLU(), pool(2)]
            c = w
        layers += [conv(c, 16, 1), nn.ReLU(), nn.Flatten()]
        self.net = nn.Sequential(*layers)
        self.grid, self.workspace_dim = int(grid), int(workspace_dim)
        self.head = nn.Linear(16 * (grid // 4) ** workspace_dim, features)
        self.features = features

    def rasterise(self, cloud: Tensor) -> Tensor:
        """``(B, P, d)`` clouds in ``[-1, 1]`` -> ``(B, 1, G, ..)`` 0/1 occupancy."""
        g, d = self.grid, self.workspace_dim
        occ = torch.zeros(cloud.shape[0], g**d, dtype=cloud.dtype, device=cloud.device)
        occ.scatter_(1, cloud_cells(cloud, g), 1.0)
        # axis 0 of the cloud is x: put it last so that images are (y, x) like the maps
        return occ.view(cloud.shape[0], 1, *([g] * d)).transpose(2, 1 + d) if d == 2 else occ.view(-1, 1, g, g, g)

    def forward(self, cloud: Tensor) -> Tensor:
        """``(..., P, workspace_dim)`` normalised clouds -> ``(..., features)``."""
        lead = cloud.shape[:-2]
        flat = cloud.reshape(-1, *cloud.shape[-2:])
        out = self.head(self.net(self.rasterise(flat)))
        return out.reshape(*lead, self.features)


class ConditionEncoder(nn.Module):
    """Builds the context vector ``[enc(ω), emb(q_init)·m_i, emb(q_target)·m_t, m_i, m_t]``."""

    def __init__(
        self,
        workspace_dim: int,
        low: np.ndarray,
        high: np.ndarray,
        continuous: np.ndarray,
        widths: tuple[int, ...] = (64, 128),
        features: int = 64,
        kind: str = "pointnet",
        grid: int = 32,
    ) -> None:
        super().__init__()
        if kind == "pointnet":
            self.cloud: nn.Module = PointNetEncoder(workspace_dim, widths, features)
        elif kind == "grid":
            self.cloud = GridEncoder(workspace_dim, grid if workspace_dim == 2 else min(grid, 16), widths, features)
        else:
            raise PFError(f"unknown obstacle encoder {kind!r}: choose pointnet or grid")
        self.embed = ConfigEmbedding(low, high, continuous)
        self.features = features + 2 * self.embed.features + 2

    def forward(self, cloud_code: Tensor, start: Tensor, goal: Tensor, use_init: Tensor, use_goal: Tensor) -> Tensor:
        """Context from an encoded cloud ``(..., F)``, configurations and float 0/1 flags ``(...,)``."""
        mi, mg = use_init.unsqueeze(-1), use_goal.unsqueeze(-1)
        parts = [cloud_code, self.embed(start) * mi, self.embed(goal) * mg, mi, mg]
        return torch.cat(parts, dim=-1)

    def query(
        self, scenario: object, start: object, goal: object, condition: str, dof: int, cloud: Tensor | None = None
    ) -> Tensor:
        """The context of one planning query (``condition`` says which of start/goal are used);
        ``cloud``: the scenario's normalised cloud when the caller already has it."""
        use_i, use_g = check_condition(condition)
        s = query_config(start, dof, use_i, "start")
        g = query_config(goal, dof, use_g, "goal")
        code = self.cloud(torch.from_numpy(scenario_cloud(scenario)) if cloud is None else cloud)
        return self(code, s, g, torch.tensor(float(use_i)), torch.tensor(float(use_g)))
