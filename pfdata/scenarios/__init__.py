"""Scenario registry: ``2d`` (point robot), ``4d`` (planar arm), ``6d`` (TX90L + PR2 gripper)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pfdata.errors import PFError
from pfdata.scenarios.base import POINT_CLOUD_SIZE, Scenario, Scene

SCENARIO_NAMES = ("2d", "4d", "6d")

__all__ = [
    "POINT_CLOUD_SIZE",
    "SCENARIO_NAMES",
    "Scenario",
    "Scene",
    "check_name",
    "generate_scene",
    "load_scene",
    "make_scenario",
    "scene_from_record",
]


def check_name(name: str) -> str:
    """Return ``name`` if it is a scenario name, else raise a one-line error."""
    if name not in SCENARIO_NAMES:
        raise PFError(f"unknown scenario {name!r}: choose one of {', '.join(SCENARIO_NAMES)}")
    return name


def make_scenario(name: str, scene: Scene, **kwargs: Any) -> Scenario:
    """The scenario ``name`` over ``scene`` (kwargs: ``resolution``, robot options)."""
    check_name(name)
    if name == "2d":
        from pfdata.scenarios.point2d import Point2D

        return Point2D(scene, **kwargs)
    if name == "4d":
        from pfdata.scenarios.arm4d import Arm4D

        return Arm4D(scene, **kwargs)
    from pfdata.scenarios.tx90 import TX90

    return TX90(scene, **kwargs)


def generate_scene(name: str, seed: int, **kwargs: Any) -> Scene:
    """A procedurally generated scene for scenario ``name`` (deterministic in ``seed``)."""
    check_name(name)
    if name in ("2d", "4d"):
        from pfdata.scenes.maps import generate_blob_map

        return generate_blob_map(seed, **kwargs)
    from pfdata.scenes.world3d import generate_world

    return generate_world(seed, **kwargs)


def load_scene(name: str, path: str | Path, flip_y: bool = False) -> Scene:
    """A user-supplied scene: an image for ``2d``/``4d``, a JSON file for ``6d``."""
    check_name(name)
    if name in ("2d", "4d"):
        from pfdata.scenes.maps import load_map_image

        return load_map_image(path, flip_y=flip_y)
    from pfdata.scenes.world3d import load_world_json

    return load_world_json(path)


def scene_from_record(rec: dict[str, Any]) -> Scene:
    """Rebuild a scene from a row of a dataset's scenes table."""
    kind = rec.get("kind")
    if kind == "map":
        from pfdata.scenes.maps import OccupancyMap

        return OccupancyMap.from_record(rec)
    if kind == "world3d":
        from pfdata.scenes.world3d import World3D

        return World3D.from_record(rec)
    raise PFError(f"unknown scene kind {kind!r}")
