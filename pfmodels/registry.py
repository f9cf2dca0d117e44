"""Architecture registry: ``config["arch"]`` -> :class:`~pfmodels.base.PlannerModel` subclass.

Modules register their class with ``@register("name")``; an unregistered name is looked up as
the module ``pfmodels.<name>`` (so ``cvae`` / ``mpnet`` plug in by just existing).
"""

from __future__ import annotations

import importlib
import re
from typing import Any

from pfdata.errors import PFError

FORMAT_VERSION = 1

_ARCHS: dict[str, type] = {}


def register(name: str):
    """Class decorator registering a :class:`PlannerModel` subclass under ``name``."""

    def deco(cls: type) -> type:
        cls.arch = name
        _ARCHS[name] = cls
        return cls

    return deco


def get_arch(name: str) -> type:
    """The class registered as ``name`` (importing ``pfmodels.<name>`` on first use)."""
    if name not in _ARCHS and isinstance(name, str) and re.fullmatch(r"[a-z][a-z0-9_]{0,31}", name):
        try:
            importlib.import_module(f"pfmodels.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"pfmodels.{name}":
                raise
    if name not in _ARCHS:
        known = ", ".join(sorted(_ARCHS)) or "none"
        raise PFError(f"unknown model architecture {name!r} (known: {known})")
    return _ARCHS[name]


def available() -> list[str]:
    """Names registered so far (plus the built-in flow)."""
    get_arch("flow")
    return sorted(_ARCHS)


def make_config(arch: str, meta: dict[str, Any], hparams: dict[str, Any] | None = None) -> dict[str, Any]:
    """A model config: format version, arch, the scenario's space and the hyper-parameters.

    ``meta`` holds ``scenario, dof, bounds, continuous, workspace_dim`` (see
    :meth:`pfmodels.data.TrainingData.meta`). Unknown hyper-parameters are an error.
    """
    cls = get_arch(arch)
    hp = cls.default_hparams()
    for k, v in (hparams or {}).items():
        if k not in hp:
            raise PFError(f"unknown hyper-parameter {k!r} for {arch} (known: {', '.join(sorted(hp))})")
        hp[k] = v
    return {
        "format_version": FORMAT_VERSION,
        "arch": arch,
        "scenario": meta["scenario"],
        "dof": int(meta["dof"]),
        "bounds": [list(map(float, meta["bounds"][0])), list(map(float, meta["bounds"][1]))],
        "continuous": [bool(c) for c in meta["continuous"]],
        "workspace_dim": int(meta["workspace_dim"]),
        "hparams": hp,
    }


def build(config: dict[str, Any]):
    """Instantiate the model a config describes (fresh weights)."""
    cls = get_arch(config.get("arch"))
    return cls(config)
