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
from torch.distributions import AffineTransform, Transform, constraints
from zuko.distributions import BoxUniform, DiagNormal, Joint
from zuko.flows.coupling import GeneralCouplingTransform
from zuko.lazy import Flow, UnconditionalDistribution, UnconditionalTransform
from zuko.transforms import (
    ComposedTransform,
    DependentTransform,
    MonotonicAffineTransform,
)
from zuko.utils import unpack

from pfdata.errors import PFError
from pfmodels.base import DRAW_THREADS, Batch, ConditionedSampler, PlannerModel, intra_op_threads
from pfmodels.condition import ConditionEncoder, check_condition, scenario_cloud
from pfmodels.heads import check_space
from pfmodels.local import ColumnCoupling
from pfmodels.registry import register
from pfmodels.transforms import CircularRQSTransform, FastCouplingTransform, FastRQSTransform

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
        """``W_c·c + b`` (only the first ``context`` features of ``c`` are the block's context)."""
        return self.first_c(c[..., : self.first_c.in_features])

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
            "local": False,
            "local_grid": 32,
            "local_bins": 32,
            "local_hidden": 128,
            "local_depth": 2,
            "local_sigma": 0.8,
            "local_context": False,
            "local_steps": 4,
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

        def bounds(lo: Tensor, span: Tensor) -> UnconditionalTransform:
            return UnconditionalTransform(
                BoundsTransform, lo, span, lin_idx, circ_idx, eps=float(hp["eps"]), buffer=True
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
        self.local = bool(hp.get("local", False))
        if self.local:
            # 2-D point robot: joint limits -> [-1, 1], the column block, then the logit.
            if not (dof == 2 and self.n_circ == 0 and int(config["workspace_dim"]) == 2):
                raise PFError("flow config: local=true needs a 2-D point robot (dof 2, 2-D workspace)")
            unit = UnconditionalTransform(
                AffineTransform,
                torch.as_tensor(-2.0 * low / (high - low) - 1.0, dtype=torch.float32),
                torch.as_tensor(2.0 / (high - low), dtype=torch.float32),
                event_dim=1,
                buffer=True,
            )
            column = ColumnCoupling(
                ctx,
                int(hp["local_grid"]),
                int(hp["local_bins"]),
                int(hp["local_hidden"]),
                int(hp["local_depth"]),
                float(hp["local_sigma"]),
                bool(hp.get("local_context", False)),
                int(hp.get("local_steps", 0)),
            )
            data_side = [unit, column, bounds(torch.full((dof,), -1.0), torch.full((dof,), 2.0))]
        else:
            lo, span = (torch.as_tensor(v, dtype=torch.float32) for v in (low, high - low))
            data_side = [bounds(lo, span)]
        self.flow = Flow([*data_side, *blocks], base)

    @property
    def blocks(self) -> list[ConditionalCoupling | ColumnCoupling]:
        """The coupling blocks with a hyper-network, data side first (inside ``self.flow``)."""
        return [t for t in self.flow.transform.transforms if isinstance(t, (ConditionalCoupling, ColumnCoupling))]

    @property
    def context_features(self) -> int:
        """Length of the flow's context vector (the density grid included when ``local``)."""
        return self.encoder.features + (self.column.extra_context if self.local else 0)

    @property
    def column(self) -> ColumnCoupling | None:
        """The local column block (``local=true``), else ``None``."""
        return self.flow.transform.transforms[1] if self.local else None

    # ------------------------------------------------------------- condition
    def context(self, batch: Batch, clouds: Tensor, use_init: Tensor, use_goal: Tensor) -> Tensor:
        """Per-row context; each distinct scene's cloud in the batch is encoded once."""
        uniq, inv = torch.unique(batch["scene"], return_inverse=True)
        codes = self.encoder.cloud(clouds[uniq])[inv]
        context = self.encoder(codes, batch["start"], batch["goal"], use_init, use_goal)
        if self.local:
            dens = self.column.density(clouds[uniq]).flatten(-2)[inv]
            context = torch.cat([context, dens], dim=-1)
        return context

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
    def query_context(self, scenario: Any, start: Any, goal: Any, condition: str) -> Tensor:
        """The context of one planning query (1-D), with the density grid when ``local``."""
        cloud = torch.from_numpy(scenario_cloud(scenario))
        context = self.encoder.query(scenario, start, goal, condition, self.dof, cloud=cloud)
        if self.local:
            context = torch.cat([context, self.column.density(cloud).flatten()])
        return context

    def latent_sampler(self, context: Tensor) -> Transform:
        """Base-to-sample-latent transform of one query (block biases, column table precomputed).

        The sample latent is the logit latent (bounded joints first), or with ``local`` the
        unit box ``[-1, 1]²``; :meth:`from_latent` maps it to configurations.
        """
        regular = [b.with_bias(b.hyper.context_bias(context)) for b in self.blocks if b is not self.column]
        if self.local:
            logit = self.flow.transform.transforms[2](context)
            return ComposedTransform(self.column(context), logit, *regular).inv
        return ComposedTransform(*regular).inv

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
        if self.local:
            return np.clip(self.low64 + self.span64 * (0.5 * (u + 1.0)), self.low64, self.low64 + self.span64)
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
            self.context = model.query_context(scenario, start, goal, condition)
            self._transform = model.latent_sampler(self.context)
        self._gen = torch.Generator().manual_seed(int(seed))

    def _draw_raw(self, n: int) -> np.ndarray:
        with torch.inference_mode():
            u = self._transform(self.model.base_sample(n, self._gen))
        return self.model.from_latent(u.numpy())
