"""Training data as the models see it: tensors per split plus normalised obstacle clouds.

Built from a :func:`pfdata.load` dataset (``ds.tensors(split)``, ``ds.clouds()``) or, in
tests, directly from tensors. Clouds are normalised once here by each scene's workspace
extent (:func:`pfmodels.condition.normalise_cloud`), exactly as the sampler does per query.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor

from pfdata.errors import PFError
from pfmodels.condition import normalise_cloud, workspace_extent


def scenario_meta(scenario: Any) -> dict[str, Any]:
    """The configuration-space description a model config stores."""
    low, high = scenario.bounds
    return {
        "scenario": scenario.name,
        "dof": int(scenario.dof),
        "bounds": [np.asarray(low).tolist(), np.asarray(high).tolist()],
        "continuous": np.asarray(scenario.continuous, dtype=bool).tolist(),
        "workspace_dim": int(scenario.workspace_dim),
    }


def fingerprint(info: dict[str, Any]) -> str:
    """A short content fingerprint of a dataset: sha256 of its checksums (or of its info)."""
    if isinstance(info.get("fingerprint"), str):
        return info["fingerprint"]
    basis = info.get("checksums") or info.get("files") or info
    return hashlib.sha256(json.dumps(basis, sort_keys=True, default=str).encode()).hexdigest()[:16]


@dataclass
class TrainingData:
    """What the training loop and the evaluation need."""

    meta: dict[str, Any]
    clouds: Tensor
    splits: dict[str, dict[str, Tensor]]
    fingerprint: str = ""
    source: str = ""
    dataset: Any = field(default=None, repr=False)
    scenario_fn: Callable[[int], Any] | None = field(default=None, repr=False)

    def scenario(self, scene: int) -> Any:
        """The scenario over scene id ``scene`` (for sample-quality metrics)."""
        if self.scenario_fn is None:
            raise PFError("this training data cannot rebuild its scenes")
        return self.scenario_fn(int(scene))

    def split(self, name: str) -> dict[str, Tensor]:
        if name not in self.splits:
            raise PFError(f"the data has no {name!r} split (has: {', '.join(self.splits)})")
        t = self.splits[name]
        if t["q"].shape[0] == 0:
            raise PFError(f"the {name!r} split is empty")
        return t


def from_dataset(ds: Any, splits: tuple[str, ...] = ("train", "val"), source: str = "") -> TrainingData:
    """TrainingData of a :func:`pfdata.load` dataset."""
    sc0 = ds.scenario(next(iter(ds.splits.get(splits[0]) or [0])))
    clouds = np.asarray(ds.clouds(), dtype=np.float32)
    norm = np.empty_like(clouds)
    for k in range(clouds.shape[0]):
        norm[k] = normalise_cloud(clouds[k], workspace_extent(ds.scene(k)))
    tensors = {}
    for name in splits:
        t = ds.tensors(name)
        tensors[name] = {k: torch.as_tensor(v) for k, v in t.items()}
    info = dict(ds.info)
    return TrainingData(
        scenario_meta(sc0), torch.from_numpy(norm), tensors, fingerprint(info), str(source), ds, ds.scenario
    )


def load_data(source: str, splits: tuple[str, ...] = ("train", "val")) -> TrainingData:
    """Open ``source`` (directory or repo id) with :func:`pfdata.load` and convert it."""
    import pfdata

    return from_dataset(pfdata.load(source), splits, source=str(source))
