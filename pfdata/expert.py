"""The expert planner that produces the demonstrations: an asymptotically optimal OMPL planner
minimising path length, then path simplification, then resampling at a fixed spacing.

The planning budget is counted in planner iterations (calls of the termination condition), not
in seconds, so that a seeded process plans the same paths on any machine; ``time_limit`` is only
a safety cap (a pair that hits it is reported as unsolved). OMPL's own random generator is
process-wide: seed it with :func:`seed_ompl` before the first planner is made.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from pfdata.errors import PFError
from pfdata.ompl_bridge import OmplSpace, _ompl, path_length, path_valid, quiet_ompl
from pfdata.scenarios.base import Scenario

#: Planners the expert may use (OMPL 2.0.1 names); all minimise path length asymptotically.
EXPERT_PLANNERS = ("rrtstar", "informedrrtstar", "sorrtstar", "bitstar", "aorrtc", "bfmt")
#: Planners whose budget is a number of samples (``iterations`` = ``setNumSamples``), not iterations.
SAMPLE_BUDGET_PLANNERS = ("bfmt",)


@dataclass(frozen=True)
class ExpertConfig:
    """How the expert plans one pair.

    ``iterations``: planner iterations once a solution exists (the budget); the run goes on up
    to ``max_iterations_factor`` × that many iterations while no solution is found. ``spacing``:
    largest distance (scenario metric) between consecutive stored configurations.
    ``range``: the planner's extension range (``None`` = OMPL's default).
    """

    planner: str = "informedrrtstar"
    iterations: int = 1500
    max_iterations_factor: int = 4
    time_limit: float = 10.0
    simplify: bool = True
    spacing: float = 4.0
    range: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ExpertConfig:
        known = {k: d[k] for k in cls.__dataclass_fields__ if k in d}
        return cls(**known)

    def check(self) -> ExpertConfig:
        if self.planner not in EXPERT_PLANNERS:
            raise PFError(f"unknown expert planner {self.planner!r}: choose one of {', '.join(EXPERT_PLANNERS)}")
        if self.iterations < 1:
            raise PFError(f"expert iterations must be >= 1, got {self.iterations}")
        if not self.time_limit > 0:
            raise PFError(f"expert time limit must be > 0 s, got {self.time_limit}")
        if not self.spacing > 0:
            raise PFError(f"path spacing must be > 0, got {self.spacing}")
        if self.max_iterations_factor < 1:
            raise PFError("max_iterations_factor must be >= 1")
        return self


#: Per-scenario defaults, tuned with ``benchmarks/bench_generate.py`` (see docs/datasets.md).
DEFAULT_EXPERT: dict[str, ExpertConfig] = {
    # 1,000 iterations of Informed RRT*: mean cost 2 % above a 10x longer run (docs/datasets.md)
    "2d": ExpertConfig(planner="informedrrtstar", iterations=1000, time_limit=5.0, spacing=4.0),
    # informed samplers do not support the compound R² × SO(2)² space of the arm, and RRT*
    # leaves about half of the pairs unsolved there: bidirectional FMT* solves them all
    "4d": ExpertConfig(planner="bfmt", iterations=10000, time_limit=20.0, spacing=4.0),
    # Informed RRT* takes ~18 s a pair in 6-D; BFMT* with 8,000 samples about 2 s
    "6d": ExpertConfig(planner="bfmt", iterations=8000, time_limit=30.0, spacing=0.1),
}


def default_expert(scenario_name: str, **overrides: Any) -> ExpertConfig:
    """The default expert of a scenario, with ``overrides`` (``None`` values are ignored)."""
    base = DEFAULT_EXPERT.get(scenario_name, DEFAULT_EXPERT["6d"])
    kw = {k: v for k, v in overrides.items() if v is not None}
    return replace(base, **kw).check()


def seed_ompl(seed: int) -> bool:
    """Seed OMPL's process-wide generator; returns False when it is too late (already seeded)."""
    from ompl import util as ou

    s = int(seed) % (2**31 - 1) + 1
    ou.RNG.setSeed(s)
    return int(ou.RNG.getSeed()) == s


@dataclass
class Demonstration:
    """One expert path: ``path`` ``(L, dof)`` float64 from start to goal, resampled."""

    path: np.ndarray
    cost: float
    raw_cost: float
    planner: str
    planning_time_s: float
    simplify_time_s: float
    iterations: int
    raw_vertices: int


def resample(scenario: Scenario, path: np.ndarray, spacing: float, check: bool = False) -> np.ndarray:
    """Subdivide every segment into equal pieces no longer than ``spacing`` (vertices kept).

    Keeping the vertices means every new edge lies on an edge of the input path. With
    ``check``, a segment whose pieces do not all pass the scenario's checks (a segment grazing
    an obstacle corner, where rounding moves a piece into the obstacle) is kept whole.
    """
    path = np.asarray(path, dtype=np.float64)
    if len(path) < 2:
        return path.copy()
    out = []
    seg = np.atleast_1d(scenario.distance(path[:-1], path[1:]))
    for i in range(len(path) - 1):
        n = max(1, math.ceil(seg[i] / spacing - 1e-9))
        t = np.arange(n, dtype=np.float64) / n
        piece = scenario.interpolate(path[i], path[i + 1], t).reshape(n, -1)
        piece[0] = path[i]
        if check and n > 1 and not path_valid(scenario, np.concatenate([piece, path[i + 1 : i + 2]])):
            piece = path[i : i + 1]
        out.append(piece)
    out.append(path[-1:])
    return np.concatenate(out, axis=0)


class Expert:
    """Plans (start, goal) pairs in one scenario with one configuration."""

    def __init__(self, scenario: Scenario, config: ExpertConfig) -> None:
        self.scenario = scenario
        self.config = config.check()
        quiet_ompl()
        self.ob, self.og = _ompl()
        self.osp = OmplSpace(scenario)
        self.objective = self.ob.PathLengthOptimizationObjective(self.osp.si)

    def _planner(self):
        og, si, c = self.og, self.osp.si, self.config
        p = {
            "rrtstar": og.RRTstar,
            "informedrrtstar": og.InformedRRTstar,
            "sorrtstar": og.SORRTstar,
            "bitstar": og.BITstar,
            "aorrtc": og.AORRTC,
            "bfmt": og.BFMT,
        }[c.planner](si)
        if c.planner in SAMPLE_BUDGET_PLANNERS:
            p.setNumSamples(int(c.iterations))
        if c.range is not None and hasattr(p, "setRange"):
            p.setRange(float(c.range))
        return p

    def solve(self, start: np.ndarray, goal: np.ndarray) -> Demonstration | None:
        """The expert's path for a pair, or ``None`` when it finds none (within budget/cap)."""
        ob, og, osp, c = self.ob, self.og, self.osp, self.config
        sc = self.scenario
        start = np.asarray(start, dtype=np.float64)
        goal = np.asarray(goal, dtype=np.float64)
        pdef = ob.ProblemDefinition(osp.si)
        s, g = osp.alloc(start), osp.alloc(goal)
        pdef.setStartAndGoalStates(s, g, 1e-9)
        pdef.setOptimizationObjective(self.objective)
        planner = self._planner()
        planner.setProblemDefinition(pdef)
        planner.setup()
        count = [0]
        t0 = time.perf_counter()
        cap = t0 + c.time_limit
        budget, hard = c.iterations, c.iterations * c.max_iterations_factor

        # RRT*-family planners only add their solution to ``pdef`` when ``solve`` returns:
        # during the run, a finite best cost is what says a solution exists.
        best = getattr(planner, "bestCost", None)
        by_samples = c.planner in SAMPLE_BUDGET_PLANNERS

        def solved() -> bool:
            if best is not None:
                return math.isfinite(best().value())
            return pdef.hasExactSolution()

        def done() -> bool:
            count[0] += 1
            n = count[0]
            if n >= budget and (n >= hard or solved()):
                return True
            # the clock is read rarely: it only guards against pathological runs
            return (n & 63) == 0 and time.perf_counter() > cap

        if by_samples:
            # BFMT* ends by itself once its samples are used; a Python termination callback
            # crashes OMPL 2.0.1's BFMT* now and then (segfault), so the cap is OMPL's own timer
            planner.solve(float(c.time_limit))
        else:
            planner.solve(ob.PlannerTerminationCondition(done))
        t1 = time.perf_counter()
        if not pdef.hasExactSolution():
            return None
        path = pdef.getSolutionPath()
        raw = osp.path_to_array(path)
        raw_cost = path_length(sc, raw)
        if c.simplify:
            ps = og.PathSimplifier(osp.si, pdef.getGoal(), self.objective)
            ps.simplifyMax(path)
        t2 = time.perf_counter()
        arr = osp.path_to_array(path)
        if len(arr) < 2 or sc.distance(arr[0], start) > 1e-6 or sc.distance(arr[-1], goal) > 1e-6:
            return None
        arr[0], arr[-1] = start, goal
        if path_length(sc, arr) > raw_cost + 1e-9:  # simplification never makes it longer
            arr = raw
            arr[0], arr[-1] = start, goal
        q = resample(sc, arr, c.spacing, check=True)
        if not path_valid(sc, q):
            return None
        return Demonstration(
            path=q,
            cost=path_length(sc, q),
            raw_cost=raw_cost,
            planner=c.planner,
            planning_time_s=t1 - t0,
            simplify_time_s=t2 - t1,
            iterations=int(c.iterations) if by_samples else count[0],
            raw_vertices=len(raw),
        )
