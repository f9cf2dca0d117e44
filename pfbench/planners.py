"""One entry point for every planner: :func:`run_planner` -> :class:`PlanResult`.

Planner names are ``<base>[-<sampler>]``: bases ``rrtstar``, ``birrtstar``, ``informedrrtstar``
(:data:`BASES`); no suffix = uniform sampling, ``-flow`` / ``-cvae`` = a learned sampler from a
model of that architecture (:data:`LEARNED_SUFFIXES` maps suffix -> ``config["arch"]``), mixed
with uniform at ε = 0.1. Whole planners that bring their own sampling (MPNet) register with
:func:`register_planner`. Every run reports the same counters (:mod:`pfbench.recorder`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pfbench.recorder import RunRecorder
from pfbench.samplers import EPSILON, InformedSet, MixtureSampler, ProposalStream, UniformSampler
from pfbench.trace import RunTrace
from pfdata.errors import PFError
from pfdata.ompl_bridge import path_length

#: Base planners: name -> (paper label, informed, bidirectional).
BASES: dict[str, tuple[str, bool, bool]] = {
    "rrtstar": ("RRT*", False, False),
    "birrtstar": ("Bi.RRT*", False, True),
    "informedrrtstar": ("In.RRT*", True, False),
}
#: Learned-sampler suffix -> model architecture (``config["arch"]``).
LEARNED_SUFFIXES: dict[str, str] = {"flow": "flow", "cvae": "cvae"}
#: Whole planners registered by other modules: name -> callable(scenario, start, goal, budget, seed, model, **kw).
EXTRA_PLANNERS: dict[str, Callable[..., PlanResult]] = {}
#: Whole planners in their own module, imported (and so registered) on first use: name -> module.
LAZY_PLANNERS: dict[str, str] = {"mpnet": "pfbench.mpnet"}
#: Default steering range (OMPL ``setRange``) per scenario, in the scenario's metric.
DEFAULT_RANGE = {"2d": 10.0, "4d": 15.0, "6d": 1.0}
#: OMPL's usual goal bias, kept for the RRT* variants.
GOAL_BIAS = 0.05

#: Result columns of the contract (in order), then ours.
RESULT_COLUMNS = (
    "success",
    "nodes",
    "samples",
    "invalid_obstacles",
    "invalid_connections",
    "first_solution_time_s",
    "first_solution_cost",
    "first_solution_samples",
    "final_cost",
    "wall_time_s",
    "sampling_time_s",
)
#: Every column the contract names for ``results.parquet``, in order (run identity, then the counters).
CONTRACT_COLUMNS = ("run_id", "scenario", "scene", "pair", "repeat", "planner", "seed", *RESULT_COLUMNS)
EXTRA_COLUMNS = (
    "other_samples",
    "informed_rejections",
    "proposal_time_s",
    "nonfinite",
    "uniform_share",
    "stop_reason",
)


def register_planner(name: str, fn: Callable[..., PlanResult]) -> None:
    """Register a whole planner (e.g. ``mpnet``) under ``name``."""
    EXTRA_PLANNERS[name] = fn


def parse_planner(name: str) -> tuple[str, str]:
    """``"rrtstar-flow"`` -> ``("rrtstar", "flow")``; ``"rrtstar"`` -> ``("rrtstar", "uniform")``."""
    if name not in EXTRA_PLANNERS and name in LAZY_PLANNERS:
        import importlib

        importlib.import_module(LAZY_PLANNERS[name])
    if name in EXTRA_PLANNERS:
        return name, "own"
    base, _, suffix = name.partition("-")
    if base not in BASES or (suffix and suffix not in LEARNED_SUFFIXES):
        known = sorted(
            {*BASES, *(f"{b}-{s}" for b in BASES for s in LEARNED_SUFFIXES), *EXTRA_PLANNERS, *LAZY_PLANNERS}
        )
        raise PFError(f"unknown planner {name!r}: choose from {', '.join(known)}")
    return base, (suffix or "uniform")


def needs_model(name: str) -> bool:
    """Whether planner ``name`` draws from a learned model."""
    _, sampler = parse_planner(name)
    return sampler in LEARNED_SUFFIXES or name in EXTRA_PLANNERS


@dataclass
class PlanResult:
    """The outcome of one run: the contract's result columns, path, curve, trace, meta."""

    success: bool
    nodes: int
    samples: int
    invalid_obstacles: int
    invalid_connections: int
    first_solution_time_s: float
    first_solution_cost: float
    first_solution_samples: int
    final_cost: float
    wall_time_s: float
    sampling_time_s: float
    other_samples: int = 0
    informed_rejections: int = 0
    proposal_time_s: float = 0.0
    nonfinite: int = 0
    uniform_share: float = math.nan
    #: why the run ended: ``budget`` (reached), ``time_limit`` (ran out), or ``planner`` (it ended on
    #: its own before either: MPNet once its neural planner has a path)
    stop_reason: str = "budget"
    path: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    curve: list[dict] = field(default_factory=list)
    trace: RunTrace | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_recorder(
        cls,
        rec: RunRecorder,
        scenario: Any,
        path: np.ndarray,
        wall_time_s: float,
        sampling_time_s: float,
        meta: dict[str, Any],
        budget: int,
        finished: bool = False,
        **extra: Any,
    ) -> PlanResult:
        """A finished run's result: counters and curve from ``rec``, success and cost from ``path``.

        ``finished``: the planner ended on its own (before the ``budget`` and the time limit).
        """
        stop = "budget" if rec.nodes >= budget else "planner" if finished else "time_limit"
        return cls(
            success=bool(len(path) > 0),
            nodes=rec.nodes,
            samples=rec.samples,
            invalid_obstacles=rec.invalid_obstacles,
            invalid_connections=rec.invalid_connections,
            first_solution_time_s=rec.first_time,
            first_solution_cost=rec.first_cost,
            first_solution_samples=rec.first_samples,
            final_cost=path_length(scenario, path) if len(path) else math.inf,
            wall_time_s=wall_time_s,
            sampling_time_s=sampling_time_s,
            other_samples=rec.other,
            informed_rejections=rec.informed_rejections,
            path=path,
            curve=rec.curve,
            trace=rec.trace.finish() if rec.trace is not None else None,
            meta=meta,
            stop_reason=stop,
            **extra,
        )

    def row(self) -> dict[str, Any]:
        """The result columns as a flat dict (plus ``planner``, ``sampler``, ``seed``)."""
        out = {k: getattr(self, k) for k in RESULT_COLUMNS + EXTRA_COLUMNS}
        out.update(planner=self.meta.get("planner"), sampler=self.meta.get("sampler"), seed=self.meta.get("seed"))
        return out


def versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {}
    for pkg in ("plannerflows", "ompl", "numpy", "numba", "torch"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "missing"
    return out


def _learned_sampler(model: Any, suffix: str, scenario, start, goal, seed: int, condition: str):
    if model is None:
        raise PFError(f"planners with -{suffix} need a model (--model DIR | repo id | pretrained:{scenario.name})")
    if isinstance(model, str):
        import pfmodels

        model = pfmodels.load(model)
    arch = str(getattr(model, "config", {}).get("arch", suffix))
    if arch != LEARNED_SUFFIXES[suffix]:
        raise PFError(f"planner suffix -{suffix} needs a {LEARNED_SUFFIXES[suffix]} model, got a {arch} model")
    if hasattr(model, "check_scenario"):
        model.check_scenario(scenario)
    return model.sampler(scenario, start, goal, condition=condition, seed=seed)


def run_planner(
    name: str,
    scenario,
    start,
    goal,
    budget: int = 10_000,
    seed: int = 0,
    model: Any = None,
    trace: bool = False,
    range_: float | None = None,
    time_limit: float = 300.0,
    epsilon: float = EPSILON,
    condition: str = "all",
) -> PlanResult:
    """Plan from ``start`` to ``goal`` until ``budget`` tree nodes (or ``time_limit`` seconds).

    ``model``: a loaded model (or a model spec string) for ``-flow``/``-cvae`` planners. The same
    ``seed`` gives the same run: every sample comes from a numpy Generator seeded with it.
    """
    base, sampler_name = parse_planner(name)
    if base in EXTRA_PLANNERS:
        return EXTRA_PLANNERS[base](
            scenario,
            start,
            goal,
            budget=budget,
            seed=seed,
            model=model,
            trace=trace,
            time_limit=time_limit,
            range_=range_,
        )
    start = scenario.check_configuration(start, "start")
    goal = scenario.check_configuration(goal, "goal")
    budget = int(budget)
    if budget < 2:
        raise PFError(f"node budget must be >= 2, got {budget}")
    label, informed, bidirectional = BASES[base]
    rng = np.random.default_rng(seed)
    rec = RunRecorder(scenario.dof, trace=trace)
    t_wall = time.perf_counter()
    if sampler_name == "uniform":
        sampler = UniformSampler(scenario, rng)
    else:
        t = time.perf_counter()
        learned = _learned_sampler(model, sampler_name, scenario, start, goal, seed, condition)
        setup_s = time.perf_counter() - t
        sampler = MixtureSampler(learned, scenario, rng, epsilon=epsilon)
    iset = InformedSet(scenario, start, goal) if informed else None
    stream = ProposalStream(
        scenario,
        sampler,
        rng,
        rec,
        informed=iset,
        direct=sampler_name == "uniform",
        goal=None if bidirectional else goal,
        goal_bias=0.0 if bidirectional else GOAL_BIAS,
    )
    rng_range = float(range_) if range_ is not None else DEFAULT_RANGE.get(scenario.name, 10.0)
    if bidirectional:
        from pfbench.birrtstar import solve_birrtstar

        path, n_vertices = solve_birrtstar(scenario, start, goal, stream, rec, budget, rng_range, time_limit)
    else:
        from pfbench.ompl_rrt import solve_rrtstar

        path, n_vertices = solve_rrtstar(
            scenario, start, goal, stream, rec, budget, rng_range, informed=informed, time_limit=time_limit
        )
    rec.finish()
    wall = time.perf_counter() - t_wall
    if n_vertices != rec.nodes:
        raise RuntimeError(f"{name}: node count mismatch (planner {n_vertices}, counted {rec.nodes})")
    sampling = stream.sampling_time + (setup_s if sampler_name != "uniform" else 0.0)
    return PlanResult.from_recorder(
        rec,
        scenario,
        path,
        wall,
        sampling,
        proposal_time_s=stream.proposal_time,
        nonfinite=int(getattr(sampler, "nonfinite", 0)),
        uniform_share=stream.uniform_share,
        budget=budget,
        meta={
            "planner": name,
            "label": label + ("" if sampler_name == "uniform" else f" {sampler_name}"),
            "sampler": sampler_name,
            "seed": int(seed),
            "budget": budget,
            "range": rng_range,
            "epsilon": epsilon if sampler_name != "uniform" else 0.0,
            "versions": versions(),
        },
    )
