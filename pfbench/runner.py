"""``pfbench run``: every planner on the same problems, in worker processes, resumable.

Each finished run is stored atomically as ``DIR/rows/<run_id>.json`` (its result row and its
curve); a re-run skips run ids that are there. ``results.parquet`` and ``curves.parquet`` are
rebuilt from the rows at the end (and can be rebuilt any time by :func:`collect`).
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from pfbench.planners import CONTRACT_COLUMNS, needs_model, parse_planner, run_planner
from pfbench.problems import SceneSpec, pairs_for, run_seed, scene_specs
from pfdata.cliutil import atomic_path, write_text_atomic
from pfdata.errors import PFError


@dataclass(frozen=True)
class Task:
    """One run: a planner on one (scene, pair, repeat)."""

    spec: SceneSpec
    pair: int
    repeat: int
    planner: str
    seed: int
    start: tuple
    goal: tuple
    budget: int
    model: str | None
    rrd: bool
    time_limit: float

    @property
    def run_id(self) -> str:
        return f"{self.spec.scenario}-s{self.spec.index:03d}-p{self.pair:02d}-r{self.repeat:02d}-{self.planner}"


_CACHE: dict[Any, Any] = {}


def clear_cache() -> None:
    """Forget the scenarios and models loaded so far (a model folder may have changed since)."""
    _CACHE.clear()


def _scenario(spec: SceneSpec):
    key = ("scene", spec)
    if key not in _CACHE:
        _CACHE[key] = spec.build()
    return _CACHE[key]


def _model(source: str):
    key = ("model", source)
    if key not in _CACHE:
        import pfmodels

        _CACHE[key] = pfmodels.load(source)
    return _CACHE[key]


def model_digest_of(source: str) -> str:
    """The content digest of the model ``source`` names now (loaded once per process)."""
    key = ("digest", source)
    if key not in _CACHE:
        from pfmodels.io import model_digest

        _CACHE[key] = model_digest(_model(source))
    return _CACHE[key]


def _worker_init() -> None:
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def execute(task: Task, out: Path) -> dict:
    """Run one task, store its row (and .rrd) atomically, return the row."""
    sc = _scenario(task.spec)
    model = _model(task.model) if (task.model and needs_model(task.planner)) else None
    if model is not None and ("warm", task.model) not in _CACHE:  # once per process, before any timing
        model.warm_up(sc, np.array(task.start), np.array(task.goal))
        _CACHE["warm", task.model] = True
    res = run_planner(
        task.planner,
        sc,
        np.array(task.start),
        np.array(task.goal),
        budget=task.budget,
        seed=task.seed,
        model=model,
        trace=task.rrd,
        time_limit=task.time_limit,
    )
    if task.rrd:
        from pfbench.rrd import write_run_rrd

        write_run_rrd(out / "runs" / f"{task.run_id}.rrd", sc, res)
    row = res.row()
    row.update(
        run_id=task.run_id,
        scenario=task.spec.scenario,
        scene=task.spec.index,
        scene_source=task.spec.source,
        pair=task.pair,
        repeat=task.repeat,
        budget=task.budget,
        start=list(task.start),
        goal=list(task.goal),
        base=parse_planner(task.planner)[0],
        model=task.model,
        model_digest=model_digest_of(task.model) if model is not None else None,
    )
    record = {"row": row, "curve": res.curve}
    write_text_atomic(out / "rows" / f"{task.run_id}.json", json.dumps(record, default=_json_default))
    return row


def _json_default(v):
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(type(v).__name__)


def _float(v):
    return math.inf if v is None else float(v)


def make_tasks(
    scenario: str,
    planners: list[str],
    pairs: int,
    repeats: int,
    budget: int,
    seed: int = 0,
    envs: int | None = None,
    scenes: list[str] | None = None,
    model: str | dict[str, str] | None = None,
    rrd: bool = False,
    time_limit: float = 300.0,
) -> list[Task]:
    """All runs of a benchmark (problems are drawn here, once, for every planner)."""
    if pairs < 1 or repeats < 1:
        raise PFError("--pairs and --repeats must be >= 1")
    if budget < 2:
        raise PFError(f"--budget must be >= 2 nodes, got {budget}")
    if not planners:
        raise PFError("--planners is empty")
    models = model if isinstance(model, dict) else {p: model for p in planners if needs_model(p)}
    for p in planners:
        parse_planner(p)
        if needs_model(p) and not models.get(p):
            raise PFError(f"planner {p} needs --model (a directory, repo id or pretrained:{scenario})")
    specs = scene_specs(scenario, envs, seed, scenes)
    return expand_tasks(
        specs,
        lambda spec, sc: pairs_for(sc, seed, spec.index, pairs),
        planners,
        repeats,
        budget,
        seed,
        models,
        rrd,
        time_limit,
    )


def expand_tasks(
    specs: list[SceneSpec],
    pairs_of: Callable[[SceneSpec, Any], list],
    planners: list[str],
    repeats: int,
    budget: int,
    seed: int,
    models: dict[str, str],
    rrd: bool,
    time_limit: float,
) -> list[Task]:
    """One task per (scene, pair, repeat, planner); ``pairs_of(spec, scenario)`` gives a scene's pairs."""
    tasks = []
    for spec in specs:
        sc = _scenario(spec)
        for i, (s, g) in enumerate(pairs_of(spec, sc)):
            s, g = tuple(np.asarray(s).tolist()), tuple(np.asarray(g).tolist())
            for r in range(repeats):
                rs = run_seed(seed, spec.index, i, r)
                tasks.extend(Task(spec, i, r, p, rs, s, g, budget, models.get(p), rrd, time_limit) for p in planners)
    return tasks


def run_benchmark(
    tasks: list[Task], out: str | Path, workers: int = 1, progress: Callable[[str], None] | None = None
) -> int:
    """Run the tasks not finished yet (``workers`` processes); returns how many ran."""
    out = Path(out)
    (out / "rows").mkdir(parents=True, exist_ok=True)
    todo = [t for t in tasks if not (out / "rows" / f"{t.run_id}.json").exists()]
    say = progress or (lambda s: None)
    say(f"{len(tasks) - len(todo)} of {len(tasks)} runs already done, {len(todo)} to run")
    if workers <= 1 or len(todo) <= 1:
        _worker_init()
        for i, t in enumerate(todo):
            row = execute(t, out)
            say(_progress_line(i + 1, len(todo), row))
        return len(todo)
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_worker_init) as ex:
        futs = [ex.submit(execute, t, out) for t in todo]
        for i, f in enumerate(as_completed(futs)):
            say(_progress_line(i + 1, len(todo), f.result()))
    return len(todo)


def _progress_line(i: int, n: int, row: dict) -> str:
    return (
        f"[{i}/{n}] {row['run_id']}: samples {row['samples']}, first {row['first_solution_time_s']:.3f}s, "
        f"cost {row['final_cost']:.2f}, {row['wall_time_s']:.2f}s"
    )


def collect(out: str | Path, run_ids: set[str] | None = None) -> tuple[Path, Path]:
    """(Re)build ``results.parquet`` and ``curves.parquet`` from ``DIR/rows``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out)
    files = sorted((out / "rows").glob("*.json"))
    rows, curves = [], []
    for f in files:
        rec = json.loads(f.read_text())
        row = rec["row"]
        if run_ids is not None and row["run_id"] not in run_ids:
            continue
        rows.append(row)
        for c in rec["curve"]:
            curves.append(dict(c, run_id=row["run_id"], planner=row["planner"], scenario=row["scenario"]))
    if not rows:
        raise PFError(f"no finished runs in {out / 'rows'}")
    float_cols = ("first_solution_time_s", "first_solution_cost", "final_cost", "uniform_share")
    for r in rows:
        for k in float_cols:
            r[k] = _float(r[k]) if r[k] is not None or k != "uniform_share" else math.nan
    first = list(CONTRACT_COLUMNS)
    cols = first + sorted(set().union(*rows) - set(first))
    table = pa.table({c: [r.get(c) for r in rows] for c in cols})
    table = table.set_column(
        table.schema.get_field_index("seed"), "seed", pa.array([int(r["seed"]) for r in rows], pa.uint64())
    )
    ccols = [
        "run_id",
        "nodes",
        "time_s",
        "samples",
        "invalid_obstacles",
        "invalid_connections",
        "best_cost",
        "planner",
        "scenario",
    ]
    for c in curves:
        c["best_cost"] = _float(c["best_cost"])
    ctable = pa.table({c: [r[c] for r in curves] for c in ccols})
    res_p, cur_p = out / "results.parquet", out / "curves.parquet"
    with atomic_path(res_p) as tmp:
        pq.write_table(table, tmp)
    with atomic_path(cur_p) as tmp:
        pq.write_table(ctable, tmp)
    return res_p, cur_p


def default_workers() -> int:
    return max(1, min(os.cpu_count() or 1, 2))
