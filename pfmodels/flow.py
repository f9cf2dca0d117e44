"""PlannerFlows' conditional normalising flow Q(q | ω, q_init, q_target).

Data → latent, as a zuko :class:`~zuko.lazy.Flow`:

1. :class:`BoundsTransform` maps the joint-limit box onto an unbounded/circular latent:
   bounded joints by ``logit((q - low) / (high - low))`` (so every sample lies inside the
   limits and its log-Jacobian is part of the likelihood), continuous joints by a shift onto
   ``[-π, π)``. Bounded joints come first, continuous ones after (a fixed permutation).
2. ``blocks`` conditional coupling blocks (:class:`ConditionalCoupling`, zuko's
   :class:`~zuko.flows.coupling.GeneralCouplingTransform` with our hyper-network). Each block
   transforms a subset of joints of one kind, conditioned on all other joints and on the
   context in every block: bounded joints by GLOW/RealNVP affine couplings (or monotonic
   rational-quadratic splines with ``coupling="spline"``), continuous joints by zuko's
   circular splines (half-turn :class:`~zuko.transforms.CircularShiftTransform` composed with
   :class:`~zuko.transforms.MonotonicRQSTransform` on ``[-π, π]``, as in zuko's NCSF, Rezende
   et al. 2020). A circular spline maps ``-π`` and ``π`` to themselves, so it is a
   homeomorphism of the circle and ±π stay one place; the conditioner sees angles as
   ``(cos, sin)``. No 1×1 mixing layers: they would break the torus; the block masks are
   re-permuted every round instead.
3. Base: standard normal on the bounded joints × uniform on the circle for continuous joints
   (:class:`zuko.distributions.Joint`).

The context (encoded ω, q_init, q_target, mask flags; :mod:`pfmodels.condition`) enters each
block's first linear layer as ``W_x·x_a + (W_c·c + b)``; the bracket is computed once per
forward call, and once per query when sampling (:meth:`FlowModel.sampler`).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np
import torch
from scipy.special import expit
from torch import Tensor, nn
from torch.distributions import Transform, constraints
from zuko.distributions import BoxUniform, DiagNormal, Joint
from zuko.flows.coupling import GeneralCouplingTransform
from zuko.lazy import Flow, UnconditionalDistribution, UnconditionalTransform
from zuko.transforms import (
    CircularShiftTransform,
    ComposedTransform,
    CouplingTransform,
    DependentTransform,
    MonotonicAffineTransform,
    MonotonicRQSTransform,
)
from zuko.utils import unpack

from pfdata.errors import PFError
from pfmodels.base import DRAW_THREADS, Batch, ConditionedSampler, PlannerModel, intra_op_threads
from pfmodels.condition import ConditionEncoder, check_condition
from pfmodels.heads import check_space
from pfmodels.registry import register

TWO_PI = 2.0 * np.pi


class BoundsTransform(Transform):
    """Joint-limit box → latent (bounded joints: logit; continuous joints: shift to [-π, π)).

    The output puts the bounded joints first (index ``lin``) and the continuous ones after
    (index ``circ``). ``eps`` clamps bounded coordinates away from the limits so that data on
    a limit keeps a finite likelihood.
    """

    domain = constraints.real_vector
    codomain = constraints.real_vector
    bijective = True

    def __init__(self, low: Tensor, span: Tensor, lin: Tensor, circ: Tensor, eps: float = 1e-6) -> None:
        super().__init__()
        self.low, self.span, self.lin, self.circ, self.eps = low, span, lin, circ, float(eps)
        self.order = torch.cat([lin, circ])
        self.inverse_order = torch.argsort(self.order)

    def _call(self, q: Tensor) -> Tensor:
        s = ((q[..., self.lin] - self.low[self.lin]) / self.span[self.lin]).clamp(self.eps, 1.0 - self.eps)
        centre = self.low[self.circ] + 0.5 * self.span[self.circ]
        phi = torch.remainder(q[..., self.circ] - centre + torch.pi, TWO_PI) - torch.pi
        return torch.cat([torch.logit(s), phi], dim=-1)

    def _inverse(self, u: Tensor) -> Tensor:
        k = self.lin.numel()
        lin = self.low[self.lin] + self.span[self.lin] * torch.sigmoid(u[..., :k])
        circ = u[..., k:] + self.low[self.circ] + 0.5 * self.span[self.circ]
        return torch.cat([lin, circ], dim=-1)[..., self.inverse_order]

    def log_abs_det_jacobian(self, q: Tensor, u: Tensor) -> Tensor:
        ul = u[..., : self.lin.numel()]
        ladj = -torch.log(self.span[self.lin]) - nn.functional.logsigmoid(ul) - nn.functional.logsigmoid(-ul)
        return ladj.sum(dim=-1)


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
        clamp, cumsum = _rqs_constants(int(bins), float(slope), packed.dtype, packed.device)
        e = torch.exp(packed / (1.0 + packed.abs() * clamp))
        knots = (e[..., : 2 * bins] @ cumsum).unflatten(-1, (2, bins + 1))  # [0, cumsum] per softmax
        knots = knots * ((2.0 * bound) / knots[..., -1:]) - bound
        self.horizontal, self.vertical = knots.unbind(-2)
        self.derivatives = nn.functional.pad(e[..., 2 * bins :], (1, 1), value=1.0)  # exp(0) at the ends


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


class ContextHyper(nn.Module):
    """Coupling hyper-network with the context's share of the first layer split out.

    ``h1 = W_x·emb(x_a) + (W_c·c + b)``; :meth:`context_bias` computes the bracket, so a query's
    context costs one matrix-vector product per block, not one per sample.
    """

    def __init__(self, lin_a: int, circ_a: int, context: int, out: int, hidden: int, depth: int) -> None:
        super().__init__()
        self.lin_a, self.circ_a = lin_a, circ_a
        n_a = lin_a + circ_a
        # Features [x_a, cos x_a, sin x_a] (contiguous, cheap); a fixed column mask keeps the raw
        # value of bounded joints and only cos/sin of angles, so ±π is one input.
        if circ_a:
            keep = torch.zeros(3, n_a, dtype=torch.bool)
            keep[0, :lin_a] = True
            keep[1:, lin_a:] = True
            self.register_buffer("keep", keep.reshape(1, -1).float())
        self.first_x = nn.Linear(3 * n_a if circ_a else n_a, hidden, bias=False)
        self.first_c = nn.Linear(context, hidden)
        self.hidden = nn.ModuleList(nn.Linear(hidden, hidden) for _ in range(depth - 1))
        self.last = nn.Linear(hidden, out)
        nn.init.zeros_(self.last.weight)  # start as the identity flow
        nn.init.zeros_(self.last.bias)

    def context_bias(self, c: Tensor) -> Tensor:
        return self.first_c(c)

    def forward(self, x_a: Tensor, bias: Tensor) -> Tensor:
        w = self.first_x.weight
        if self.circ_a:
            x_a = torch.cat([x_a, torch.cos(x_a), torch.sin(x_a)], dim=-1)
            w = w * self.keep
        fused = bias.dim() == 1 and x_a.dim() == 2  # addmm: one fused call for a batch and a shared bias
        h = torch.relu_(torch.addmm(bias, x_a, w.t()) if fused else x_a @ w.t() + bias)
        for layer in self.hidden:
            h = torch.relu_(layer(h))
        return self.last(h)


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


class ConditionalCoupling(GeneralCouplingTransform):
    """One coupling block: zuko's general coupling with a :class:`ContextHyper` conditioner.

    ``mask`` is True on the constant half ``x_a``; ``kind`` is the univariate transform of the
    other half: ``"affine"``, ``"spline"`` (bounded joints) or ``"circular"``.
    """

    def __init__(
        self,
        features: int,
        context: int,
        mask: Tensor,
        kind: str,
        n_lin: int,
        hidden: int = 64,
        depth: int = 2,
        bins: int = 8,
    ) -> None:
        if kind == "affine":
            univariate, shapes = MonotonicAffineTransform, [(), ()]
        elif kind == "spline":
            univariate, shapes = partial(FastRQSTransform, bins=bins, bound=6.0), [(3 * bins - 1,)]
        elif kind == "circular":
            univariate, shapes = partial(CircularRQSTransform, bins=bins), [(3 * bins - 1,)]
        else:
            raise PFError(f"unknown coupling kind {kind!r}")
        super().__init__(features, context, mask, univariate=univariate, shapes=shapes, hidden_features=())
        self.kind = kind
        idx_a = torch.nonzero(self.mask).squeeze(-1)
        lin_a = int((idx_a < n_lin).sum())
        self.hyper = ContextHyper(
            lin_a, idx_a.numel() - lin_a, context, int((~self.mask).sum()) * self.total, hidden, depth
        )

    def meta(self, bias: Tensor, x: Tensor) -> Transform:
        phi = self.hyper(x, bias)
        phi = unpack(phi.unflatten(-1, (-1, self.total)), self.shapes)
        return DependentTransform(self.univariate(*phi), 1)

    def forward(self, c: Tensor | None = None) -> Transform:
        return self.with_bias(self.hyper.context_bias(c))

    def with_bias(self, bias: Tensor) -> Transform:
        """The block's transform for a precomputed context bias ``W_c·c + b``."""
        return FastCouplingTransform(partial(self.meta, bias), self.mask)


def block_layout(n_lin: int, n_circ: int, blocks: int, seed: int = 0) -> list[tuple[list[int], str]]:
    """Which latent dims each block transforms, and whether they are bounded or circular.

    Rounds cycle over the bounded and the continuous group; each group is split in two halves
    of a fresh permutation every round (a group of one joint is transformed whole).
    """
    groups = [("lin", list(range(n_lin))), ("circ", list(range(n_lin, n_lin + n_circ)))]
    groups = [g for g in groups if g[1]]
    rng = np.random.default_rng(seed)
    out: list[tuple[list[int], str]] = []
    r = 0
    while len(out) < blocks:
        for kind, dims in groups:
            perm = list(dims) if r == 0 else [int(v) for v in rng.permutation(dims)]
            parts = [perm] if len(perm) == 1 else [perm[: len(perm) // 2], perm[len(perm) // 2 :]]
            out += [(sorted(p), kind) for p in parts]
        r += 1
    return out[:blocks]


def _base(loc: Tensor, scale: Tensor, lower: Tensor, upper: Tensor):
    parts = []
    if loc.numel():
        parts.append(DiagNormal(loc, scale))
    if lower.numel():
        parts.append(BoxUniform(lower, upper))
    return parts[0] if len(parts) == 1 else Joint(*parts)


@register("flow")
class FlowModel(PlannerModel):
    """The conditional flow sampler (``arch = "flow"``)."""

    @classmethod
    def default_hparams(cls) -> dict[str, Any]:
        return {
            "blocks": 8,
            "hidden": 64,
            "depth": 2,
            "coupling": "affine",
            "bins": 8,
            "encoder": "pointnet",
            "grid": 32,
            "encoder_widths": [64, 128],
            "encoder_features": 64,
            "p_drop_init": 0.25,
            "p_drop_goal": 0.25,
            "prior_sigma": 1.0,
            "eps": 1e-6,
            "layout_seed": 0,
        }

    def __init__(self, config: dict[str, Any]) -> None:
        super().__init__(config)
        hp = self.hparams
        low, high, cont, dof = check_space(config, "flow")
        if dof < 2:
            raise PFError(f"flow config: a coupling flow needs dof >= 2, got {dof}")
        if hp["coupling"] not in ("affine", "spline"):
            raise PFError(f"flow config: coupling must be affine or spline, got {hp['coupling']!r}")
        self.dof, self.n_lin, self.n_circ = dof, int((~cont).sum()), int(cont.sum())
        self.low64, self.span64, self.cont = low, high - low, cont
        self.encoder = ConditionEncoder(
            int(config["workspace_dim"]),
            low,
            high,
            cont,
            tuple(hp["encoder_widths"]),
            int(hp["encoder_features"]),
            kind=str(hp.get("encoder", "pointnet")),
            grid=int(hp.get("grid", 32)),
        )
        ctx = self.encoder.features
        lin_idx = torch.as_tensor(np.nonzero(~cont)[0], dtype=torch.long)
        circ_idx = torch.as_tensor(np.nonzero(cont)[0], dtype=torch.long)
        bounds = UnconditionalTransform(
            BoundsTransform,
            torch.as_tensor(low, dtype=torch.float32),
            torch.as_tensor(high - low, dtype=torch.float32),
            lin_idx,
            circ_idx,
            eps=float(hp["eps"]),
            buffer=True,
        )
        blocks = []
        for dims, kind in block_layout(self.n_lin, self.n_circ, int(hp["blocks"]), int(hp["layout_seed"])):
            mask = torch.ones(dof, dtype=torch.bool)
            mask[dims] = False
            kind = hp["coupling"] if kind == "lin" else "circular"
            blocks.append(
                ConditionalCoupling(
                    dof, ctx, mask, kind, self.n_lin, int(hp["hidden"]), int(hp["depth"]), int(hp["bins"])
                )
            )
        base = UnconditionalDistribution(
            _base,
            torch.zeros(self.n_lin),
            torch.ones(self.n_lin),
            torch.full((self.n_circ,), -np.pi - 1e-5),
            torch.full((self.n_circ,), np.pi + 1e-5),
            buffer=True,
        )
        self.flow = Flow([bounds, *blocks], base)

    @property
    def blocks(self) -> list[ConditionalCoupling]:
        """The coupling blocks, data side first (they live inside ``self.flow``)."""
        return list(self.flow.transform.transforms)[1:]

    # ------------------------------------------------------------- condition
    def context(self, batch: Batch, clouds: Tensor, use_init: Tensor, use_goal: Tensor) -> Tensor:
        """Per-row context; each distinct scene's cloud in the batch is encoded once."""
        uniq, inv = torch.unique(batch["scene"], return_inverse=True)
        codes = self.encoder.cloud(clouds[uniq])[inv]
        return self.encoder(codes, batch["start"], batch["goal"], use_init, use_goal)

    def log_prob(self, q: Tensor, context: Tensor) -> Tensor:
        """log Q(q | context) in nats, ``(N,)``, in the units of the joint limits."""
        return self.flow(context).log_prob(q)

    # -------------------------------------------------------------- training
    def loss(self, batch: Batch, clouds: Tensor, generator: torch.Generator) -> Tensor:
        n = batch["q"].shape[0]
        mi = (torch.rand(n, generator=generator) >= float(self.hparams["p_drop_init"])).float()
        mg = (torch.rand(n, generator=generator) >= float(self.hparams["p_drop_goal"])).float()
        return -self.log_prob(batch["q"], self.context(batch, clouds, mi, mg))

    def nll(self, batch: Batch, clouds: Tensor, condition: str = "all") -> Tensor:
        use_i, use_g = check_condition(condition)
        n = batch["q"].shape[0]
        mi = torch.full((n,), float(use_i))
        mg = torch.full((n,), float(use_g))
        return -self.log_prob(batch["q"], self.context(batch, clouds, mi, mg))

    # -------------------------------------------------------------- sampling
    def latent_sampler(self, context: Tensor) -> Transform:
        """Latent-to-bounded-latent transform of one query (block biases precomputed)."""
        return ComposedTransform(*(b.with_bias(b.hyper.context_bias(context)) for b in self.blocks)).inv

    def base_sample(self, n: int, generator: torch.Generator) -> Tensor:
        """``n`` base draws (normal on bounded joints, uniform on the circle), reproducible."""
        z = torch.randn(n, self.n_lin, generator=generator)
        if self.n_circ:
            a = (torch.rand(n, self.n_circ, generator=generator) * 2.0 - 1.0) * np.pi
            z = torch.cat([z, a], dim=-1)
        return z

    def from_latent(self, u: np.ndarray) -> np.ndarray:
        """Bounded latent (bounded joints first) → configurations, in float64."""
        u = np.asarray(u, dtype=np.float64)
        q = np.empty_like(u)
        q[:, ~self.cont] = self.low64[~self.cont] + self.span64[~self.cont] * expit(u[:, : self.n_lin])
        q[:, self.cont] = u[:, self.n_lin :] + self.low64[self.cont] + 0.5 * self.span64[self.cont]
        return q

    def sampler(
        self,
        scenario: Any,
        start: np.ndarray | None,
        goal: np.ndarray | None,
        condition: str = "all",
        seed: int = 0,
        threads: int | None = DRAW_THREADS,
    ) -> FlowSampler:
        return FlowSampler(self, scenario, start, goal, condition, seed, threads=threads)


class FlowSampler(ConditionedSampler):
    """Draws from Q(q | ω, q_init, q_target) for one query; context and biases computed once."""

    def __init__(
        self,
        model: FlowModel,
        scenario: Any,
        start: np.ndarray | None,
        goal: np.ndarray | None,
        condition: str = "all",
        seed: int = 0,
        threads: int | None = DRAW_THREADS,
    ) -> None:
        model.check_scenario(scenario)
        super().__init__(scenario, seed, threads=threads)
        self.model = model
        self.condition = condition
        with torch.inference_mode(), intra_op_threads(self.threads):
            self.context = model.encoder.query(scenario, start, goal, condition, model.dof)
            self._transform = model.latent_sampler(self.context)
        self._gen = torch.Generator().manual_seed(int(seed))

    def _draw_raw(self, n: int) -> np.ndarray:
        with torch.inference_mode():
            u = self._transform(self.model.base_sample(n, self._gen))
        return self.model.from_latent(u.numpy())
