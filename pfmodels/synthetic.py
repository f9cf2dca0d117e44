"""Synthetic demonstrations for tests and benchmarks (not expert data).

Configurations on real generated scenes, in the same tensor layout as ``ds.tensors(split)``;
splits are by scene like a real dataset: straight-line (geodesic) paths between valid
start/goal pairs (:func:`straight_line_data`), or configurations drawn uniformly from the free
space (:func:`free_space_data`, for Q(q | ω) alone).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
import torch

import pfdata
from pfdata.problems import sample_pair
from pfmodels.condition import scenario_cloud
from pfmodels.data import TrainingData, scenario_meta

#: One path: configurations ``(T, dof)``, its start and its goal.
Path = tuple[np.ndarray, np.ndarray, np.ndarray]


def _scene_data(
    name: str,
    scenes: int,
    seed: int,
    split_sizes: tuple[int, int],
    paths: Callable[[object, np.random.Generator], Iterator[Path]],
    fingerprint: str,
) -> TrainingData:
    """TrainingData over scenes ``seed..seed+scenes-1``; ``paths(scenario, rng)`` yields each scene's rows."""
    rng = np.random.default_rng(seed)
    clouds, meta, pid = [], None, 0
    rows = {s: {k: [] for k in ("q", "start", "goal", "scene", "problem", "step")} for s in ("train", "val", "test")}
    for k in range(scenes):
        sc = pfdata.scenario(name, seed=seed + k)
        meta = meta or scenario_meta(sc)
        clouds.append(scenario_cloud(sc))
        split = "train" if k < split_sizes[0] else "val" if k < sum(split_sizes) else "test"
        r = rows[split]
        for Q, a, b in paths(sc, rng):
            steps = Q.shape[0]
            r["q"].append(Q)
            r["start"].append(np.repeat(a[None], steps, 0))
            r["goal"].append(np.repeat(b[None], steps, 0))
            r["scene"].append(np.full(steps, k))
            r["problem"].append(np.full(steps, pid))
            r["step"].append(np.arange(steps))
            pid += 1
    splits = {}
    for s, r in rows.items():
        if not r["q"]:
            continue
        splits[s] = {
            k: torch.as_tensor(np.concatenate(v), dtype=torch.float32 if k in ("q", "start", "goal") else torch.int64)
            for k, v in r.items()
        }
    return TrainingData(
        meta,
        torch.from_numpy(np.stack(clouds)),
        splits,
        fingerprint,
        f"synthetic:{name}",
        scenario_fn=lambda k: pfdata.scenario(name, seed=seed + k),
    )


def straight_line_data(
    name: str = "2d",
    scenes: int = 6,
    pairs: int = 10,
    steps: int = 20,
    seed: int = 0,
    split_sizes: tuple[int, int] = (4, 1),
) -> TrainingData:
    """``scenes`` scenes (seeds ``seed..``), ``pairs`` pairs each, ``steps`` configurations per path.

    The first ``split_sizes[0]`` scenes are ``train``, the next ``split_sizes[1]`` ``val``, the
    rest ``test``.
    """
    t = np.linspace(0.0, 1.0, steps)

    def paths(sc, rng):
        for _ in range(pairs):
            a, b = sample_pair(sc, rng)
            yield sc.interpolate(a, b, t), a, b

    return _scene_data(name, scenes, seed, split_sizes, paths, f"synthetic-{name}-{scenes}-{pairs}-{steps}-{seed}")


def free_space_data(
    name: str = "2d", scenes: int = 6, per_scene: int = 1000, seed: int = 0, split_sizes: tuple[int, int] = (8, 1)
) -> TrainingData:
    """``per_scene`` collision-free configurations drawn uniformly on each scene (one row group
    per scene; start and goal are a valid pair, for models that need them, but carry no signal)."""

    def paths(sc, rng):
        a, b = sample_pair(sc, rng)
        Q = np.zeros((0, sc.dof))
        while Q.shape[0] < per_scene:
            X = sc.sample_uniform(rng, 2 * per_scene)
            Q = np.concatenate([Q, X[sc.is_valid(X)]])
        yield Q[:per_scene], a, b

    return _scene_data(name, scenes, seed, split_sizes, paths, f"synthetic-free-{name}-{scenes}-{per_scene}-{seed}")
