"""Synthetic demonstrations for tests and benchmarks (not expert data).

Straight-line (geodesic) paths between valid start/goal pairs of real generated scenes, in the
same tensor layout as ``ds.tensors(split)``; splits are by scene like a real dataset.
"""

from __future__ import annotations

import numpy as np
import torch

import pfdata
from pfdata.problems import sample_pair
from pfmodels.condition import scenario_cloud
from pfmodels.data import TrainingData, scenario_meta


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
    rng = np.random.default_rng(seed)
    clouds, rows = (
        [],
        {s: {k: [] for k in ("q", "start", "goal", "scene", "problem", "step")} for s in ("train", "val", "test")},
    )
    meta = None
    pid = 0
    for k in range(scenes):
        sc = pfdata.scenario(name, seed=seed + k)
        meta = meta or scenario_meta(sc)
        clouds.append(scenario_cloud(sc))
        split = "train" if k < split_sizes[0] else "val" if k < sum(split_sizes) else "test"
        t = np.linspace(0.0, 1.0, steps)
        for _ in range(pairs):
            a, b = sample_pair(sc, rng)
            Q = sc.interpolate(a, b, t)
            r = rows[split]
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
    fp = f"synthetic-{name}-{scenes}-{pairs}-{steps}-{seed}"
    return TrainingData(
        meta,
        torch.from_numpy(np.stack(clouds)),
        splits,
        fp,
        f"synthetic:{name}",
        scenario_fn=lambda k: pfdata.scenario(name, seed=seed + k),
    )
