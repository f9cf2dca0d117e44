"""``pfbench perf``: the performance figures of the issues, each measured in the same run as its reference.

Keys of the printed JSON (``CONTRACT.md``):

- ``flow_sample_10k_ms`` {2d, 4d, 6d}: one ``draw(10000)`` of a flow sampler whose condition was
  encoded once (median of several; ``flow_encode_ms`` is the one-off encoding).
- ``rrtstar_10k_2d_wall_s`` {uniform, flow, ompl_reference}: a 10k-node 2-D RRT* run (median over
  repeats, same problem and seeds): ours with uniform sampling, ours with the flow sampler, and
  OMPL's own ``og.RRTstar`` with its default uniform sampler and the same numba validity checker
  and motion validator (:class:`pfdata.ompl_bridge.OmplSpace`), stopped at 10k vertices.
- ``sampling_share``: share of a flow run's wall time spent in the sampler
  (``sampling_time_s / wall_time_s``); ``proposal_share`` adds the batched validity checks.
- ``rrd_overhead``: (traced run − untraced run + ``write_run_rrd``) ÷ untraced run, 10k-node 2-D
  (``rrd_trace_share`` and ``rrd_write_share``: the two parts).
- ``is_valid_per_s`` {2d, 4d, 6d}: configurations per second through ``scenario.is_valid`` (batches).
- ``edge_valid_median_us`` {2d, 4d, 6d}: median time of one ``edge_valid_xy`` call on RRT*-like
  edges (uniform start, steered one planner range towards a uniform target).
- ``rrtstar_10k_6d_wall_s`` {uniform, flow}: a 10k-node 6-D RRT* run.
- ``ratios``, ``targets`` (the issues' thresholds), ``machine``, ``versions``, ``settings``, ``notes``.

Flow figures use ``--model2d/4d/6d`` when given, else ``pretrained:X`` when shipped; without a
model they are ``null`` and ``notes`` says why. ``--quick`` shrinks every size (for tests: the
numbers then mean nothing).
"""

from __future__ import annotations

import json
import math
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from pfdata.cliutil import write_text_atomic
from pfdata.errors import PFError

SCENARIOS = ("2d", "4d", "6d")
FULL = {"budget": 10_000, "budget_6d": 10_000, "draws": 10_000, "draw_repeats": 7, "valid_n": 100_000, "edges": 2_000}
QUICK = {"budget": 300, "budget_6d": 100, "draws": 500, "draw_repeats": 2, "valid_n": 2_000, "edges": 100}
#: The issues' targets: name -> (threshold, strict).
TARGETS = {
    "rrtstar_10k_2d_flow_wall_s <= 1.5": (1.5, False),
    "sampling_share < 0.01": (0.01, True),
    "rrd_overhead <= 0.10": (0.10, False),
    "rrtstar_10k_6d_wall_s <= 15": (15.0, False),
}


def judge(name: str, value: float | None) -> bool | None:
    """Whether ``value`` meets target ``name`` (``None`` when not measured)."""
    if value is None:
        return None
    limit, strict = TARGETS[name]
    return bool(value < limit) if strict else bool(value <= limit)


# ------------------------------------------------------------------ machine and versions
def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict[str, Any]:
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        usable = os.cpu_count()
    try:
        load = list(os.getloadavg())
    except OSError:  # pragma: no cover
        load = None
    return {
        "cores": os.cpu_count(),
        "usable_cores": usable,
        "cpu_model": cpu_model(),
        "platform": platform.platform(),
        "loadavg_at_start": load,
    }


def versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in ("plannerflows", "ompl", "numpy", "numba", "torch", "zuko", "rerun-sdk", "pyarrow"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = "missing"
    return out


# ------------------------------------------------------------------ pieces
def problem(name: str, seed: int):
    """Unseen benchmark scene 0 of ``seed`` and its first start/goal pair."""
    from pfbench.problems import pairs_for, scene_specs

    spec = scene_specs(name, 1, seed, None)[0]
    sc = spec.build()
    start, goal = pairs_for(sc, seed, spec.index, 1)[0]
    return spec, sc, start, goal


def load_flow(name: str, explicit: str | None, notes: list[str]):
    """The flow model for scenario ``name``: ``explicit`` if given, else ``pretrained:name`` if shipped."""
    import pfmodels

    source = explicit or f"pretrained:{name}"
    try:
        model = pfmodels.load(source)
    except PFError as exc:
        if explicit:
            raise
        notes.append(f"{name}: no --model{name} and {exc}: flow figures for {name} skipped")
        return None, None
    if model.config.get("arch") != "flow":
        raise PFError(f"--model{name} {source} is a {model.config.get('arch')} model, not a flow")
    return model, source


def time_flow_draws(model, sc, start, goal, n: int, repeats: int, seed: int) -> dict[str, float]:
    """Encode once, warm up, then the median time of ``draw(n)``."""
    t = time.perf_counter()
    s = model.sampler(sc, start, goal, condition="all", seed=seed)
    encode = time.perf_counter() - t
    s.draw(n)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        Q = s.draw(n)
        times.append(time.perf_counter() - t)
    if Q.shape != (n, sc.dof) or not np.isfinite(Q).all():
        raise RuntimeError(f"flow sampler returned {Q.shape} / non-finite draws")
    return {"draw_ms": 1000 * statistics.median(times), "encode_ms": 1000 * encode}


def time_is_valid(sc, n: int, seed: int, repeats: int = 5) -> float:
    """Configurations per second through ``scenario.is_valid`` on one batch of ``n`` uniform ones."""
    rng = np.random.default_rng(seed)
    Q = sc.sample_uniform(rng, n)
    sc.is_valid(Q[:16])  # compile / load the kernels
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        sc.is_valid(Q)
        times.append(time.perf_counter() - t)
    return n / statistics.median(times)


def rrt_edges(sc, n: int, range_: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` RRT*-like edges: a free uniform start, steered at most ``range_`` towards a uniform target."""
    rng = np.random.default_rng(seed)
    A = []
    while sum(len(a) for a in A) < n:
        Q = sc.sample_uniform(rng, 4 * n)
        A.append(Q[sc.is_valid(Q)])
    A = np.concatenate(A)[:n]
    C = sc.sample_uniform(rng, n)
    d = np.asarray(sc.distance(A, C), dtype=np.float64)
    t = np.minimum(1.0, range_ / np.maximum(d, 1e-12))
    B = np.stack([sc.interpolate(A[i], C[i], float(t[i])) for i in range(n)])
    return A, B


def time_edges(sc, n: int, range_: float, seed: int) -> dict[str, float]:
    """Median microseconds per ``edge_valid_xy`` call (the planners' motion-validator call)."""
    A, B = rrt_edges(sc, n, range_, seed)
    edge = sc.edge_valid_xy
    args = [tuple(map(float, a)) + tuple(map(float, b)) for a, b in zip(A, B, strict=True)]
    edge(*args[0])
    times = np.empty(n)
    free = 0
    clock = time.perf_counter_ns
    for i, xy in enumerate(args):
        t = clock()
        ok = edge(*xy)
        times[i] = clock() - t
        free += bool(ok)
    return {"median_us": float(np.median(times)) / 1000.0, "free_share": free / n}


def ompl_reference_rrtstar(sc, start, goal, budget: int, range_: float) -> dict[str, float]:
    """OMPL's ``og.RRTstar`` with its default uniform sampler, our checkers, stopped at ``budget`` vertices.

    The termination condition is called once per iteration and each iteration adds at most one
    vertex, so the planner data is read only when the budget could have been reached.
    """
    from ompl import base as ob
    from ompl import geometric as og

    from pfbench.planners import GOAL_BIAS
    from pfdata.ompl_bridge import OmplSpace, quiet_ompl

    quiet_ompl()
    t0 = time.perf_counter()
    osp = OmplSpace(sc)
    pdef = ob.ProblemDefinition(osp.si)
    pdef.setStartAndGoalStates(osp.alloc(start), osp.alloc(goal), 1e-9)
    pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(osp.si))
    planner = og.RRTstar(osp.si)
    planner.setRange(float(range_))
    planner.setGoalBias(GOAL_BIAS)
    planner.setProblemDefinition(pdef)
    planner.setup()
    state = {"calls": 0, "check_at": budget - 1, "vertices": 1, "reads": 0}

    def vertices() -> int:
        pd = ob.PlannerData(osp.si)
        planner.getPlannerData(pd)
        state["reads"] += 1
        return int(pd.numVertices())

    def term() -> bool:
        state["calls"] += 1
        if state["calls"] >= state["check_at"]:
            v = vertices()
            state["vertices"] = v
            if v >= budget:
                return True
            state["check_at"] = state["calls"] + (budget - v)
        return False

    planner.solve(ob.PlannerTerminationCondition(term))
    wall = time.perf_counter() - t0
    v = vertices()
    return {
        "wall_s": wall,
        "nodes": v,
        "iterations": int(planner.numIterations()),
        "best_cost": float(planner.bestCost().value()) if pdef.hasExactSolution() else math.inf,
        "planner_data_reads": state["reads"] - 1,
    }


def _run(name: str, sc, start, goal, budget: int, seed: int, model=None, trace: bool = False):
    from pfbench.planners import run_planner

    return run_planner(name, sc, start, goal, budget=budget, seed=seed, model=model, trace=trace, time_limit=600.0)


def _summary(res) -> dict[str, Any]:
    return {
        "wall_s": res.wall_time_s,
        "nodes": res.nodes,
        "samples": res.samples,
        "sampling_time_s": res.sampling_time_s,
        "first_solution_time_s": res.first_solution_time_s,
        "final_cost": res.final_cost,
    }


def _med(values: list[float]) -> float | None:
    values = [v for v in values if v is not None and not math.isnan(v)]
    return statistics.median(values) if values else None


def _ratio(a: float | None, b: float | None) -> float | None:
    return a / b if a is not None and b else None


# ------------------------------------------------------------------ the whole measurement
def measure(
    models: dict[str, str | None] | None = None,
    repeats: int = 3,
    seed: int = 0,
    quick: bool = False,
    log=None,
) -> dict[str, Any]:
    """Every figure of the perf JSON (see the module docstring)."""
    import torch

    from pfbench.planners import DEFAULT_RANGE
    from pfbench.rrd import write_run_rrd

    if repeats < 1:
        raise PFError(f"--repeats must be >= 1, got {repeats}")
    say = log or (lambda s: None)
    torch.set_num_threads(1)  # as in pfbench run's workers
    size = QUICK if quick else FULL
    models = models or {}
    notes: list[str] = []
    out: dict[str, Any] = {
        "machine": machine(),
        "versions": versions(),
        "settings": {
            "quick": quick,
            "seed": seed,
            "repeats": repeats,
            "budget_2d": size["budget"],
            "budget_6d": size["budget_6d"],
            "draws": size["draws"],
            "torch_threads": torch.get_num_threads(),
            "timer": "time.perf_counter, medians",
        },
    }
    probs = {s: problem(s, seed) for s in SCENARIOS}
    out["settings"]["scenes"] = {s: probs[s][0].source for s in SCENARIOS}
    flows = {s: load_flow(s, models.get(s), notes) for s in SCENARIOS}
    out["settings"]["models"] = {s: flows[s][1] for s in SCENARIOS}

    say("flow sampling ...")
    out["flow_sample_10k_ms"], out["flow_encode_ms"] = {}, {}
    for s in SCENARIOS:
        model = flows[s][0]
        if model is None:
            out["flow_sample_10k_ms"][s] = out["flow_encode_ms"][s] = None
            continue
        _, sc, a, b = probs[s]
        r = time_flow_draws(model, sc, a, b, size["draws"], size["draw_repeats"], seed)
        out["flow_sample_10k_ms"][s], out["flow_encode_ms"][s] = r["draw_ms"], r["encode_ms"]

    say("collision checks ...")
    out["is_valid_per_s"], out["edge_valid_median_us"], out["edge_free_share"] = {}, {}, {}
    for s in SCENARIOS:
        sc = probs[s][1]
        n = size["valid_n"] if s != "6d" else max(1, size["valid_n"] // 5)
        out["is_valid_per_s"][s] = time_is_valid(sc, n, seed)
        e = time_edges(sc, size["edges"], DEFAULT_RANGE[s], seed)
        out["edge_valid_median_us"][s], out["edge_free_share"][s] = e["median_us"], e["free_share"]

    say("2-D RRT* runs ...")
    _, sc2, a2, b2 = probs["2d"]
    flow2 = flows["2d"][0]
    budget = size["budget"]
    base_name, base_model = ("rrtstar-flow", flow2) if flow2 is not None else ("rrtstar", None)
    runs: dict[str, list] = {"uniform": [], "flow": [], "ompl_reference": [], "traced": []}
    overhead = []
    with tempfile.TemporaryDirectory(prefix="pfbench-perf-") as tmp:
        # warm-up: kernels, OMPL, torch, the rerun recording stream
        _run("rrtstar", sc2, a2, b2, 200, seed)
        ompl_reference_rrtstar(sc2, a2, b2, 200, DEFAULT_RANGE["2d"])
        if flow2 is not None:
            _run("rrtstar-flow", sc2, a2, b2, 200, seed, flow2)
        write_run_rrd(Path(tmp) / "warmup.rrd", sc2, _run(base_name, sc2, a2, b2, 200, seed, base_model, trace=True))
        for r in range(repeats):
            rs = seed + r
            runs["uniform"].append(_summary(_run("rrtstar", sc2, a2, b2, budget, rs)))
            runs["ompl_reference"].append(ompl_reference_rrtstar(sc2, a2, b2, budget, DEFAULT_RANGE["2d"]))
            if flow2 is not None:
                plain = _run(base_name, sc2, a2, b2, budget, rs, flow2)
                runs["flow"].append(_summary(plain))
                plain_wall = plain.wall_time_s
            else:
                plain_wall = runs["uniform"][-1]["wall_s"]
            traced = _run(base_name, sc2, a2, b2, budget, rs, base_model, trace=True)
            t = time.perf_counter()
            p = write_run_rrd(Path(tmp) / f"perf-{r}.rrd", sc2, traced)
            write_s = time.perf_counter() - t
            size_b = p.stat().st_size
            p.unlink()
            runs["traced"].append(_summary(traced))
            overhead.append(
                {
                    "untraced_wall_s": plain_wall,
                    "traced_wall_s": traced.wall_time_s,
                    "rrd_write_s": write_s,
                    "rrd_bytes": size_b,
                    "overhead": (traced.wall_time_s - plain_wall + write_s) / plain_wall,
                    "trace_share": (traced.wall_time_s - plain_wall) / plain_wall,
                    "write_share": write_s / plain_wall,
                }
            )
    wall = {k: _med([x["wall_s"] for x in v]) for k, v in runs.items()}
    out["rrtstar_10k_2d_wall_s"] = {k: wall[k] for k in ("uniform", "flow", "ompl_reference")}
    out["rrtstar_10k_2d_runs"] = runs
    if flow2 is not None:
        out["sampling_share"] = _med([x["sampling_time_s"] / x["wall_s"] for x in runs["flow"]])
        out["sampling_share_uniform"] = _med([x["sampling_time_s"] / x["wall_s"] for x in runs["uniform"]])
    else:
        out["sampling_share"] = None
        notes.append("sampling_share needs a 2d flow model: skipped")
    out["rrd_overhead"] = _med([o["overhead"] for o in overhead])
    out["rrd_trace_share"] = _med([o["trace_share"] for o in overhead])  # recording the run's events
    out["rrd_write_share"] = _med([o["write_share"] for o in overhead])  # write_run_rrd alone
    out["rrd_overhead_detail"] = {
        "sampler": "flow" if flow2 is not None else "uniform",
        "runs": overhead,
        "definition": "(traced wall - untraced wall + write_run_rrd) / untraced wall, same seed",
    }

    say("6-D RRT* runs ...")
    _, sc6, a6, b6 = probs["6d"]
    flow6 = flows["6d"][0]
    _run("rrtstar", sc6, a6, b6, 50, seed)  # warm-up
    if flow6 is not None:
        _run("rrtstar-flow", sc6, a6, b6, 50, seed, flow6)
    r6 = {"uniform": _summary(_run("rrtstar", sc6, a6, b6, size["budget_6d"], seed))}
    if flow6 is not None:
        r6["flow"] = _summary(_run("rrtstar-flow", sc6, a6, b6, size["budget_6d"], seed, flow6))
    out["rrtstar_10k_6d_wall_s"] = {k: (r6[k]["wall_s"] if k in r6 else None) for k in ("uniform", "flow")}
    out["rrtstar_10k_6d_runs"] = r6

    w2, w6 = out["rrtstar_10k_2d_wall_s"], out["rrtstar_10k_6d_wall_s"]
    out["ratios"] = {
        "2d_flow_vs_ompl_reference": _ratio(w2["flow"], w2["ompl_reference"]),
        "2d_uniform_vs_ompl_reference": _ratio(w2["uniform"], w2["ompl_reference"]),
        "2d_flow_vs_uniform": _ratio(w2["flow"], w2["uniform"]),
        "6d_flow_vs_uniform": _ratio(w6["flow"], w6["uniform"]),
    }
    six = w6["flow"] if w6["flow"] is not None else w6["uniform"]
    figures = {
        "rrtstar_10k_2d_flow_wall_s <= 1.5": w2["flow"],
        "sampling_share < 0.01": out["sampling_share"],
        "rrd_overhead <= 0.10": out["rrd_overhead"],
        "rrtstar_10k_6d_wall_s <= 15": six,
    }
    out["targets"] = {k: (None if quick else judge(k, v)) for k, v in figures.items()}
    if quick:
        notes.append("--quick: tiny sizes, the figures are not the issues' measurements and targets are not judged")
    try:
        out["machine"]["loadavg_at_end"] = list(os.getloadavg())
    except OSError:  # pragma: no cover
        pass
    out["notes"] = notes
    return out


def _clean(v: Any) -> Any:
    """JSON-safe: inf/nan -> None, numpy scalars -> Python."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def main(args: Any) -> int:
    """Entry point of ``pfbench perf`` (``args.out``, ``args.model2d/4d/6d``, ``args.repeats``, ``args.quick``)."""
    import sys

    models = {s: getattr(args, f"model{s}", None) for s in SCENARIOS}
    result = measure(
        models,
        repeats=args.repeats,
        seed=args.seed,
        quick=args.quick,
        log=lambda s: print(s, file=sys.stderr, flush=True),
    )
    text = json.dumps(_clean(result), indent=1)
    if args.out:
        write_text_atomic(args.out, text + "\n")
    print(text)
    return 0
