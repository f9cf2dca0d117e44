"""zuko transforms with cheaper tensor plumbing (same maths), shared by the flow's blocks.

:class:`FastRQSTransform` is zuko's monotonic rational-quadratic spline built from a packed
parameter tensor with fewer operations; :class:`FastCouplingTransform` is zuko's coupling with
``index_select``/``index_copy`` instead of advanced indexing. Both are tested against zuko.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn
from torch.distributions import Transform
from zuko.transforms import (
    CircularShiftTransform,
    ComposedTransform,
    CouplingTransform,
    MonotonicRQSTransform,
)


class FastRQSTransform(MonotonicRQSTransform):
    """zuko's monotonic rational-quadratic spline, parameterised exactly as zuko does it, from the
    packed hyper-network output ``[widths (K) | heights (K) | derivatives (K - 1)]`` (the order
    of zuko's ``unpack``), with fewer and cheaper tensor operations: one soft clamp and one
    ``exp`` over the packed tensor, and the padded cumulative sums of both softmaxes as one
    matrix product. zuko's soft clamp bounds the logits (|x| < -log(slope)/2), so the softmax
    needs no max subtraction. The spline itself (bins, forward, inverse, log-det) is zuko's.
    """

    def __init__(self, packed: Tensor, bins: int, bound: float = 5.0, slope: float = 1e-3) -> None:
        Transform.__init__(self)
        self.horizontal, self.vertical, self.derivatives = rqs_knots(packed, bins, bound, slope).unbind(-2)


class KnotRQSTransform(MonotonicRQSTransform):
    """zuko's monotonic rational-quadratic spline from ready knots ``(..., 3, K + 1)``
    (horizontal, vertical, derivatives: the output of :func:`rqs_knots`, or a convex
    combination of such outputs, which is again a valid spline on the same interval)."""

    def __init__(self, knots: Tensor) -> None:
        Transform.__init__(self)
        self.horizontal, self.vertical, self.derivatives = knots.unbind(-2)


def rqs_knots(packed: Tensor, bins: int, bound: float = 5.0, slope: float = 1e-3) -> Tensor:
    """Knots ``(..., 3, K + 1)`` of zuko's spline from packed ``[widths | heights | derivatives]``."""
    clamp, cumsum = _rqs_constants(int(bins), float(slope), packed.dtype, packed.device)
    e = torch.exp(packed / (1.0 + packed.abs() * clamp))
    knots = (e[..., : 2 * bins] @ cumsum).unflatten(-1, (2, bins + 1))  # [0, cumsum] per softmax
    knots = knots * ((2.0 * bound) / knots[..., -1:]) - bound
    derivatives = nn.functional.pad(e[..., 2 * bins :], (1, 1), value=1.0)  # exp(0) at the ends
    return torch.cat([knots, derivatives.unsqueeze(-2)], dim=-2)


_RQS_CONSTANTS: dict[tuple, tuple[Tensor, Tensor]] = {}


def _rqs_constants(bins: int, slope: float, dtype: torch.dtype, device: torch.device) -> tuple[Tensor, Tensor]:
    """Soft-clamp factors of the packed parameters and the (2K, 2(K+1)) padded-cumsum matrix."""
    key = (bins, slope, dtype, str(device))
    if key not in _RQS_CONSTANTS:
        ls = -float(np.log(slope))
        f64 = torch.float64
        clamp = torch.cat([torch.full((2 * bins,), 2.0 / ls, dtype=f64), torch.full((bins - 1,), 1.0 / ls, dtype=f64)])
        tri = torch.triu(torch.ones(bins, bins + 1, dtype=f64), diagonal=1)  # column j sums the first j entries
        cumsum = torch.block_diag(tri, tri)
        _RQS_CONSTANTS[key] = (clamp.to(dtype=dtype, device=device), cumsum.to(dtype=dtype, device=device))
    return _RQS_CONSTANTS[key]


def CircularRQSTransform(packed: Tensor, bins: int, slope: float = 1e-3) -> Transform:  # noqa: N802 (zuko's name)
    """zuko's circular spline (as in ``zuko.flows.spline``): half-turn shift, then an RQS on [-π, π]."""
    return ComposedTransform(
        CircularShiftTransform(bound=np.pi), FastRQSTransform(packed, bins, bound=np.pi, slope=slope)
    )


class FastCouplingTransform(CouplingTransform):
    """zuko's :class:`~zuko.transforms.CouplingTransform` (same maths, same ``meta``) with cheaper
    tensor plumbing: the halves are taken with ``index_select`` and put back with one
    ``index_copy`` (``x_a`` passes through unchanged), instead of advanced indexing and two
    index-puts into an empty tensor, which cost ~10x more on CPU for a (10⁴, dof) batch.
    """

    def split(self, x: Tensor) -> tuple[Tensor, Tensor]:
        return x.index_select(-1, self.idx_a), x.index_select(-1, self.idx_b)

    def _call(self, x: Tensor) -> Tensor:
        x_a, x_b = self.split(x)
        return x.index_copy(-1, self.idx_b, self.meta(x_a)(x_b))

    def _inverse(self, y: Tensor) -> Tensor:
        y_a, y_b = self.split(y)
        return y.index_copy(-1, self.idx_b, self.meta(y_a).inv(y_b))

    def call_and_ladj(self, x: Tensor) -> tuple[Tensor, Tensor]:
        x_a, x_b = self.split(x)
        y_b, ladj = self.meta(x_a).call_and_ladj(x_b)
        return x.index_copy(-1, self.idx_b, y_b), ladj
