"""Building blocks of the baseline networks (CVAE sampler, MPNet): MLPs and the output head.

- :class:`MLP`: linear layers with ReLU or PReLU and dropout whose masks come from an explicit
  ``torch.Generator`` (so training resumes bit-for-bit and MPNet's inference-time dropout is
  reproducible for a seed); the first layer can take a precomputed share of its input
  (``W_c·c + b``) so that a query's condition is encoded once.
- :class:`ConfigHead`: raw network outputs → configurations inside the joint limits (bounded
  joints ``low + span·sigmoid(u)``, continuous joints ``atan2(s, c)`` from a 2-vector, so ±π is
  one place), and the Gaussian negative log-likelihood of a configuration around a predicted
  one in normalised units (half the joint range = 1; angles: wrapped difference / π).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from scipy.special import expit
from torch import Tensor, nn

from pfdata.errors import PFError


def check_space(config: dict, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """``(low, high, continuous, dof)`` of a model config; one-line error when inconsistent."""
    low = np.asarray(config["bounds"][0], dtype=np.float64)
    high = np.asarray(config["bounds"][1], dtype=np.float64)
    cont = np.asarray(config["continuous"], dtype=bool)
    dof = int(config["dof"])
    if low.shape != (dof,) or high.shape != (dof,) or cont.shape != (dof,) or dof < 1:
        raise PFError(f"{what} config: bounds/continuous must have dof = {dof} (>= 1) entries")
    if not np.all(high > low):
        raise PFError(f"{what} config: every upper bound must exceed its lower bound")
    if cont.any() and not np.allclose(high[cont] - low[cont], 2.0 * np.pi, atol=1e-6):
        raise PFError(f"{what} config: continuous joints must span exactly 2π")
    return low, high, cont, dof


def query_config(q: np.ndarray | None, dof: int, used: bool, what: str) -> Tensor:
    """A query's start/goal as a float32 tensor (zeros when absent and unused); one-line errors."""
    if q is None:
        if used:
            raise PFError(f"condition needs a {what} configuration")
        return torch.zeros(dof)
    arr = np.asarray(q, dtype=np.float64).reshape(-1)
    if arr.shape[0] != dof or not np.all(np.isfinite(arr)):
        raise PFError(f"{what} must be {dof} finite numbers, got {arr.tolist()}")
    return torch.as_tensor(arr, dtype=torch.float32)


def dropout(x: Tensor, p: float, generator: torch.Generator | None) -> Tensor:
    """Inverted dropout with masks drawn from ``generator`` (``p = 0`` is the identity)."""
    if p <= 0.0:
        return x
    keep = torch.rand(x.shape, generator=generator, dtype=x.dtype) >= p
    return x * keep / (1.0 - p)


class MLP(nn.Module):
    """``in → widths… → out``; hidden layers ReLU/PReLU, dropout ``p`` after the first
    ``dropout_layers`` hidden layers (all of them by default)."""

    def __init__(
        self,
        inputs: int,
        widths: list[int] | tuple[int, ...],
        outputs: int,
        p: float = 0.0,
        activation: str = "relu",
        dropout_layers: int | None = None,
    ) -> None:
        super().__init__()
        if not widths:
            raise PFError("an MLP needs at least one hidden layer")
        if activation not in ("relu", "prelu"):
            raise PFError(f"unknown activation {activation!r} (relu or prelu)")
        dims = [int(inputs), *(int(w) for w in widths)]
        self.hidden = nn.ModuleList(nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:], strict=True))
        self.acts = nn.ModuleList((nn.PReLU() if activation == "prelu" else nn.ReLU()) for _ in widths)
        self.out = nn.Linear(dims[-1], int(outputs))
        self.p = float(p)
        self.dropout_layers = len(widths) if dropout_layers is None else int(dropout_layers)

    def first_bias(self, cond: Tensor, split: int) -> Tensor:
        """``W[:, split:]·cond + b``: the first layer's share of the inputs after column ``split``."""
        lin = self.hidden[0]
        return cond @ lin.weight[:, split:].t() + lin.bias

    def forward(
        self,
        x: Tensor,
        generator: torch.Generator | None = None,
        use_dropout: bool = False,
        bias: Tensor | None = None,
    ) -> Tensor:
        """With ``bias`` (from :meth:`first_bias`), ``x`` is only the leading input columns."""
        for i, (lin, act) in enumerate(zip(self.hidden, self.acts, strict=True)):
            if i == 0 and bias is not None:
                x = x @ lin.weight[:, : x.shape[-1]].t() + bias
            else:
                x = lin(x)
            x = act(x)
            if use_dropout and i < self.dropout_layers:
                x = dropout(x, self.p, generator)
        return self.out(x)


class ConfigHead(nn.Module):
    """Raw outputs ``(…, n_lin + 2·n_circ)`` → configurations ``(…, dof)`` inside the limits."""

    def __init__(self, low: np.ndarray, high: np.ndarray, continuous: np.ndarray) -> None:
        super().__init__()
        cont = np.asarray(continuous, dtype=bool)
        self.low64 = np.asarray(low, dtype=np.float64)
        self.span64 = np.asarray(high, dtype=np.float64) - self.low64
        self.cont = cont
        self.n_lin, self.n_circ = int((~cont).sum()), int(cont.sum())
        self.outputs = self.n_lin + 2 * self.n_circ
        self.dof = cont.shape[0]
        self.register_buffer("low", torch.as_tensor(self.low64, dtype=torch.float32))
        self.register_buffer("span", torch.as_tensor(self.span64, dtype=torch.float32))
        self.register_buffer("lin", torch.as_tensor(np.nonzero(~cont)[0], dtype=torch.long))
        self.register_buffer("circ", torch.as_tensor(np.nonzero(cont)[0], dtype=torch.long))
        # [bounded joints…, continuous joints…] → joint order
        self.order = torch.as_tensor(np.argsort(np.concatenate([np.nonzero(~cont)[0], np.nonzero(cont)[0]])))
        #: log-Jacobian from normalised units (half-range = 1) to joint units, summed.
        self.log_half_span = float(np.sum(np.log(self.span64 / 2.0)))

    def forward(self, raw: Tensor) -> Tensor:
        """Configurations as a float32 tensor (differentiable)."""
        k, m = self.n_lin, self.n_circ
        parts = [self.low[self.lin] + self.span[self.lin] * torch.sigmoid(raw[..., :k])]
        if m:
            centre = self.low[self.circ] + 0.5 * self.span[self.circ]
            parts.append(centre + torch.atan2(raw[..., k + m :], raw[..., k : k + m]))
        return torch.cat(parts, dim=-1)[..., self.order]

    def to_numpy(self, raw: np.ndarray) -> np.ndarray:
        """The same map in float64 (for drawing: a float32 sigmoid would round onto the limits)."""
        raw = np.asarray(raw, dtype=np.float64)
        k, m = self.n_lin, self.n_circ
        q = np.empty(raw.shape[:-1] + (self.dof,))
        q[..., ~self.cont] = self.low64[~self.cont] + self.span64[~self.cont] * expit(raw[..., :k])
        if m:
            centre = self.low64[self.cont] + 0.5 * self.span64[self.cont]
            ang = np.arctan2(raw[..., k + m :], raw[..., k : k + m])
            q[..., self.cont] = (ang + np.pi) % (2.0 * np.pi) - np.pi + centre
        return q

    def residual(self, q: Tensor, mean: Tensor) -> Tensor:
        """``q - mean`` in normalised units (half-range = 1; angles wrapped, / π)."""
        d = q - mean
        if self.n_circ:
            wrapped = torch.remainder(d[..., self.circ] + torch.pi, 2.0 * torch.pi) - torch.pi
            d = d.index_copy(-1, self.circ, wrapped)
        return d / (0.5 * self.span)

    def gaussian_nll(self, q: Tensor, mean: Tensor, sigma: float) -> Tensor:
        """``-log N(q; mean, σ²)`` per row, σ in normalised units, density in joint units (nats)."""
        r = self.residual(q, mean)
        const = self.dof * (math.log(sigma) + 0.5 * math.log(2.0 * math.pi)) + self.log_half_span
        return 0.5 * (r / sigma).pow(2).sum(dim=-1) + const
