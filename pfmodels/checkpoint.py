"""Training checkpoints: model + optimizer state in one safetensors file, never pickle.

``checkpoint.safetensors`` holds the model tensors (``model.*``), the optimizer's per-parameter
tensors (``optim.<i>.<name>``) and, in its JSON metadata header, the loop state and the
optimizer's non-tensor state. Being one file written atomically, it is always consistent;
``checkpoint.json`` beside it is a human-readable copy of the loop state.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from pfdata.cliutil import atomic_path, write_text_atomic
from pfdata.errors import PFError

CHECKPOINT_NAME = "checkpoint.safetensors"


def save_checkpoint(
    directory: str | Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer, state: dict
) -> Path:
    """Atomically write model, optimizer and loop ``state`` (JSON-able) into ``directory``."""
    directory = Path(directory)
    tensors = {f"model.{k}": v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    opt = optimizer.state_dict()
    scalars: dict[str, dict[str, Any]] = {}
    for idx, st in opt["state"].items():
        for key, v in st.items():
            if torch.is_tensor(v):
                tensors[f"optim.{idx}.{key}"] = v.detach().contiguous().clone()
            else:
                scalars.setdefault(str(idx), {})[key] = v
    meta = {
        "state": json.dumps(state),
        "param_groups": json.dumps(opt["param_groups"]),
        "optim_scalars": json.dumps(scalars),
    }
    path = directory / CHECKPOINT_NAME
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata=meta)
    write_text_atomic(directory / "checkpoint.json", json.dumps(state, indent=1) + "\n")
    return path


def read_checkpoint_state(directory: str | Path) -> dict | None:
    """The loop state stored in ``directory``'s checkpoint, or ``None`` when there is none."""
    path = Path(directory) / CHECKPOINT_NAME
    if not path.is_file():
        return None
    try:
        with safe_open(str(path), framework="pt") as f:
            return json.loads((f.metadata() or {})["state"])
    except Exception as exc:
        raise PFError(f"corrupt training checkpoint {path}: {exc}") from exc


def load_checkpoint(directory: str | Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer) -> dict:
    """Restore model and optimizer from ``directory``'s checkpoint; returns the loop state."""
    path = Path(directory) / CHECKPOINT_NAME
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
        state = json.loads(meta["state"])
        groups = json.loads(meta["param_groups"])
        scalars = json.loads(meta["optim_scalars"])
    except Exception as exc:
        raise PFError(f"corrupt training checkpoint {path}: {exc}") from exc
    model_sd = {k[len("model.") :]: v for k, v in tensors.items() if k.startswith("model.")}
    try:
        model.load_state_dict(model_sd, strict=True)
    except RuntimeError as exc:
        raise PFError(f"training checkpoint {path} does not match the model: {str(exc).splitlines()[0]}") from exc
    opt_state: dict[int, dict[str, Any]] = {}
    for k, v in tensors.items():
        if k.startswith("optim."):
            _, idx, key = k.split(".", 2)
            opt_state.setdefault(int(idx), {})[key] = v
    for idx, st in scalars.items():
        opt_state.setdefault(int(idx), {}).update(st)
    optimizer.load_state_dict({"state": opt_state, "param_groups": groups})
    return state
