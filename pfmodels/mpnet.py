"""The MPNet baseline's networks (Qureshi, Miao, Simeonov & Yip, "Motion Planning Networks",
ICRA 2019 / T-RO 2020), ``arch = "mpnet"``; its planner is :mod:`pfbench.mpnet`.

- **Enet**, the obstacle encoder: a contractive autoencoder on the point cloud ω (the flattened
  ``(P, workspace_dim)`` cloud, normalised to [-1, 1] like every model's, points put in a
  canonical lexicographic order first; MPNet feeds a flattened fixed-size cloud too).
  Encoder ``P·d → 512 → 256 → 128 → Z`` (PReLU), mirrored decoder; loss = reconstruction MSE +
  λ‖∂Z/∂h‖²_F of the encoder's last (linear) layer, i.e. λ·ΣW², λ = 10⁻³ (MPNet's CAE).
- **Pnet**, the planning network: a deep MLP (PReLU, dropout 0.5 on every hidden layer but the
  last) from ``[Z, current, goal]`` to the next configuration along the path. Dropout stays on
  at planning time (MPNet's source of stochasticity for re-planning), with masks drawn from a
  seeded generator, so a planner run is reproducible for a seed.

Training (end-to-end, the MPNet variant that trains Enet and Pnet jointly): rows are pairs of
consecutive configurations of one expert path (``stride`` steps apart), forwards
``(q_k, goal) → q_{k+1}`` and, for bidirectional planning, backwards ``(q_{k+1}, start) → q_k``.
The loss is MPNet's squared error read as a Gaussian NLL: ``‖r‖²/(2σ²) + const`` with ``r`` the
residual in normalised units (half-range = 1; angles wrapped), σ = ``sigma``, in nats in joint
units, plus ``cae_weight`` × the CAE loss of the batch's scenes. :meth:`MPNetModel.nll` (the
training loop's validation metric) is the Gaussian NLL with dropout off. Outputs go through
:class:`pfmodels.heads.ConfigHead`, so predictions are always inside the joint limits.

MPNet is a whole planner, not a sampling distribution: :meth:`MPNetModel.sampler` raises; use
:meth:`MPNetModel.planner_net` (or ``pfbench`` planner ``mpnet``).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from pfdata.errors import PFError
from pfmodels.base import Batch, PlannerModel
from pfmodels.condition import ConfigEmbedding, scenario_cloud
from pfmodels.heads import MLP, ConfigHead, check_space
from pfmodels.registry import register


def canonical_order(cloud: Tensor) -> Tensor:
    """Points of ``(..., P, d)`` clouds sorted lexicographically (first coordinate first)."""
    idx = torch.arange(cloud.shape[-2]).expand(cloud.shape[:-1])
    for k in reversed(range(cloud.shape[-1])):  # stable sorts, last key first
        key = torch.gather(cloud[..., k], -1, idx)
        idx = torch.gather(idx, -1, torch.sort(key, dim=-1, stable=True).indices)
    return torch.gather(cloud, -2, idx.unsqueeze(-1).expand(cloud.shape))


class ContractiveAutoencoder(nn.Module):
    """MPNet's Enet: flattened cloud → Z (encoder), Z → flattened cloud (decoder)."""

    def __init__(self, points: int, workspace_dim: int, widths: list[int], latent: int) -> None:
        super().__init__()
        self.inputs = int(points) * int(workspace_dim)
        self.points, self.workspace_dim = int(points), int(workspace_dim)
        self.encoder = MLP(self.inputs, widths, latent, activation="prelu")
        self.decoder = MLP(latent, list(reversed(widths)), self.inputs, activation="prelu")

    def flat(self, cloud: Tensor) -> Tensor:
        if tuple(cloud.shape[-2:]) != (self.points, self.workspace_dim):
            raise PFError(
                f"mpnet: point clouds must be ({self.points}, {self.workspace_dim}), got {tuple(cloud.shape[-2:])}"
            )
        return canonical_order(cloud).flatten(-2)

    def encode(self, cloud: Tensor) -> Tensor:
        return self.encoder(self.flat(cloud))

    def loss(self, cloud: Tensor, lam: float) -> tuple[Tensor, Tensor]:
        """``(Z, reconstruction MSE + λ·‖J‖²_F)``; J = Jacobian of Z w.r.t. the last hidden layer."""
        x = self.flat(cloud)
        z = self.encoder(x)
        mse = (self.decoder(z) - x).pow(2).mean()
        return z, mse + lam * self.encoder.out.weight.pow(2).sum()


@register("mpnet")
class MPNetModel(PlannerModel):
    """MPNet's Enet + Pnet (``arch = "mpnet"``)."""

    card_summary = (
        "MPNet (Qureshi et al., 2019): a contractive autoencoder of the obstacle point cloud ω and a "
        "planning network (deep MLP, dropout kept on at inference) predicting the next configuration "
        "from (encoding, current, goal), trained on consecutive expert-path configurations; used by "
        "the `pfbench` planner `mpnet`. A baseline of PlannerFlows (Lai et al., CoRL 2020). Its metric "
        "`val_nll_per_dim` is the next-configuration Gaussian NLL (σ = hparam sigma, normalised units)."
    )

    card_kind = "planning networks"
    card_usage = (
        "import pfmodels",
        "from pfbench import run_planner",
        'model = pfmodels.load("<this repo or folder>")',
        'res = run_planner("mpnet", scenario, start, goal, budget=10_000, seed=0, model=model)',
    )

    @classmethod
    def default_hparams(cls) -> dict[str, Any]:
        return {
            "points": 512,
            "cae_widths": [512, 256, 128],
            "cae_latent": 28,
            "contractive": 1e-3,
            "cae_weight": 1.0,
            "pnet_widths": [512, 512, 256, 256, 128, 64],
            "dropout": 0.5,
            "sigma": 0.05,
            "stride": 1,
            "reverse_paths": True,
            "prior_sigma": 1.0,
        }

    def __init__(self, config: dict[str, Any]) -> None:
        super().__init__(config)
        hp = self.hparams
        low, high, cont, dof = check_space(config, "mpnet")
        if not 0.0 <= float(hp["dropout"]) < 1.0:
            raise PFError(f"mpnet config: dropout must be in [0, 1), got {hp['dropout']}")
        if not float(hp["sigma"]) > 0 or int(hp["stride"]) < 1 or int(hp["cae_latent"]) < 1:
            raise PFError("mpnet config: sigma must be > 0, stride and cae_latent >= 1")
        if not hp["pnet_widths"] or not hp["cae_widths"]:
            raise PFError("mpnet config: pnet_widths and cae_widths need at least one layer")
        self.dof = dof
        self.cae = ContractiveAutoencoder(
            int(hp["points"]), int(config["workspace_dim"]), list(hp["cae_widths"]), int(hp["cae_latent"])
        )
        self.embed = ConfigEmbedding(low, high, cont)
        self.head = ConfigHead(low, high, cont)
        widths = list(hp["pnet_widths"])
        self.pnet = MLP(
            int(hp["cae_latent"]) + 2 * self.embed.features,
            widths,
            self.head.outputs,
            float(hp["dropout"]),
            activation="prelu",
            dropout_layers=max(len(widths) - 1, 0),
        )

    # ------------------------------------------------------------------ data
    def prepare_split(self, tensors: Batch) -> Batch:  # type: ignore[override]  # needs the hparams
        """``(current, goal) → q`` rows from steps ``stride`` apart on the same problem's path
        (plus the reversed pairs, towards the start, with ``reverse_paths``)."""
        q, problem, step = tensors["q"], tensors["problem"], tensors["step"]
        s = int(self.hparams["stride"])
        n = q.shape[0]
        keep = (problem[s:] == problem[:-s]) & (step[s:] == step[:-s] + s) if n > s else torch.zeros(0, dtype=bool)
        i = torch.arange(max(n - s, 0))[keep]
        if i.numel() == 0:
            raise PFError(f"mpnet: no path configurations {s} step(s) apart to train on")
        j = i + s
        rows = {"q": q[j], "current": q[i], "goal": tensors["goal"][i], "scene": tensors["scene"][i]}
        if self.hparams["reverse_paths"]:
            back = {"q": q[i], "current": q[j], "goal": tensors["start"][i], "scene": tensors["scene"][i]}
            rows = {k: torch.cat([rows[k], back[k]]) for k in rows}
        return rows

    # -------------------------------------------------------------- training
    def _check_rows(self, batch: Batch) -> None:
        if "current" not in batch:
            raise PFError("mpnet models are evaluated as planners (pfbench run --planners mpnet), not by pfmodels eval")

    def _predict(self, batch: Batch, z: Tensor, generator: torch.Generator | None, use_dropout: bool) -> Tensor:
        x = torch.cat([z, self.embed(batch["current"]), self.embed(batch["goal"])], dim=-1)
        return self.head(self.pnet(x, generator, use_dropout))

    def loss(self, batch: Batch, clouds: Tensor, generator: torch.Generator) -> Tensor:
        self._check_rows(batch)
        uniq, inv = torch.unique(batch["scene"], return_inverse=True)
        z, cae = self.cae.loss(clouds[uniq], float(self.hparams["contractive"]))
        pred = self._predict(batch, z[inv], generator, use_dropout=self.training)
        nll = self.head.gaussian_nll(batch["q"], pred, float(self.hparams["sigma"]))
        return nll + float(self.hparams["cae_weight"]) * cae

    def nll(self, batch: Batch, clouds: Tensor, condition: str = "all") -> Tensor:
        """Gaussian NLL of the next configuration (dropout off); MPNet conditions on everything."""
        self._check_rows(batch)
        if condition != "all":
            raise PFError(f"mpnet has no partial conditioning (condition {condition!r}); it needs current and goal")
        uniq, inv = torch.unique(batch["scene"], return_inverse=True)
        z = self.cae.encode(clouds[uniq])[inv]
        return self.head.gaussian_nll(batch["q"], self._predict(batch, z, None, False), float(self.hparams["sigma"]))

    # -------------------------------------------------------------- planning
    def sampler(self, scenario: Any, start: Any, goal: Any, condition: str = "all", seed: int = 0) -> Any:
        raise PFError("mpnet is a planner, not a sampler: use the pfbench planner 'mpnet'")

    def warm_up(self, scenario: Any, start: np.ndarray, goal: np.ndarray) -> None:
        """One prediction, so that a process's first timed plan does not pay torch's start-up."""
        self.planner_net(scenario, seed=0).next(np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64))

    def planner_net(self, scenario: Any, seed: int = 0, use_dropout: bool = True) -> MPNetPredictor:
        """The planning network for one scene (ω encoded once), dropout on (MPNet), seeded."""
        return MPNetPredictor(self, scenario, seed, use_dropout)


class MPNetPredictor:
    """``next(current, goal)``: one Pnet step for a scene whose encoding Z is computed once.

    The step runs in NumPy on a copy of Pnet's weights (a one-row forward pass through torch
    costs several times more in per-operation overhead); dropout masks come from a NumPy
    generator seeded with ``seed`` (``use_dropout=False`` gives the deterministic network, equal
    to :meth:`MPNetModel.nll`'s). Returns a float64 configuration inside the bounds (continuous
    joints wrapped); a non-finite prediction is replaced by a uniform draw and counted in
    :attr:`nonfinite`. ``calls`` and ``time_s`` count the forward passes and the time spent in
    them (the scene's encoding included).
    """

    def __init__(self, model: MPNetModel, scenario: Any, seed: int = 0, use_dropout: bool = True) -> None:
        t = time.perf_counter()
        model.check_scenario(scenario)
        self.model = model
        self.scenario = scenario
        self.low, self.high = (np.asarray(b, dtype=np.float64) for b in scenario.bounds)
        self.continuous = np.asarray(scenario.continuous, dtype=bool)
        self.nonfinite = 0
        self.calls = 0
        self._rng = np.random.default_rng(seed)
        net = model.pnet
        self.p = float(net.p) if use_dropout else 0.0
        self.dropout_layers = net.dropout_layers
        with torch.inference_mode():
            z = model.cae.encode(torch.from_numpy(scenario_cloud(scenario)))
            first = net.hidden[0]
            lat = z.shape[-1]
            # the encoding's share of Pnet's first layer, once per scene
            self._bias0 = (z @ first.weight[:, :lat].t() + first.bias).numpy().astype(np.float64)
            self._w0 = first.weight[:, lat:].t().numpy().astype(np.float64)
            self._layers = [
                (lin.weight.t().numpy().astype(np.float64), lin.bias.numpy().astype(np.float64))
                for lin in net.hidden[1:]
            ]
            self._slopes = [float(a.weight.reshape(-1)[0]) if isinstance(a, nn.PReLU) else 0.0 for a in net.acts]
            self._out = (net.out.weight.t().numpy().astype(np.float64), net.out.bias.numpy().astype(np.float64))
        emb = model.embed
        self._elow = emb.low.numpy().astype(np.float64)
        self._espan = emb.span.numpy().astype(np.float64)
        self._elin = emb.lin.numpy()
        self._ecirc = emb.circ.numpy()
        self.time_s = time.perf_counter() - t

    def _embed(self, q: np.ndarray) -> np.ndarray:
        lin = 2.0 * (q[self._elin] - self._elow[self._elin]) / self._espan[self._elin] - 1.0
        ang = q[self._ecirc]
        return np.concatenate([lin, np.cos(ang), np.sin(ang)])

    def _act(self, h: np.ndarray, i: int) -> np.ndarray:
        h = np.where(h >= 0.0, h, self._slopes[i] * h)
        if self.p > 0.0 and i < self.dropout_layers:
            h = h * (self._rng.random(h.shape) >= self.p) / (1.0 - self.p)
        return h

    def next(self, current: np.ndarray, goal: np.ndarray) -> np.ndarray:
        t = time.perf_counter()
        x = np.concatenate(
            [self._embed(np.asarray(current, dtype=np.float64)), self._embed(np.asarray(goal, dtype=np.float64))]
        )
        h = self._act(x @ self._w0 + self._bias0, 0)
        for i, (w, b) in enumerate(self._layers, start=1):
            h = self._act(h @ w + b, i)
        raw = h @ self._out[0] + self._out[1]
        q = self.model.head.to_numpy(raw)
        if not np.all(np.isfinite(q)):
            q = self._rng.uniform(self.low, self.high)
            self.nonfinite += 1
        np.clip(q, self.low, self.high, out=q)
        self.calls += 1
        self.time_s += time.perf_counter() - t
        return q
