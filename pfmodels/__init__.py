"""pfmodels: learned sampling distributions for planners (PlannerFlows' conditional flow).

``pfmodels.load("pretrained:2d" | dir | repo_id)`` returns a model with ``.config``,
``.save(dir)`` and ``.sampler(scenario, start, goal, condition, seed)``.
"""

from __future__ import annotations

from pfmodels.base import ConditionedSampler, PlannerModel
from pfmodels.registry import FORMAT_VERSION, build, get_arch, make_config, register

__all__ = [
    "FORMAT_VERSION",
    "ConditionedSampler",
    "PlannerModel",
    "build",
    "get_arch",
    "load",
    "make_config",
    "register",
]


def load(source, revision: str | None = None) -> PlannerModel:
    """A saved model: a directory, a hub repo id, or ``pretrained:2d|4d|6d``."""
    from pfmodels.io import load_model

    return load_model(source, revision=revision)
