"""The benchmark's problems: which scenes, which start/goal pairs, which seeds.

Scene-seed convention (so that benchmark scenes are unseen by any model): generated benchmark
scene ``k`` of ``--seed S`` uses ``generate_scene(name, BENCH_SCENE_BASE + S * 1000 + k)``,
i.e. seeds >= 1,000,000, while dataset scenes use 32-bit seeds hashed from (seed, scene id)
(:func:`pfdata.generate.scene_seed`), equal to a benchmark seed only by a ~1e-9 chance each;
``k < 1000``. Pairs of scene ``k`` come from ``default_rng([S, k, PAIR_STREAM])``. Run seeds are
``run_seed(S, k, pair, repeat)``, shared by all planners (the same problems and the same
uniform random stream for every planner).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

import pfdata
from pfdata.errors import PFError
from pfdata.problems import sample_pair

BENCH_SCENE_BASE = 1_000_000
PAIR_STREAM = 7


@dataclass(frozen=True)
class SceneSpec:
    """A benchmark scene: generated from a seed, or read from a file."""

    scenario: str
    index: int
    seed: int | None = None
    path: str | None = None

    @property
    def source(self) -> str:
        return self.path if self.path is not None else f"generated:{self.seed}"

    def build(self):
        if self.path is not None:
            return pfdata.scenario(self.scenario, scene=self.path)
        return pfdata.scenario(self.scenario, seed=self.seed)


def scene_seed(seed: int, k: int) -> int:
    """The generation seed of benchmark scene ``k`` for benchmark seed ``seed``."""
    if not 0 <= k < 1000:
        raise PFError(f"at most 1000 generated scenes per benchmark seed, got index {k}")
    return BENCH_SCENE_BASE + int(seed) * 1000 + k


def scene_specs(scenario: str, envs: int | None, seed: int, files: list[str] | None) -> list[SceneSpec]:
    """The scenes of a benchmark: ``files`` if given, else ``envs`` generated from ``seed``."""
    if files:
        for f in files:
            if not Path(f).is_file():
                raise PFError(f"scene file not found: {f}")
        return [SceneSpec(scenario, k, path=str(f)) for k, f in enumerate(files)]
    if envs is None or envs < 1:
        raise PFError("give --scenes FILE ... or --envs E >= 1")
    if seed < 0:
        raise PFError(f"--seed must be >= 0, got {seed}")
    return [SceneSpec(scenario, k, seed=scene_seed(seed, k)) for k in range(envs)]


def pairs_for(sc, seed: int, k: int, pairs: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``pairs`` start/goal pairs of scene ``k`` (deterministic in ``seed`` and ``k``)."""
    rng = np.random.default_rng([int(seed), int(k), PAIR_STREAM])
    return [sample_pair(sc, rng) for _ in range(pairs)]


def run_seed(seed: int, k: int, pair: int, repeat: int) -> int:
    """The planner seed of one (scene, pair, repeat), the same for every planner."""
    return int(np.random.SeedSequence([int(seed), int(k), int(pair), int(repeat)]).generate_state(1)[0])
