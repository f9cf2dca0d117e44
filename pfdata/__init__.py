"""pfdata: scenarios, scenes, expert demonstrations and their datasets (PlannerFlows)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pfdata.errors import PFError
from pfdata.scenarios import SCENARIO_NAMES, Scenario, Scene, generate_scene, load_scene, make_scenario

__version__ = "0.1.0"

__all__ = ["PFError", "SCENARIO_NAMES", "Scenario", "Scene", "__version__", "load", "scenario"]


def scenario(name: str, scene: Scene | str | Path | None = None, seed: int = 0, **kwargs: Any) -> Scenario:
    """The scenario ``name`` ("2d", "4d", "6d") over a scene.

    ``scene`` is a :class:`Scene`, a path (PNG for 2d/4d, JSON for 6d), or ``None`` for a scene
    generated from ``seed``. ``flip_y=True`` reads an image bottom-up.
    """
    flip_y = bool(kwargs.pop("flip_y", False))
    if scene is None:
        scene = generate_scene(name, seed)
    elif isinstance(scene, (str, Path)):
        scene = load_scene(name, scene, flip_y=flip_y)
    return make_scenario(name, scene, **kwargs)


def load(source: str | Path, revision: str | None = None):
    """Open a dataset: a directory, a hub repo id, or ``hf://datasets/<repo>``."""
    from pfdata.dataset import open_dataset

    return open_dataset(source, revision=revision)
