"""The CVAE sampler baseline (Ichter, Harrison & Pavone, "Learning Sampling Distributions for
Robot Motion Planning", ICRA 2018), ``arch = "cvae"``.

As in the paper: a conditional variational autoencoder whose encoder ``q(z | x, y)`` and decoder
``p(x | z, y)`` are MLPs of two 512-unit ReLU layers with dropout 0.5, latent size 3, trained on
the configurations of expert paths with the loss ``‖x − x̂‖² + β·KL(q(z | x, y) ‖ N(0, I))``,
β = 2·10⁻⁴; samples are decoder outputs for ``z ~ N(0, I)`` under the *query's* condition (no
decoder noise; dropout off at sampling).

The condition ``y`` is the flow's (:class:`pfmodels.condition.ConditionEncoder`): the learned
PointNet encoding of ω, q_init, q_target and two mask flags, with the flow's random masking of
q_init / q_target during training, so ``condition="all"|"init"|"goal"|"none"`` all work.
Configurations enter the encoder embedded like the condition (bounded joints scaled to
[-1, 1], angles as cos/sin); the decoder's outputs go through
:class:`pfmodels.heads.ConfigHead` (bounded joints by a sigmoid onto the limits, continuous
joints by ``atan2``), so samples are always inside the bounds and ±π is one place.

Likelihood: ``β·KL + ‖r‖²`` (``r`` = the residual in normalised units, half-range = 1, angles
wrapped) is, up to the factor β and a constant, the negative ELBO of a Gaussian decoder with
σ = √(β/2). :meth:`CVAEModel.loss` and :meth:`CVAEModel.nll` return exactly that negative ELBO,
in nats per configuration in the joint units (so the training loop's "NLL" for this
architecture is an upper bound on the true NLL, estimated with ``nll_samples`` draws of z and
a fixed seed; it is not comparable in tightness with the flow's exact NLL).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor

from pfdata.errors import PFError
from pfmodels.base import Batch, ConditionedSampler, PlannerModel
from pfmodels.condition import ConditionEncoder, check_condition
from pfmodels.heads import MLP, ConfigHead, check_space
from pfmodels.registry import register

#: Clamp of the encoder's log-variance (numerical safety only).
LOGVAR_RANGE = (-16.0, 8.0)


@register("cvae")
class CVAEModel(PlannerModel):
    """Conditional VAE sampler ``p(q | ω, q_init, q_target)`` (``arch = "cvae"``)."""

    card_summary = (
        "A conditional VAE sampler (Ichter et al., ICRA 2018: 2x512-unit encoder/decoder, dropout 0.5, "
        "latent 3) over configurations given (ω, q_init, q_target), trained on expert paths; a baseline "
        "of PlannerFlows (Lai et al., CoRL 2020). Its metric `val_nll_per_dim` is a negative ELBO."
    )

    @classmethod
    def default_hparams(cls) -> dict[str, Any]:
        return {
            "hidden": 512,
            "layers": 2,
            "dropout": 0.5,
            "latent": 3,
            "kl_weight": 2e-4,
            "encoder_widths": [64, 128],
            "encoder_features": 64,
            "p_drop_init": 0.25,
            "p_drop_goal": 0.25,
            "prior_sigma": 1.0,
            "nll_samples": 4,
        }

    def __init__(self, config: dict[str, Any]) -> None:
        super().__init__(config)
        hp = self.hparams
        low, high, cont, dof = check_space(config, "cvae")
        if not 0.0 <= float(hp["dropout"]) < 1.0:
            raise PFError(f"cvae config: dropout must be in [0, 1), got {hp['dropout']}")
        if int(hp["latent"]) < 1 or int(hp["hidden"]) < 1 or int(hp["layers"]) < 1:
            raise PFError("cvae config: latent, hidden and layers must be >= 1")
        if not float(hp["kl_weight"]) > 0:
            raise PFError(f"cvae config: kl_weight must be > 0, got {hp['kl_weight']}")
        self.dof = dof
        self.latent = int(hp["latent"])
        self.sigma = math.sqrt(float(hp["kl_weight"]) / 2.0)
        self.encoder = ConditionEncoder(
            int(config["workspace_dim"]), low, high, cont, tuple(hp["encoder_widths"]), int(hp["encoder_features"])
        )
        self.head = ConfigHead(low, high, cont)
        ctx = self.encoder.features
        widths = [int(hp["hidden"])] * int(hp["layers"])
        p = float(hp["dropout"])
        self.q_encoder = MLP(self.encoder.embed.features + ctx, widths, 2 * self.latent, p)
        self.decoder = MLP(self.latent + ctx, widths, self.head.outputs, p)

    # ------------------------------------------------------------- condition
    def context(self, batch: Batch, clouds: Tensor, use_init: Tensor, use_goal: Tensor) -> Tensor:
        """Per-row condition; each distinct scene's cloud in the batch is encoded once."""
        uniq, inv = torch.unique(batch["scene"], return_inverse=True)
        codes = self.encoder.cloud(clouds[uniq])[inv]
        return self.encoder(codes, batch["start"], batch["goal"], use_init, use_goal)

    def neg_elbo(self, q: Tensor, ctx: Tensor, generator: torch.Generator, use_dropout: bool) -> Tensor:
        """Single-sample negative ELBO per row (nats, joint units)."""
        h = self.q_encoder(torch.cat([self.encoder.embed(q), ctx], dim=-1), generator, use_dropout)
        mu, logvar = h[..., : self.latent], h[..., self.latent :].clamp(*LOGVAR_RANGE)
        eps = torch.randn(mu.shape, generator=generator, dtype=mu.dtype)
        z = mu + torch.exp(0.5 * logvar) * eps
        mean = self.head(self.decoder(torch.cat([z, ctx], dim=-1), generator, use_dropout))
        kl = 0.5 * (mu.pow(2) + logvar.exp() - 1.0 - logvar).sum(dim=-1)
        return self.head.gaussian_nll(q, mean, self.sigma) + kl

    # -------------------------------------------------------------- training
    def loss(self, batch: Batch, clouds: Tensor, generator: torch.Generator) -> Tensor:
        n = batch["q"].shape[0]
        mi = (torch.rand(n, generator=generator) >= float(self.hparams["p_drop_init"])).float()
        mg = (torch.rand(n, generator=generator) >= float(self.hparams["p_drop_goal"])).float()
        ctx = self.context(batch, clouds, mi, mg)
        return self.neg_elbo(batch["q"], ctx, generator, use_dropout=self.training)

    def nll(self, batch: Batch, clouds: Tensor, condition: str = "all") -> Tensor:
        """Negative ELBO (an upper bound on the NLL), dropout off, z drawn with a fixed seed."""
        use_i, use_g = check_condition(condition)
        n = batch["q"].shape[0]
        mi = torch.full((n,), float(use_i))
        mg = torch.full((n,), float(use_g))
        ctx = self.context(batch, clouds, mi, mg)
        gen = torch.Generator().manual_seed(0)
        k = max(1, int(self.hparams["nll_samples"]))
        return sum(self.neg_elbo(batch["q"], ctx, gen, use_dropout=False) for _ in range(k)) / k

    # -------------------------------------------------------------- sampling
    def sampler(
        self,
        scenario: Any,
        start: np.ndarray | None,
        goal: np.ndarray | None,
        condition: str = "all",
        seed: int = 0,
    ) -> CVAESampler:
        return CVAESampler(self, scenario, start, goal, condition, seed)


class CVAESampler(ConditionedSampler):
    """Decodes ``z ~ N(0, I)`` under one query's condition; the condition's share of the
    decoder's first layer is computed once."""

    def __init__(
        self,
        model: CVAEModel,
        scenario: Any,
        start: np.ndarray | None,
        goal: np.ndarray | None,
        condition: str = "all",
        seed: int = 0,
    ) -> None:
        model.check_scenario(scenario)
        super().__init__(scenario, seed)
        self.model = model
        self.condition = condition
        with torch.inference_mode():
            self.context = model.encoder.query(scenario, start, goal, condition, model.dof)
            self._bias = model.decoder.first_bias(self.context, model.latent)
        self._gen = torch.Generator().manual_seed(int(seed))

    def _draw_raw(self, n: int) -> np.ndarray:
        with torch.inference_mode():
            z = torch.randn(n, self.model.latent, generator=self._gen)
            raw = self.model.decoder(z, bias=self._bias)
        return self.model.head.to_numpy(raw.numpy())
