"""What every learned sampler shares: the model base class and the conditioned sampler.

A :class:`PlannerModel` is an ``nn.Module`` built from one JSON-able ``config`` dict (see
:func:`pfmodels.registry.build`). The training loop (:mod:`pfmodels.train`) only needs
:meth:`PlannerModel.prepare_split`, :meth:`PlannerModel.loss` and :meth:`PlannerModel.nll`;
planners only need :meth:`PlannerModel.sampler`.
"""

from __future__ import annotations

import contextlib
from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor, nn

from pfdata.errors import PFError

Batch = dict[str, Tensor]

#: torch intra-op threads while a sampler draws. The draws are many small tensor operations; with
#: two OpenMP threads and the other core busy (a shared machine, parallel planner workers) they
#: run 20-70x slower than on one thread, and on an idle core one thread is nearly as fast.
DRAW_THREADS = 1


@contextlib.contextmanager
def intra_op_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch intra-op threads (``None``: leave torch's setting)."""
    old = torch.get_num_threads()
    if n is None or n == old:
        yield
        return
    torch.set_num_threads(int(n))
    try:
        yield
    finally:
        torch.set_num_threads(old)


class ConditionedSampler(ABC):
    """Draws configurations for one planning query; the condition is encoded once.

    ``draw(n)`` returns ``(n, dof)`` float64, always finite and inside the scenario's bounds
    (continuous joints wrapped to ``[-π, π)``); non-finite draws are replaced by uniform ones
    and counted in :attr:`nonfinite`. Deterministic for a seed. ``threads``: torch intra-op
    threads while drawing (:data:`DRAW_THREADS`; ``None`` keeps torch's setting).
    """

    def __init__(self, scenario: Any, seed: int = 0, threads: int | None = DRAW_THREADS) -> None:
        if threads is not None and int(threads) < 1:
            raise PFError(f"sampler threads must be >= 1 (or None), got {threads}")
        self.threads = None if threads is None else int(threads)
        self.scenario = scenario
        self.low, self.high = (np.asarray(b, dtype=np.float64) for b in scenario.bounds)
        self.continuous = np.asarray(scenario.continuous, dtype=bool)
        self.nonfinite = 0
        self.drawn = 0
        self._rng = np.random.default_rng(seed)

    @abstractmethod
    def _draw_raw(self, n: int) -> np.ndarray:
        """``(n, dof)`` raw model draws (may contain non-finite values)."""

    def draw(self, n: int) -> np.ndarray:
        """``n`` configurations, finite and inside the bounds."""
        n = int(n)
        if n < 0:
            raise PFError(f"number of samples must be >= 0, got {n}")
        if n == 0:
            return np.zeros((0, self.low.shape[0]))
        with intra_op_threads(self.threads):
            Q = np.array(self._draw_raw(n), dtype=np.float64, copy=True)
        bad = ~np.isfinite(Q).all(axis=1)
        if bad.any():
            k = int(bad.sum())
            Q[bad] = self._rng.uniform(self.low, self.high, size=(k, Q.shape[1]))
            self.nonfinite += k
        if self.continuous.any():
            c = self.continuous
            Q[:, c] = (Q[:, c] + np.pi) % (2.0 * np.pi) - np.pi
        np.clip(Q, self.low, self.high, out=Q)
        self.drawn += n
        return Q


class PlannerModel(nn.Module, ABC):
    """Base class of the registered architectures (``config["arch"]``)."""

    arch: ClassVar[str]

    def __init__(self, config: dict[str, Any]) -> None:
        super().__init__()
        self.config = config

    # ----------------------------------------------------------------- config
    @classmethod
    def default_hparams(cls) -> dict[str, Any]:
        """Architecture hyper-parameters and their defaults (stored in ``config["hparams"]``)."""
        return {}

    @property
    def hparams(self) -> dict[str, Any]:
        return self.config["hparams"]

    # ------------------------------------------------------------------ data
    @classmethod
    def prepare_split(cls, tensors: Batch) -> Batch:
        """Rows the training loop batches over, from ``ds.tensors(split)`` (all same length).

        The default keeps ``q, start, goal, scene``; MPNet-like models pair steps here.
        """
        return {k: tensors[k] for k in ("q", "start", "goal", "scene")}

    # -------------------------------------------------------------- training
    @abstractmethod
    def loss(self, batch: Batch, clouds: Tensor, generator: torch.Generator) -> Tensor:
        """Per-row training loss ``(B,)`` in nats (random condition masking uses ``generator``)."""

    @abstractmethod
    def nll(self, batch: Batch, clouds: Tensor, condition: str = "all") -> Tensor:
        """Per-row negative log-likelihood ``(B,)`` in nats (summed over dimensions)."""

    def prior_penalty(self, n_train: int) -> Tensor:
        """The Gaussian weight prior of the MAP loss per training sample: ‖θ‖² / (2σ² N)."""
        sigma = float(self.hparams.get("prior_sigma", 1.0))
        sq = sum((p * p).sum() for p in self.parameters() if p.requires_grad)
        return sq / (2.0 * sigma * sigma * max(int(n_train), 1))

    # -------------------------------------------------------------- sampling
    def check_scenario(self, scenario: Any) -> None:
        """One-line error unless ``scenario`` is the one this model was trained for."""
        cfg = self.config
        if int(scenario.dof) != int(cfg["dof"]):
            raise PFError(
                f"model for scenario {cfg['scenario']} ({cfg['dof']} dof) cannot sample "
                f"scenario {scenario.name} ({scenario.dof} dof)"
            )
        if scenario.name != cfg["scenario"]:
            raise PFError(f"model was trained for scenario {cfg['scenario']}, not {scenario.name}")

    @abstractmethod
    def sampler(
        self,
        scenario: Any,
        start: np.ndarray | None,
        goal: np.ndarray | None,
        condition: str = "all",
        seed: int = 0,
    ) -> ConditionedSampler:
        """A :class:`ConditionedSampler` for one query (condition encoded once)."""

    def warm_up(self, scenario: Any, start: np.ndarray, goal: np.ndarray) -> None:
        """Run the model once on a query so that a process's first timed use does not pay torch's
        one-off start-up (~1 s for the first draw in a fresh process)."""
        self.sampler(scenario, start, goal, condition="all", seed=0).draw(16)

    # ------------------------------------------------------------------ files
    def save(self, directory: str | Path, card: dict[str, Any] | None = None) -> Path:
        """Write ``config.json``, ``model.safetensors`` and ``README.md`` into ``directory``."""
        from pfmodels.io import save_model

        return save_model(self, directory, card=card)
