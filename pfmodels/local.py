"""Local obstacle features for the 2-D point robot: a coupling block that *sees the map at q*.

The flow's global obstacle code (:mod:`pfmodels.condition`) says where obstacles are only
through a 64-number summary; the coupling networks cannot carve 40 blobs out of a 256 × 256
map with it (the first 2-D models put as much mass on obstacles as uniform sampling). For a
point robot the configuration space *is* the workspace, so one block can read ω where the
sample lies:

- :class:`CloudDensity` rasterises the normalised obstacle cloud ω onto a ``grid × grid``
  histogram and smooths it with a fixed Gaussian (the cloud has 512 points: about one per
  8 × 8-pixel obstacle cell, so single cells are noisy; σ ≈ 0.8 cells ranks free against
  occupied cells with an AUC of 0.94 on the generated maps).
- :class:`ColumnCoupling` is a zuko coupling block on the *data side* of the flow, in the
  unit box (after an affine map of the joint limits onto ``[-1, 1]``, before the logit):
  it transforms y given x by a monotonic rational-quadratic spline on ``[-1, 1]`` (zuko's
  :class:`~zuko.transforms.MonotonicRQSTransform`, ``bins`` knots) whose parameters come from
  the density *column* of ω at x and the column's centre (and, with ``use_context``, the
  query context). Its
  log-Jacobian is small where the column is occupied, which is how the flow learns to move
  mass off obstacles. Because x passes through unchanged, sampling knows the column before
  it inverts the spline.

The spline depends on x only through the column (its knots linearly interpolated between
column centres: a convex combination of monotone knot sequences is again a spline on
``[-1, 1]``), so for one query the knots are a table computed once
(:meth:`ColumnCoupling.forward` with a 1-D context): ``(grid, 3, bins + 1)`` and a draw is two
rows and a lerp, or with ``steps`` (the weight rounded to multiples of 1/steps, in training too)
``(grid·(steps + 1), 3, bins + 1)`` and a draw is one row.
Training computes the same function row by row (a 2-D context). Both paths are tested to agree.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import torch
from torch import Tensor, nn
from torch.distributions import Transform
from zuko.lazy import LazyTransform
from zuko.transforms import DependentTransform

from pfdata.errors import PFError
from pfmodels.condition import cloud_cells
from pfmodels.transforms import FastCouplingTransform, KnotRQSTransform, rqs_knots


class CloudDensity(nn.Module):
    """Smoothed histogram of a normalised 2-D cloud: ``(..., P, 2)`` → ``(..., grid, grid)``.

    Indexed ``[ix, iy]``; scaled so that a cloud spread evenly over the whole box gives 1 (the
    blur is renormalised at the edges, so obstacles on the border are not halved).
    """

    def __init__(self, grid: int = 32, sigma: float = 0.8) -> None:
        super().__init__()
        if grid < 4:
            raise PFError(f"local grid must be >= 4 cells, got {grid}")
        if sigma < 0:
            raise PFError(f"local sigma must be >= 0, got {sigma}")
        self.grid = int(grid)
        r = max(1, int(np.ceil(3 * sigma)))
        x = np.arange(-r, r + 1, dtype=np.float64)
        k1 = np.exp(-0.5 * (x / sigma) ** 2) if sigma > 0 else (x == 0).astype(np.float64)
        k1 /= k1.sum()
        self.register_buffer("kernel", torch.as_tensor(np.outer(k1, k1), dtype=torch.float32)[None, None])
        self.pad = r
        # the kernel's weight inside the grid per cell: dividing by it keeps edge cells unbiased
        ones = torch.ones(1, 1, self.grid, self.grid)
        self.register_buffer("edge", nn.functional.conv2d(ones, self.kernel, padding=r)[0, 0], persistent=False)

    def forward(self, cloud: Tensor) -> Tensor:
        lead, (p, d) = cloud.shape[:-2], cloud.shape[-2:]
        if d != 2:
            raise PFError(f"local column features need a 2-D obstacle cloud, got {d}-D")
        g = self.grid
        flat = cloud.reshape(-1, p, 2)
        cells = cloud_cells(flat, g)
        hist = torch.zeros(flat.shape[0], g * g, dtype=cloud.dtype, device=cloud.device)
        hist.scatter_add_(1, cells, torch.ones_like(cells, dtype=cloud.dtype))
        dens = nn.functional.conv2d(hist.view(-1, 1, g, g), self.kernel.to(cloud.dtype), padding=self.pad)
        return (dens.view(*lead, g, g) / self.edge.to(cloud.dtype) * (g * g / max(p, 1))).contiguous()


class ColumnHyper(nn.Module):
    """MLP from one density column (+ its centre) and the context to the spline parameters;
    the context's share of the first layer is split out (as :class:`pfmodels.flow.ContextHyper`)."""

    def __init__(self, grid: int, context: int, out: int, hidden: int, depth: int) -> None:
        super().__init__()
        self.first_x = nn.Linear(grid + 1, hidden, bias=False)
        self.first_c = nn.Linear(context, hidden) if context else None
        self.first_b = None if context else nn.Parameter(torch.zeros(hidden))
        self.hidden = nn.ModuleList(nn.Linear(hidden, hidden) for _ in range(depth - 1))
        self.last = nn.Linear(hidden, out)
        nn.init.zeros_(self.last.weight)  # start as the identity spline
        nn.init.zeros_(self.last.bias)

    def context_bias(self, c: Tensor) -> Tensor:
        if self.first_c is None:
            return self.first_b.expand(*c.shape[:-1], -1)
        return self.first_c(c[..., : self.first_c.in_features])

    def forward(self, features: Tensor, bias: Tensor) -> Tensor:
        h = torch.relu(self.first_x(features) + bias)
        for layer in self.hidden:
            h = torch.relu(layer(h))
        return self.last(h)


class ColumnCoupling(LazyTransform):
    """y | x spline on the unit box, conditioned on ω's density column at x (2-D point robot).

    The context this block is given is ``[context (context features) | density (grid²)]``.
    """

    def __init__(
        self,
        context: int,
        grid: int = 32,
        bins: int = 32,
        hidden: int = 128,
        depth: int = 2,
        sigma: float = 0.8,
        use_context: bool = False,
        steps: int = 0,
    ) -> None:
        super().__init__()
        self.context_features, self.grid, self.bins = int(context), int(grid), int(bins)
        if steps < 0:
            raise PFError(f"local_steps must be >= 0, got {steps}")
        # steps > 0: the interpolation weight between two column centres is rounded to a multiple
        # of 1/steps (in training too), so one query's splines are a (grid·(steps+1))-row table
        # and a draw is one table row (no per-draw lerp); 0: exact interpolation
        self.steps = int(steps)
        self.density = CloudDensity(grid, sigma)
        # without the query context the block sees ω only through the column: it cannot
        # memorise training maps, only learn how occupancy shapes the column's density
        hyper_context = self.context_features if use_context else 0
        self.hyper = ColumnHyper(self.grid, hyper_context, 3 * self.bins - 1, int(hidden), int(depth))
        self.register_buffer("mask", torch.tensor([True, False]))  # x constant, y transformed
        centres = (torch.arange(self.grid, dtype=torch.float32) + 0.5) * (2.0 / self.grid) - 1.0
        self.register_buffer("centres", centres)

    @property
    def extra_context(self) -> int:
        """Numbers this block adds to the context: the flattened density grid."""
        return self.grid * self.grid

    def column_features(self, dens: Tensor, ix: Tensor) -> Tensor:
        """``[density column ix, centre of column ix]`` for rows of ``dens`` ``(N, G, G)`` or one ``(G, G)``."""
        col = dens[ix] if dens.dim() == 2 else dens[torch.arange(ix.shape[0], device=ix.device), ix]
        return torch.cat([col, self.centres.to(col.dtype)[ix].unsqueeze(-1)], dim=-1)

    def _lerp_index(self, x: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        t = torch.nan_to_num((x[..., 0] + 1.0) * (0.5 * self.grid) - 0.5)  # a NaN row stays NaN in y
        i0 = t.floor().clamp(0, self.grid - 1)
        w = (t - i0).clamp(0.0, 1.0).unsqueeze(-1)
        if self.steps:
            w = torch.round(w * self.steps) / self.steps
        i0 = i0.long()
        return i0, (i0 + 1).clamp_(max=self.grid - 1), w

    def _knots(self, params: Tensor) -> Tensor:
        return rqs_knots(params, self.bins, bound=1.0)

    def _spline(self, knots: Tensor) -> Transform:
        return DependentTransform(KnotRQSTransform(knots.unsqueeze(-3)), 1)

    def _meta_table(self, table: Tensor, x_a: Tensor) -> Transform:
        i0, i1, w = self._lerp_index(x_a)
        if self.steps:  # ``table`` holds every (column, step) spline: one row per draw
            return self._spline(table[i0 * (self.steps + 1) + torch.round(w[..., 0] * self.steps).long()])
        return self._spline(torch.lerp(table[i0], table[i1], w.unsqueeze(-1)))

    def _meta_rows(self, dens: Tensor, bias: Tensor, x_a: Tensor) -> Transform:
        i0, i1, w = self._lerp_index(x_a)
        k0 = self._knots(self.hyper(self.column_features(dens, i0), bias))
        k1 = self._knots(self.hyper(self.column_features(dens, i1), bias))
        return self._spline(torch.lerp(k0, k1, w.unsqueeze(-1)))

    def forward(self, c: Tensor) -> Transform:
        k, g = self.context_features, self.grid
        if c.shape[-1] != k + g * g:
            raise PFError(f"column coupling: context has {c.shape[-1]} features, expected {k + g * g}")
        bias = self.hyper.context_bias(c)
        dens = c[..., k:].unflatten(-1, (g, g))
        if c.dim() == 1:  # one query: the spline parameters of every column, once
            table = self._knots(self.hyper(self.column_features(dens, torch.arange(g, device=c.device)), bias))
            if self.steps:
                w = torch.arange(self.steps + 1, dtype=table.dtype, device=c.device) / self.steps
                nxt = table[torch.arange(1, g + 1, device=c.device).clamp_(max=g - 1)]
                table = torch.lerp(table[:, None], nxt[:, None], w[None, :, None, None]).flatten(0, 1)
            return FastCouplingTransform(partial(self._meta_table, table), self.mask)
        return FastCouplingTransform(partial(self._meta_rows, dens, bias), self.mask)
