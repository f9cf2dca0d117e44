"""Rerun recording of one planning run: ``runs/<run_id>.rrd`` (``pfbench run --rrd``).

:func:`write_run_rrd` logs a :class:`PlanResult` with its :class:`RunTrace` (docs/INTERFACES.md):

- ``world/scene``: the map image (2-D, 4-D) or the boxes and cylinders (6-D); ``world/start`` and
  ``world/goal`` (static);
- ``world/samples``: every drawn configuration, one row per draw, coloured and classed by outcome
  (class id = the trace's outcome code, see :data:`OUTCOMES`);
- ``world/tree/nodes`` (one row per node) and ``world/tree/edges`` (one row per non-root node,
  parent → child);
- ``world/best_path``: the best path each time it improves (4-D: also ``world/best_arm``, the arm
  along it; 6-D: the link meshes ``world/robot/link_<i>`` posed along the final path on the
  ``path_step`` timeline);
- ``metrics/{best_cost,samples,nodes,invalid_obstacles,invalid_connections}`` scalar series;
- ``run/meta`` and ``run/result`` (``rr.AnyValues``) and ``run/info`` (``rr.TextDocument``), static.

Positions are configurations in 2-D, the arm's base in 4-D and the end effector in 6-D.
Every temporal row carries three timelines: ``samples`` (draws so far), ``nodes`` (tree size) and
``time`` (wall time since the run started, a duration). Everything is sent with
``rr.send_columns``, one call per entity, so logging costs milliseconds for a 10k-node run
(:func:`measure_overhead`).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from pfbench.planners import CONTRACT_COLUMNS
from pfdata.errors import PFError
from pfdata.view import (
    GOAL_COLOR,
    START_COLOR,
    arm_strips,
    densify,
    log_configurations,
    log_robot_meshes,
    log_scene,
    point_radius,
    recording_file,
    send_robot_poses,
    workspace_points,
)

#: Outcome code of a draw (``RunTrace.outcome``) -> (label, RGBA colour).
OUTCOMES: dict[int, tuple[str, tuple[int, int, int, int]]] = {
    0: ("extended", (30, 170, 60, 255)),
    1: ("invalid obstacle", (220, 40, 40, 255)),
    2: ("invalid connection", (245, 150, 20, 255)),
    3: ("other", (150, 150, 150, 255)),
}
TREE_COLORS = np.array([[60, 110, 220, 255], [160, 60, 200, 255]], dtype=np.uint8)
BEST_COLOR = (250, 200, 0, 255)

#: The result columns copied into ``run/result``.
RESULT_FIELDS = CONTRACT_COLUMNS[1:]


# ------------------------------------------------------------------ checks
def _check_trace(scenario: Any, trace: Any) -> None:
    """One-line error when the trace's arrays disagree with each other or with the scenario."""
    if trace is None:
        raise PFError("this run has no trace to log: run the planner with trace=True")
    S, V = len(trace.draws), len(trace.nodes)
    for name, n in (("outcome", S), ("draw_nodes", S), ("draw_time", S)):
        if len(getattr(trace, name)) != n:
            raise PFError(f"run trace: {name} has {len(getattr(trace, name))} rows for {n} draws")
    for name in ("parents", "tree", "node_time"):
        if len(getattr(trace, name)) != V:
            raise PFError(f"run trace: {name} has {len(getattr(trace, name))} rows for {V} nodes")
    if S and np.asarray(trace.draws).reshape(S, -1).shape[1] != scenario.dof:
        raise PFError(f"run trace: draws have {np.asarray(trace.draws).shape[-1]} values, scenario has {scenario.dof}")
    if V and np.asarray(trace.nodes).reshape(V, -1).shape[1] != scenario.dof:
        raise PFError(f"run trace: nodes have {np.asarray(trace.nodes).shape[-1]} values, scenario has {scenario.dof}")


def software_versions() -> dict[str, str]:
    """Versions of the packages a run depends on (those importable)."""
    import importlib.metadata as md

    out = {}
    for pkg in ("plannerflows", "numpy", "ompl", "torch", "zuko", "rerun-sdk"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            continue
    return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v


def _flat_values(d: dict[str, Any]) -> dict[str, Any]:
    """Scalars and strings as they are; anything nested as JSON text (AnyValues wants flat arrays)."""
    out = {}
    for k, v in d.items():
        v = _jsonable(v)
        if v is None:
            continue
        out[k] = v if isinstance(v, (bool, int, float, str)) else json.dumps(v, sort_keys=True)
    return out


def run_meta(result: Any, meta: dict[str, Any] | None) -> dict[str, Any]:
    """The run's planner, sampler, seed and software versions (``result.meta`` updated by ``meta``)."""
    out: dict[str, Any] = {}
    out.update(getattr(result, "meta", None) or {})
    out.update(meta or {})
    out.setdefault("planner", getattr(result, "planner", None))
    out.setdefault("seed", getattr(result, "seed", None))
    out.setdefault("versions", software_versions())
    return out


def result_values(result: Any) -> dict[str, Any]:
    """The contract's result columns found on ``result``."""
    return {k: getattr(result, k) for k in RESULT_FIELDS if hasattr(result, k)}


# ------------------------------------------------------------------ pieces
def _node_samples(trace: Any) -> np.ndarray:
    """For each node, the number of draws made when it appeared (0 for the roots)."""
    V = len(trace.nodes)
    return np.searchsorted(np.asarray(trace.draw_nodes), np.arange(V), side="right").astype(np.int64)


def _indexes(samples: np.ndarray, nodes: np.ndarray, seconds: np.ndarray) -> list[Any]:
    import rerun as rr

    return [
        rr.TimeColumn("samples", sequence=np.asarray(samples, dtype=np.int64)),
        rr.TimeColumn("nodes", sequence=np.asarray(nodes, dtype=np.int64)),
        rr.TimeColumn("time", duration=np.asarray(seconds, dtype=np.float64)),
    ]


def _send_draws(rec: Any, scenario: Any, trace: Any) -> None:
    import rerun as rr

    S = len(trace.draws)
    if S == 0:
        return
    outcome = np.asarray(trace.outcome, dtype=np.int64)
    palette = np.array([OUTCOMES[k][1] for k in sorted(OUTCOMES)], dtype=np.uint8)
    if outcome.min() < 0 or outcome.max() >= len(palette):
        raise PFError(f"run trace: outcome codes must be 0..{len(palette) - 1}")
    P = workspace_points(scenario, trace.draws)
    arch = rr.Points3D if P.shape[1] == 3 else rr.Points2D
    idx = _indexes(np.arange(1, S + 1), trace.draw_nodes, trace.draw_time)
    rec.send_columns(
        "world/samples",
        indexes=idx,
        columns=arch.columns(positions=P, colors=palette[outcome], class_ids=outcome.astype(np.uint16)),
    )
    rec.send_columns(
        "metrics/samples", indexes=idx, columns=rr.Scalars.columns(scalars=np.arange(1, S + 1, dtype=float))
    )
    for code, name in ((1, "invalid_obstacles"), (2, "invalid_connections")):
        cum = np.cumsum(outcome == code).astype(np.float64)
        rec.send_columns(f"metrics/{name}", indexes=idx, columns=rr.Scalars.columns(scalars=cum))


def _send_tree(rec: Any, scenario: Any, trace: Any) -> None:
    import rerun as rr

    V = len(trace.nodes)
    if V == 0:
        return
    P = workspace_points(scenario, trace.nodes)
    tree = np.clip(np.asarray(trace.tree, dtype=np.int64), 0, len(TREE_COLORS) - 1)
    samples = _node_samples(trace)
    node_time = np.asarray(trace.node_time, dtype=np.float64)
    idx = _indexes(samples, np.arange(1, V + 1), node_time)
    arch = rr.Points3D if P.shape[1] == 3 else rr.Points2D
    rec.send_columns(
        "world/tree/nodes",
        indexes=idx,
        columns=arch.columns(
            positions=P, colors=TREE_COLORS[tree], radii=np.full(V, 0.6 * point_radius(scenario), np.float32)
        ),
    )
    rec.send_columns("metrics/nodes", indexes=idx, columns=rr.Scalars.columns(scalars=np.arange(1, V + 1, dtype=float)))
    parents = np.asarray(trace.parents, dtype=np.int64)
    child = np.flatnonzero(parents >= 0)
    if len(child) == 0:
        return
    if np.any(parents[child] >= V):
        raise PFError("run trace: a parent index is out of range")
    strips = np.stack([P[parents[child]], P[child]], axis=1)
    strip_arch = rr.LineStrips3D if P.shape[1] == 3 else rr.LineStrips2D
    rec.send_columns(
        "world/tree/edges",
        indexes=_indexes(samples[child], child + 1, node_time[child]),
        columns=strip_arch.columns(strips=strips, colors=TREE_COLORS[tree[child]]),
    )


def _send_best(rec: Any, scenario: Any, trace: Any) -> np.ndarray | None:
    """Log every improvement of the best path; return the final best path (or ``None``)."""
    import rerun as rr

    best = list(trace.best or [])
    if not best:
        return None
    nodes = np.array([b[0] for b in best], dtype=np.int64)
    samples = np.array([b[1] for b in best], dtype=np.int64)
    seconds = np.array([b[2] for b in best], dtype=np.float64)
    costs = np.array([b[3] for b in best], dtype=np.float64)
    paths = [np.asarray(b[4], dtype=np.float64).reshape(-1, scenario.dof) for b in best]
    idx = _indexes(samples, nodes, seconds)
    rec.send_columns("metrics/best_cost", indexes=idx, columns=rr.Scalars.columns(scalars=costs))
    strips = [workspace_points(scenario, densify(scenario, p, 64) if scenario.name == "6d" else p) for p in paths]
    arch = rr.LineStrips3D if strips[0].shape[1] == 3 else rr.LineStrips2D
    r = 0.4 * point_radius(scenario)
    rec.send_columns(
        "world/best_path",
        indexes=idx,
        columns=arch.columns(
            strips=strips, colors=np.tile(BEST_COLOR, (len(best), 1)), radii=np.full(len(best), r, np.float32)
        ),
    )
    if scenario.name == "4d":
        arms = [arm_strips(scenario, densify(scenario, p, 40)) for p in paths]
        rec.send_columns(
            "world/best_arm",
            indexes=idx,
            columns=rr.LineStrips2D.columns(
                strips=np.concatenate(arms), colors=np.tile([90, 90, 90, 110], (sum(map(len, arms)), 1))
            ).partition([len(a) for a in arms]),
        )
    return paths[-1]


def _send_robot(rec: Any, scenario: Any, path: np.ndarray) -> None:
    """6-D: the arm meshes posed along the final best path, on the ``path_step`` timeline."""
    import rerun as rr

    Q = densify(scenario, path, 60)
    links = log_robot_meshes(rec, "world/robot", scenario)
    send_robot_poses(rec, "world/robot", scenario, Q, links, [rr.TimeColumn("path_step", sequence=np.arange(len(Q)))])


def _blueprint(scenario: Any) -> Any:
    import rerun.blueprint as rrb

    accumulate = [
        rrb.VisibleTimeRange(tl, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative())
        for tl in ("samples", "nodes", "time")
    ]
    view = rrb.Spatial3DView if scenario.name == "6d" else rrb.Spatial2DView
    return rrb.Blueprint(
        rrb.Horizontal(
            view(origin="/world", name="run", time_ranges=accumulate),
            rrb.TimeSeriesView(origin="/metrics", name="counters"),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _log_static(rec: Any, scenario: Any, result: Any, meta: dict[str, Any], start: Any, goal: Any) -> None:
    import rerun as rr

    rec.log(
        "world/samples",
        rr.AnnotationContext([(k, label, color) for k, (label, color) in OUTCOMES.items()]),
        static=True,
    )
    log_scene(rec, "world/scene", scenario.scene)
    r = 2.0 * point_radius(scenario)
    if start is not None:
        log_configurations(rec, "world/start", scenario, start, START_COLOR, r)
    if goal is not None:
        log_configurations(rec, "world/goal", scenario, goal, GOAL_COLOR, r)
    values = _flat_values(meta)
    res = _flat_values(result_values(result))
    rec.log("run/meta", rr.AnyValues(**values), static=True)
    if res:
        rec.log("run/result", rr.AnyValues(**res), static=True)
    text = "# Planning run\n\n```json\n" + json.dumps({"meta": _jsonable(meta), "result": res}, indent=1) + "\n```\n"
    rec.log("run/info", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)


def _endpoints(result: Any, trace: Any, start: Any, goal: Any) -> tuple[Any, Any]:
    """Start and goal: given, on the result, else the first start-tree node and the goal root / path end."""
    start = getattr(result, "start", None) if start is None else start
    goal = getattr(result, "goal", None) if goal is None else goal
    nodes, tree, parents = np.asarray(trace.nodes), np.asarray(trace.tree), np.asarray(trace.parents)
    if start is None and len(nodes):
        start = nodes[0]
    if goal is None:
        roots = np.flatnonzero((parents < 0) & (tree == 1))
        path = np.asarray(getattr(result, "path", []))
        if len(roots):
            goal = nodes[roots[0]]
        elif path.size:
            goal = path.reshape(len(path), -1)[-1]
    return start, goal


# ------------------------------------------------------------------ entry points
def write_run_rrd(
    path: str | os.PathLike,
    scenario: Any,
    result: Any,
    meta: dict[str, Any] | None = None,
    start: np.ndarray | None = None,
    goal: np.ndarray | None = None,
) -> Path:
    """Write the rerun recording of one run to ``path`` (atomically) and return it.

    ``result`` is a ``PlanResult`` whose ``trace`` is a ``RunTrace``; ``meta`` adds to
    ``result.meta`` (planner, sampler, seed, versions). ``start``/``goal`` default to the result's
    ``start``/``goal`` attributes, else to the trace's start root and goal root (or path end).
    The recording id is the file's stem (the run id).
    """
    trace = getattr(result, "trace", None)
    _check_trace(scenario, trace)
    path = Path(path)
    start, goal = _endpoints(result, trace, start, goal)
    with recording_file(path, recording_id=path.stem, blueprint=_blueprint(scenario)) as rec:
        _log_static(rec, scenario, result, run_meta(result, meta), start, goal)
        _send_draws(rec, scenario, trace)
        _send_tree(rec, scenario, trace)
        final = _send_best(rec, scenario, trace)
        if final is not None and scenario.name == "6d":
            _send_robot(rec, scenario, final)
    return path


def measure_overhead(scenario: Any, result: Any, directory: str | os.PathLike, repeats: int = 3) -> dict[str, float]:
    """Time :func:`write_run_rrd` on ``result`` (best of ``repeats``) against the run's own wall time.

    Returns ``{"rrd_write_s", "run_wall_s", "rrd_overhead"}`` (overhead = write time / run time;
    ``nan`` when the result has no positive ``wall_time_s``) and the file size in bytes.
    """
    directory = Path(directory)
    best = float("inf")
    out = directory / "overhead.rrd"
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        write_run_rrd(out, scenario, result)
        best = min(best, time.perf_counter() - t0)
    wall = float(getattr(result, "wall_time_s", float("nan")) or float("nan"))
    size = out.stat().st_size
    out.unlink()
    return {
        "rrd_write_s": best,
        "run_wall_s": wall,
        "rrd_overhead": best / wall if wall > 0 else float("nan"),
        "rrd_bytes": float(size),
    }
