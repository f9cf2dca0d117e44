"""Planning problems: valid (q_init, q_target) pairs in a scenario."""

from __future__ import annotations

import numpy as np

from pfdata.errors import PFError
from pfdata.scenarios.base import Scenario


def sample_pair(
    scenario: Scenario,
    rng: np.random.Generator,
    max_tries: int = 100_000,
    batch: int = 256,
) -> tuple[np.ndarray, np.ndarray]:
    """A start/goal pair: both collision-free, not joined by one straight valid edge, and in
    the same free component where the scenario can tell (the point robot's 4-connected free
    cells); elsewhere the expert's solving the pair is the proof of connection.
    """
    labels = None
    if scenario.name == "2d":
        labels = scenario.scene.free_components()
    tries = 0
    while tries < max_tries:
        Q = scenario.sample_uniform(rng, batch)
        Q = Q[scenario.is_valid(Q)]
        for i in range(0, len(Q) - 1, 2):
            tries += 1
            a, b = Q[i], Q[i + 1]
            if labels is not None and labels[int(a[1]), int(a[0])] != labels[int(b[1]), int(b[0])]:
                continue
            if scenario.edge_valid(a, b):
                continue
            return a, b
        tries += 1
    raise PFError(f"no valid start/goal pair found in {max_tries} tries: the scene may be too cluttered")
