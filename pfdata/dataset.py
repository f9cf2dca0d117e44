"""The expert-demonstration dataset format (``pf1.0``): write, load, validate, stats, info.

Layout (LeRobot-v3-like)::

    meta/info.json          codebase_version, features, counts, generator, scenario, splits,
                            sha256 of every other file (written last: marks completion)
    meta/stats.json         min / max / mean / std of q, per split and over all
    meta/scenes.parquet     scene_id, split, scene_seed, the scene's to_record() columns, cloud
    meta/problems.parquet   problem_id, scene_id, split, pair_index, start, goal, cost, planner, ...
    data/<split>/file-000.parquet   problem_id, scene_id, step, q (rows by problem, then step)
    README.md               dataset card (Hugging Face YAML header, configs per split)
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pfdata.cliutil import atomic_path
from pfdata.errors import PFError

if TYPE_CHECKING:
    from pfdata.generate import Job

CODEBASE_VERSION = "pf1.0"
SPLITS = ("train", "val", "test")
ROWS_PER_FILE = 1_000_000
DATA_COLUMNS = ("problem_id", "scene_id", "step", "q")
PROBLEM_COLUMNS = (
    "problem_id",
    "scene_id",
    "split",
    "pair_index",
    "start",
    "goal",
    "cost",
    "raw_cost",
    "planner",
    "planning_time_s",
    "simplify_time_s",
    "iterations",
    "num_configs",
)


# ----------------------------------------------------------------------------- helpers
def _fixed(values: np.ndarray, dtype: pa.DataType | None = None) -> pa.FixedSizeListArray:
    dtype = dtype or pa.float64()
    values = np.ascontiguousarray(values)
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1), type=dtype), values.shape[-1])


def _fixed_to_numpy(col: pa.ChunkedArray | pa.Array, width: int, dtype=np.float64) -> np.ndarray:
    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks() if col.num_chunks != 1 else col.chunk(0)
    flat = col.flatten()
    while pa.types.is_fixed_size_list(flat.type) or pa.types.is_list(flat.type):
        flat = flat.flatten()
    return flat.to_numpy(zero_copy_only=False).astype(dtype, copy=False).reshape(len(col), width)


def _write_parquet(table: pa.Table, path: Path) -> None:
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
        os.chmod(tmp, 0o644)


def _write_text(path: Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
        os.chmod(tmp, 0o644)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def split_scenes(maps: int) -> dict[str, list[int]]:
    """Scenes by split (about 80/10/10, at least one scene each from 3 maps; contiguous ids)."""
    if maps >= 3:
        n_val = n_test = max(1, round(0.1 * maps))
    elif maps == 2:
        n_val, n_test = 0, 1
    else:
        n_val = n_test = 0
    n_train = maps - n_val - n_test
    ids = list(range(maps))
    return {"train": ids[:n_train], "val": ids[n_train : n_train + n_val], "test": ids[n_train + n_val :]}


def joint_names(scenario) -> list[str]:
    names = getattr(scenario, "joint_names", None)
    if names is not None and len(names) == scenario.dof:
        return [str(n) for n in names]
    if scenario.name == "2d":
        return ["x", "y"]
    if scenario.name == "4d":
        return ["x", "y", "theta1", "theta2"]
    return [f"q{i}" for i in range(scenario.dof)]


# ----------------------------------------------------------------------------- shards
def write_shard(job: Job, demos: Sequence, replaced: int, wall_s: float) -> Path:
    """One job's problems and paths, atomically, into ``job.shard``."""
    dof = len(demos[0][0]) if demos else 0
    paths = [d.path for _, _, d in demos]
    table = pa.table(
        {
            "pair_index": pa.array(np.arange(job.first_pair, job.first_pair + len(demos)), pa.int32()),
            "start": _fixed(np.array([a for a, _, _ in demos]).reshape(-1, dof)),
            "goal": _fixed(np.array([b for _, b, _ in demos]).reshape(-1, dof)),
            "cost": pa.array([d.cost for _, _, d in demos], pa.float64()),
            "raw_cost": pa.array([d.raw_cost for _, _, d in demos], pa.float64()),
            "planner": pa.array([d.planner for _, _, d in demos], pa.string()),
            "planning_time_s": pa.array([d.planning_time_s for _, _, d in demos], pa.float64()),
            "simplify_time_s": pa.array([d.simplify_time_s for _, _, d in demos], pa.float64()),
            "iterations": pa.array([d.iterations for _, _, d in demos], pa.int64()),
            "num_configs": pa.array([len(p) for p in paths], pa.int32()),
            "path": pa.array([p.reshape(-1) for p in paths], pa.list_(pa.float64())),
        }
    )
    meta = {"job": job.name, "replaced": str(int(replaced)), "wall_s": repr(float(wall_s))}
    table = table.replace_schema_metadata({f"pf_{k}": v for k, v in meta.items()})
    _write_parquet(table, job.shard)
    return job.shard


def _read_shard(path: Path) -> tuple[pa.Table, int, float]:
    try:
        t = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise PFError(f"corrupt work shard {path}: delete it and re-run to regenerate it") from exc
    md = t.schema.metadata or {}
    return t, int(md.get(b"pf_replaced", b"0")), float(md.get(b"pf_wall_s", b"0"))


# ----------------------------------------------------------------------------- assembly
def write_dataset(out: str | Path, params: dict[str, Any], jobs: Sequence[Job]) -> Path:
    """Assemble the shards of ``jobs`` into the final dataset files; ``meta/info.json`` last."""
    from pfdata.cards import write_card
    from pfdata.generate import make_scene_scenario, scene_seed

    out = Path(out)
    name, maps = params["scenario"], params["maps"]
    splits = split_scenes(maps)
    split_of = {s: k for k, ids in splits.items() for s in ids}

    # scenes ------------------------------------------------------------------------
    records, clouds, sc0 = [], [], None
    for s in range(maps):
        scene, sc = make_scene_scenario(name, params["seed"], s)
        sc0 = sc0 or sc
        rec = {"scene_id": s, "split": split_of[s], "scene_seed": scene_seed(params["seed"], s)}
        rec.update(scene.to_record())
        records.append(rec)
        clouds.append(sc.point_cloud())
    dof, wd = sc0.dof, clouds[0].shape[1]
    scenes = pa.Table.from_pylist(records)
    cl = np.stack(clouds).astype(np.float32)
    cloud_col = pa.FixedSizeListArray.from_arrays(_fixed(cl.reshape(-1, wd), pa.float32()), cl.shape[1])
    scenes = scenes.append_column("cloud", cloud_col)

    # problems + paths -----------------------------------------------------------------
    tables, replaced, wall = [], 0, 0.0
    for job in sorted(jobs, key=lambda j: (j.scene_id, j.chunk)):
        t, r, w = _read_shard(job.shard)
        replaced += r
        wall += w
        n = t.num_rows
        t = t.append_column("scene_id", pa.array(np.full(n, job.scene_id), pa.int64()))
        t = t.append_column("split", pa.array([split_of[job.scene_id]] * n, pa.string()))
        tables.append(t)
    allp = pa.concat_tables(tables)
    P = allp.num_rows
    allp = allp.append_column("problem_id", pa.array(np.arange(P), pa.int64()))
    problems = allp.select(list(PROBLEM_COLUMNS))

    files: dict[str, Any] = {}
    counts: dict[str, dict[str, int]] = {}
    stats: dict[str, Any] = {}
    scene_ids = allp.column("scene_id").to_numpy()
    nconf = allp.column("num_configs").to_numpy().astype(np.int64)
    for split in SPLITS:
        sel = np.isin(scene_ids, splits[split])
        idx = np.nonzero(sel)[0]
        counts[split] = {"scenes": len(splits[split]), "problems": int(len(idx)), "configs": int(nconf[idx].sum())}
        if len(idx) == 0:
            continue
        paths = allp.column("path").take(pa.array(idx)).combine_chunks()
        q = paths.flatten().to_numpy().reshape(-1, dof)
        pid = np.repeat(idx, nconf[idx])
        step = np.concatenate([np.arange(n) for n in nconf[idx]])
        sid = np.repeat(scene_ids[idx], nconf[idx])
        stats[split] = _stats(q)
        data = pa.table(
            {
                "problem_id": pa.array(pid, pa.int64()),
                "scene_id": pa.array(sid, pa.int64()),
                "step": pa.array(step, pa.int32()),
                "q": _fixed(q),
            }
        )
        rels = []
        for k, lo in enumerate(range(0, data.num_rows, ROWS_PER_FILE)):
            rel = f"data/{split}/file-{k:03d}.parquet"
            _write_parquet(data.slice(lo, ROWS_PER_FILE), out / rel)
            rels.append(rel)
        files[split] = rels
    all_q = [stats[s] for s in SPLITS if s in stats]
    stats["all"] = _merge_stats(all_q)

    _write_parquet(scenes, out / "meta" / "scenes.parquet")
    _write_parquet(problems, out / "meta" / "problems.parquet")
    _write_text(out / "meta" / "stats.json", json.dumps(stats, indent=1))

    names = joint_names(sc0)
    info = {
        "codebase_version": CODEBASE_VERSION,
        "scenario_name": name,
        "dof": dof,
        "scenario": sc0.describe(),
        "bounds": [sc0.low.tolist(), sc0.high.tolist()],
        "workspace_dim": int(wd),
        "num_scenes": maps,
        "num_problems": int(P),
        "num_configs": int(nconf.sum()),
        "replaced_pairs": int(replaced),
        "generation_cpu_s": round(wall, 3),
        "counts": counts,
        "splits": splits,
        "data_files": files,
        "features": {
            "data": {
                "problem_id": {"dtype": "int64", "shape": [1]},
                "scene_id": {"dtype": "int64", "shape": [1]},
                "step": {"dtype": "int32", "shape": [1]},
                "q": {"dtype": "float64", "shape": [dof], "names": names},
            },
            "problems": {c: _feature(problems.schema.field(c).type) for c in PROBLEM_COLUMNS},
            "scenes": {"cloud": {"dtype": "float32", "shape": [cl.shape[1], wd]}},
        },
        "generator": params,
    }
    write_card(out, info)
    info["checksums"] = {
        p.relative_to(out).as_posix(): sha256_file(p) for p in sorted(_dataset_files(out)) if p.name != "info.json"
    }
    _write_text(out / "meta" / "info.json", json.dumps(info, indent=1))
    return out


def _dataset_files(root: Path) -> list[Path]:
    return [
        p
        for p in root.rglob("*")
        if p.is_file() and not any(part.startswith(".") for part in p.relative_to(root).parts)
    ]


def _feature(t: pa.DataType) -> dict[str, Any]:
    if pa.types.is_fixed_size_list(t):
        return {"dtype": str(t.value_type).replace("double", "float64"), "shape": [t.list_size]}
    return {"dtype": {"double": "float64", "string": "string"}.get(str(t), str(t)), "shape": [1]}


def _stats(q: np.ndarray) -> dict[str, Any]:
    return {
        "count": int(len(q)),
        "q": {
            "min": q.min(0).tolist(),
            "max": q.max(0).tolist(),
            "mean": q.mean(0).tolist(),
            "std": q.std(0).tolist(),
        },
    }


def _merge_stats(parts: list[dict[str, Any]]) -> dict[str, Any]:
    n = np.array([p["count"] for p in parts], float)
    mean = np.array([p["q"]["mean"] for p in parts])
    var = np.array([p["q"]["std"] for p in parts]) ** 2
    m = (n[:, None] * mean).sum(0) / n.sum()
    v = (n[:, None] * (var + (mean - m) ** 2)).sum(0) / n.sum()
    return {
        "count": int(n.sum()),
        "q": {
            "min": np.min([p["q"]["min"] for p in parts], 0).tolist(),
            "max": np.max([p["q"]["max"] for p in parts], 0).tolist(),
            "mean": m.tolist(),
            "std": np.sqrt(v).tolist(),
        },
    }


# ----------------------------------------------------------------------------- loading
def _read_info(root: Path) -> dict[str, Any]:
    f = root / "meta" / "info.json"
    if not f.is_file():
        raise PFError(f"{root} is not a complete pfdata dataset (no meta/info.json)")
    try:
        info = json.loads(f.read_text())
    except (OSError, ValueError) as exc:
        raise PFError(f"{f} is not valid JSON: {exc}") from exc
    if not isinstance(info, dict):
        raise PFError(f"{f} is not a JSON object")
    version = info.get("codebase_version")
    if not isinstance(version, str) or version.split(".")[0] != CODEBASE_VERSION.split(".")[0]:
        raise PFError(f"{root}: unsupported dataset version {version!r} (this pfdata reads {CODEBASE_VERSION})")
    return info


def _read_table(path: Path, columns: list[str] | None = None) -> pa.Table:
    try:
        return pq.read_table(path, columns=columns)
    except FileNotFoundError as exc:
        raise PFError(f"missing dataset file {path}") from exc
    except (OSError, pa.ArrowInvalid, pa.ArrowException) as exc:
        raise PFError(f"corrupt dataset file {path}: {' '.join(str(exc).split())}") from exc


class Dataset:
    """An expert-demonstration dataset on disk (see ``docs/INTERFACES.md``)."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.info = _read_info(self.root)
        self.scenario_name: str = self.info["scenario_name"]
        self.dof: int = int(self.info["dof"])
        self.num_scenes: int = int(self.info["num_scenes"])
        self.splits: dict[str, list[int]] = {k: list(v) for k, v in self.info["splits"].items()}
        self._scenes: pa.Table | None = None
        self._problems: pa.Table | None = None

    def __repr__(self) -> str:
        n = self.info["num_problems"]
        return f"Dataset({self.root}, {self.scenario_name}, {self.num_scenes} scenes, {n} paths)"

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        low, high = self.info["bounds"]
        return np.asarray(low, float), np.asarray(high, float)

    @property
    def stats(self) -> dict[str, Any]:
        return json.loads((self.root / "meta" / "stats.json").read_text())

    # scenes --------------------------------------------------------------------------
    def scenes_table(self) -> pa.Table:
        if self._scenes is None:
            self._scenes = _read_table(self.root / "meta" / "scenes.parquet")
        return self._scenes

    def _scene_row(self, k: int) -> int:
        ids = self.scenes_table().column("scene_id").to_numpy()
        hit = np.nonzero(ids == int(k))[0]
        if len(hit) == 0:
            raise PFError(f"no scene {k} in this dataset (0..{self.num_scenes - 1})")
        return int(hit[0])

    def scene(self, k: int):
        """Scene ``k`` (by scene id)."""
        from pfdata.scenarios import scene_from_record

        t = self.scenes_table()
        row = t.drop_columns(["cloud"]).slice(self._scene_row(k), 1).to_pylist()[0]
        return scene_from_record(row)

    def scenario(self, k: int):
        """The scenario over scene ``k``."""
        from pfdata.scenarios import make_scenario

        return make_scenario(self.scenario_name, self.scene(k))

    def clouds(self):
        """``torch.FloatTensor (S, 512, workspace_dim)``; row = scene id."""
        import torch

        t = self.scenes_table()
        wd = int(self.info["workspace_dim"])
        n = int(self.info["features"]["scenes"]["cloud"]["shape"][0])
        arr = _fixed_to_numpy(t.column("cloud"), n * wd, np.float32).reshape(-1, n, wd)
        order = np.argsort(t.column("scene_id").to_numpy())
        return torch.from_numpy(np.require(arr[order], np.float32, ["C", "W"]))

    # problems --------------------------------------------------------------------------
    def problems(self, split: str | None = None) -> pa.Table:
        """The problems table (all, or one split)."""
        if self._problems is None:
            self._problems = _read_table(self.root / "meta" / "problems.parquet")
        t = self._problems
        if split is None:
            return t
        self._check_split(split)
        import pyarrow.compute as pc

        return t.filter(pc.equal(t.column("split"), split))

    def _check_split(self, split: str) -> None:
        if split not in SPLITS:
            raise PFError(f"unknown split {split!r}: choose one of {', '.join(SPLITS)}")

    def data_table(self, split: str) -> pa.Table:
        """The configuration rows of a split (``problem_id, scene_id, step, q``)."""
        self._check_split(split)
        rels = self.info.get("data_files", {}).get(split, [])
        if not rels:
            return pa.table(
                {
                    "problem_id": pa.array([], pa.int64()),
                    "scene_id": pa.array([], pa.int64()),
                    "step": pa.array([], pa.int32()),
                    "q": pa.array([], pa.list_(pa.float64(), self.dof)),
                }
            )
        return pa.concat_tables([_read_table(self.root / r) for r in rels])

    def tensors(self, split: str = "train") -> dict[str, Any]:
        """Torch tensors of a split, rows by problem then step: q, start, goal, scene, problem, step."""
        import torch

        d = self.data_table(split)
        q = _fixed_to_numpy(d.column("q"), self.dof)
        pid = d.column("problem_id").to_numpy()
        step = d.column("step").to_numpy().astype(np.int64)
        if len(pid) > 1 and not (np.all(np.diff(pid) >= 0)):
            order = np.lexsort((step, pid))
            q, pid, step = q[order], pid[order], step[order]
        probs = self.problems()
        all_pid = probs.column("problem_id").to_numpy()
        pos = np.empty(int(all_pid.max()) + 1 if len(all_pid) else 0, np.int64)
        pos[all_pid] = np.arange(len(all_pid))
        starts = _fixed_to_numpy(probs.column("start"), self.dof)
        goals = _fixed_to_numpy(probs.column("goal"), self.dof)
        scenes = probs.column("scene_id").to_numpy()
        rows = pos[pid]
        f32 = lambda a: torch.from_numpy(np.require(a, np.float32, ["C", "W"]))  # noqa: E731
        i64 = lambda a: torch.from_numpy(np.require(a, np.int64, ["C", "W"]))  # noqa: E731
        return {
            "q": f32(q),
            "start": f32(starts[rows]),
            "goal": f32(goals[rows]),
            "scene": i64(scenes[rows]),
            "problem": i64(pid),
            "step": i64(step),
        }

    def paths(self, split: str = "train") -> list[np.ndarray]:
        """The stored paths of a split as ``(L, dof)`` float64 arrays, by problem id."""
        d = self.data_table(split)
        q = _fixed_to_numpy(d.column("q"), self.dof)
        pid = d.column("problem_id").to_numpy()
        if len(pid) == 0:
            return []
        cut = np.nonzero(np.diff(pid))[0] + 1
        return np.split(q, cut)


def open_dataset(source: str | Path, revision: str | None = None) -> Dataset:
    """A dataset from a directory, a hub repo id, or ``hf://datasets/<repo>[@rev]``."""
    p = Path(source)
    if isinstance(source, Path) or p.exists() or str(source).startswith((".", "/", "~")):
        p = p.expanduser()
        if not p.is_dir():
            raise PFError(f"dataset directory not found: {p}")
        return Dataset(p)
    from pfdata import hub

    repo, rev = hub.parse_source(str(source))
    return Dataset(hub.download(repo, "dataset", revision=revision or rev))


# ----------------------------------------------------------------------------- validation
def validate(root: str | Path, check_paths: bool = False) -> dict[str, Any]:
    """Check checksums, schema, version and cross-table consistency; raise PFError on the first fault.

    ``check_paths`` also re-checks every stored path for collisions (slow on big datasets).
    Returns the dataset's info.
    """
    root = Path(root)
    info = _read_info(root)
    sums = info.get("checksums")
    if not isinstance(sums, dict) or not sums:
        raise PFError(f"{root}: meta/info.json lists no checksums")
    for rel, digest in sums.items():
        f = root / rel
        if ".." in Path(rel).parts or not f.is_file():
            raise PFError(f"{root}: missing file {rel}")
        if sha256_file(f) != digest:
            raise PFError(f"{root}: checksum mismatch for {rel} (corrupt or modified file)")
    extra = sorted(p.relative_to(root).as_posix() for p in _dataset_files(root))
    extra = [r for r in extra if r not in sums and r != "meta/info.json"]
    if extra:
        raise PFError(f"{root}: file not listed in meta/info.json: {extra[0]}")
    ds = Dataset(root)
    dof = ds.dof
    scenes = ds.scenes_table()
    probs = ds.problems()
    for c in PROBLEM_COLUMNS:
        if c not in probs.column_names:
            raise PFError(f"{root}: meta/problems.parquet lacks column {c}")
    for c in ("start", "goal"):
        t = probs.schema.field(c).type
        if not pa.types.is_fixed_size_list(t) or t.list_size != dof:
            raise PFError(f"{root}: problems.{c} must be a fixed-size list of {dof} values, got {t}")
    sid = scenes.column("scene_id").to_numpy()
    if sorted(sid.tolist()) != list(range(ds.num_scenes)):
        raise PFError(f"{root}: scenes table ids are not 0..{ds.num_scenes - 1}")
    split_of = dict(zip(sid.tolist(), scenes.column("split").to_pylist(), strict=True))
    for split, ids in ds.splits.items():
        for s in ids:
            if split_of.get(s) != split:
                raise PFError(f"{root}: scene {s} is in split {split} in info.json but not in scenes.parquet")
    pid = probs.column("problem_id").to_numpy()
    if pid.tolist() != list(range(len(pid))) or len(pid) != info["num_problems"]:
        raise PFError(f"{root}: problem ids are not 0..{info['num_problems'] - 1}")
    p_scene = probs.column("scene_id").to_numpy()
    p_split = probs.column("split").to_pylist()
    if any(split_of.get(int(s)) != sp for s, sp in zip(p_scene, p_split, strict=True)):
        raise PFError(f"{root}: a problem's split differs from its scene's split")
    nconf = probs.column("num_configs").to_numpy()
    starts = _fixed_to_numpy(probs.column("start"), dof)
    goals = _fixed_to_numpy(probs.column("goal"), dof)
    total = 0
    for split in SPLITS:
        d = ds.data_table(split)
        t = d.schema.field("q").type
        if not pa.types.is_fixed_size_list(t) or t.list_size != dof:
            raise PFError(f"{root}: data q must be a fixed-size list of {dof} values, got {t}")
        dp = d.column("problem_id").to_numpy()
        if len(dp) == 0:
            continue
        total += len(dp)
        uniq, first, cnt = np.unique(dp, return_index=True, return_counts=True)
        if np.any(uniq < 0) or np.any(uniq >= len(pid)):
            raise PFError(f"{root}: data/{split} refers to unknown problems")
        if np.any(np.diff(dp) < 0):
            raise PFError(f"{root}: data/{split} rows are not ordered by problem")
        if np.any(cnt != nconf[uniq]) or any(p_split[u] != split for u in uniq[:: max(1, len(uniq) // 1000)]):
            raise PFError(f"{root}: data/{split} does not match num_configs / split of meta/problems.parquet")
        step = d.column("step").to_numpy()
        expect = np.arange(len(dp)) - np.repeat(first, cnt)
        if not np.array_equal(step, expect):
            raise PFError(f"{root}: data/{split} steps are not 0..num_configs-1 per problem")
        q = _fixed_to_numpy(d.column("q"), dof)
        if not np.all(np.isfinite(q)):
            raise PFError(f"{root}: data/{split} has non-finite configurations")
        last = first + cnt - 1
        if not (np.allclose(q[first], starts[uniq]) and np.allclose(q[last], goals[uniq])):
            raise PFError(f"{root}: data/{split}: a path does not start at its start or end at its goal")
        if check_paths:
            from pfdata.ompl_bridge import path_valid

            scs: dict[int, Any] = {}
            for u, f0, c in zip(uniq, first, cnt, strict=True):
                s = int(p_scene[u])
                sc = scs.get(s) or scs.setdefault(s, ds.scenario(s))
                if not path_valid(sc, q[f0 : f0 + c]):
                    raise PFError(f"{root}: the path of problem {u} is in collision")
    if total != info["num_configs"]:
        raise PFError(f"{root}: {total} configuration rows, info.json says {info['num_configs']}")
    return info


def info_text(root: str | Path) -> str:
    """A short human-readable summary of a dataset (for ``pfdata info``)."""
    ds = Dataset(root)
    i = ds.info
    lines = [
        f"dataset     {ds.root}",
        f"version     {i['codebase_version']}",
        f"scenario    {ds.scenario_name} (dof {ds.dof})",
        f"scenes      {ds.num_scenes}",
        f"problems    {i['num_problems']} (replaced unsolved pairs: {i.get('replaced_pairs', 0)})",
        f"configs     {i['num_configs']}",
        f"expert      {json.dumps(i['generator']['expert'], sort_keys=True)}",
        f"seed        {i['generator']['seed']}",
    ]
    for s in SPLITS:
        c = i["counts"][s]
        lines.append(f"split {s:<6}{c['scenes']} scenes, {c['problems']} problems, {c['configs']} configs")
    lines.append("checksums")
    lines += [f"  {h[:16]}  {rel}" for rel, h in i["checksums"].items()]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- hub
def push_dataset(root: str | Path, repo_id: str, revision: str | None = None, api: Any = None) -> str:
    """Validate, then upload exactly the dataset's files (those in info.json) and tag the format version."""
    import shutil
    import tempfile

    from pfdata import hub

    root = Path(root)
    info = validate(root)
    hub.check_repo_id(repo_id)
    hub.check_revision(revision)
    rels = [*info["checksums"], "meta/info.json"]
    with tempfile.TemporaryDirectory(prefix=".tmp-push-") as tmp:
        stage = Path(tmp) / "dataset"
        for rel in rels:
            dst = stage / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(root / rel, dst)
            except OSError:
                shutil.copy2(root / rel, dst)
        return hub.upload(stage, repo_id, "dataset", revision=revision, tag=info["codebase_version"], api=api)
