"""``pfdata export-mcap DIR --out FILE.mcap``: a dataset as one MCAP file of JSON messages.

Channels (``message_encoding = "json"``, each with a ``jsonschema`` schema, so Foxglove shows
typed fields and ``rerun`` / ``rerun.chunk.McapReader`` lists the channels and their messages):

- ``/meta``: one message, the dataset's ``meta/info.json`` (log time 0).
- ``/scenes``: one message per scene (log time = scene id, ns): ``scene_id``, ``split``,
  ``scene_seed``, ``kind``; a map as ``width``, ``height``, ``occupancy_png`` (base64 PNG,
  grayscale, 255 = free, 0 = obstacle, row 0 at the top: the contract's scene-file format) and
  ``obstacle_ratio``; a 3-D world as ``world`` (the contract's 6-D scene JSON: ``boxes`` with
  ``center``/``size``, ``cylinders`` with ``center``/``radius``/``height``) and ``params``; and
  ``cloud``, the obstacle point cloud ω (``[[x, y(, z)], ...]``).
- ``/demonstrations``: one message per problem (log time = problem id, ns): ``problem_id``,
  ``scene_id``, ``split``, ``pair_index``, ``start``, ``goal``, ``path`` (the stored
  configurations, start to goal), ``cost``, ``raw_cost``, ``planner``, ``iterations``,
  ``planning_time_s``, ``simplify_time_s``, ``num_configs``.

Every number is written with Python's shortest round-trip repr, so reading a message back gives
the stored float64 values exactly (the float32 cloud too). Log times are indexes, not clocks, and
the writer's library string is fixed: the same dataset always gives the same bytes. The file is
written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import base64
import io
import json
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np

from pfdata.errors import PFError

TOPIC_META = "/meta"
TOPIC_SCENES = "/scenes"
TOPIC_DEMOS = "/demonstrations"
TOPICS = (TOPIC_META, TOPIC_SCENES, TOPIC_DEMOS)
#: Written into the MCAP header (fixed, so that exports are byte-for-byte reproducible).
LIBRARY = "pfdata mcap export 1"

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_VEC = {"type": "array", "items": _NUM}
_POINTS = {"type": "array", "items": _VEC}

SCHEMAS: dict[str, tuple[str, dict[str, Any]]] = {
    TOPIC_META: (
        "pfdata.DatasetInfo",
        {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "pfdata.DatasetInfo",
            "description": "meta/info.json of a pfdata dataset",
            "type": "object",
            "properties": {
                "codebase_version": _STR,
                "scenario_name": _STR,
                "dof": _INT,
                "bounds": _POINTS,
                "num_scenes": _INT,
                "num_problems": _INT,
                "num_configs": _INT,
                "splits": {"type": "object"},
                "generator": {"type": "object"},
                "checksums": {"type": "object"},
            },
            "required": ["codebase_version", "scenario_name", "dof", "num_scenes", "num_problems"],
        },
    ),
    TOPIC_SCENES: (
        "pfdata.Scene",
        {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "pfdata.Scene",
            "description": "one scene: a 2-D occupancy map (base64 PNG) or a 3-D world, and its point cloud",
            "type": "object",
            "properties": {
                "scene_id": _INT,
                "split": _STR,
                "scene_seed": _INT,
                "kind": {"type": "string", "enum": ["map", "world3d"]},
                "seed": _INT,
                "width": _INT,
                "height": _INT,
                "occupancy_png": {
                    "type": "string",
                    "contentEncoding": "base64",
                    "contentMediaType": "image/png",
                    "description": "grayscale, 255 = free, 0 = obstacle, row 0 at the top",
                },
                "obstacle_ratio": _NUM,
                "world": {
                    "type": "object",
                    "properties": {
                        "boxes": {
                            "type": "array",
                            "items": {"type": "object", "properties": {"center": _VEC, "size": _VEC}},
                        },
                        "cylinders": {
                            "type": "array",
                            "items": {
                                "type": "object",
                                "properties": {"center": _VEC, "radius": _NUM, "height": _NUM},
                            },
                        },
                    },
                },
                "params": {"type": "object"},
                "cloud": {**_POINTS, "description": "obstacle point cloud ω (workspace units)"},
            },
            "required": ["scene_id", "split", "kind", "cloud"],
        },
    ),
    TOPIC_DEMOS: (
        "pfdata.Demonstration",
        {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "pfdata.Demonstration",
            "description": "one expert demonstration: a (start, goal) pair and its path",
            "type": "object",
            "properties": {
                "problem_id": _INT,
                "scene_id": _INT,
                "split": _STR,
                "pair_index": _INT,
                "start": _VEC,
                "goal": _VEC,
                "path": {**_POINTS, "description": "configurations from start to goal"},
                "cost": _NUM,
                "raw_cost": _NUM,
                "planner": _STR,
                "iterations": _INT,
                "planning_time_s": _NUM,
                "simplify_time_s": _NUM,
                "num_configs": _INT,
            },
            "required": ["problem_id", "scene_id", "split", "start", "goal", "path", "cost", "planner"],
        },
    ),
}


# ----------------------------------------------------------------------------- encoding
def _dumps(obj: Any) -> bytes:
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
    except ValueError as exc:  # NaN / inf have no JSON form
        raise PFError(f"cannot export a non-finite value as JSON ({exc})") from exc


def occupancy_png(occupancy: np.ndarray) -> bytes:
    """A map as PNG bytes: grayscale, 255 = free, 0 = obstacle, row 0 at the top."""
    from PIL import Image

    img = np.where(np.asarray(occupancy).astype(bool), 0, 255).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(img, mode="L").save(buf, format="PNG")
    return buf.getvalue()


def occupancy_from_png(data: bytes) -> np.ndarray:
    """Inverse of :func:`occupancy_png`: ``(H, W)`` uint8, 1 = obstacle (pixel < 128)."""
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(data)).convert("L"))
    return (img < 128).astype(np.uint8)


def scene_message(scene: Any, cloud: np.ndarray, **fields: Any) -> dict[str, Any]:
    """The ``/scenes`` message of one scene (``fields``: scene_id, split, scene_seed...)."""
    rec = scene.to_record()
    msg: dict[str, Any] = {**fields, "kind": scene.kind, "seed": int(rec.get("seed", -1))}
    if scene.kind == "map":
        msg.update(
            width=int(scene.width),
            height=int(scene.height),
            occupancy_png=base64.b64encode(occupancy_png(scene.occupancy)).decode("ascii"),
            obstacle_ratio=float(scene.obstacle_ratio),
        )
    elif scene.kind == "world3d":
        msg["world"] = json.loads(scene.to_json())
        msg["params"] = json.loads(rec.get("params") or "{}")
    else:
        raise PFError(f"cannot export a scene of kind {scene.kind!r}")
    msg["cloud"] = np.asarray(cloud, dtype=np.float32).astype(np.float64).tolist()
    return msg


def scene_from_message(msg: dict[str, Any]) -> Any:
    """Rebuild the scene of a ``/scenes`` message (its occupancy / obstacles, seed and params)."""
    seed = msg.get("seed", -1)
    seed = None if seed is None or int(seed) < 0 else int(seed)
    if msg.get("kind") == "map":
        from pfdata.scenes.maps import OccupancyMap

        occ = occupancy_from_png(base64.b64decode(msg["occupancy_png"]))
        if occ.shape != (int(msg["height"]), int(msg["width"])):
            said = f"{msg['height']}x{msg['width']}"
            got = f"{occ.shape[0]}x{occ.shape[1]}"
            raise PFError(f"scene {msg.get('scene_id')}: the PNG is {got}, the message says {said}")
        return OccupancyMap(occ, seed=seed)
    if msg.get("kind") == "world3d":
        from pfdata.scenes.world3d import World3D, world_from_dict

        w = world_from_dict(msg["world"], source=f"scene {msg.get('scene_id')}")
        return World3D(w.boxes, w.cylinders, seed=seed, params=dict(msg.get("params") or {}))
    raise PFError(f"unknown scene kind {msg.get('kind')!r}")


# ----------------------------------------------------------------------------- export
def _check_out(root: Path, out: Path) -> None:
    if out.suffix != ".mcap":
        raise PFError(f"--out must name a .mcap file, got {out}")
    if out.is_dir():
        raise PFError(f"--out {out} is a directory")
    try:
        inside = out.resolve().is_relative_to(root.resolve())
    except OSError:
        inside = False
    if inside:
        raise PFError(f"--out {out} is inside the dataset directory (the dataset would no longer validate)")


def _paths_by_problem(ds: Any) -> dict[int, np.ndarray]:
    """Every stored path, keyed by problem id (read split by split, column-wise)."""
    from pfdata.dataset import SPLITS, _fixed_to_numpy

    out: dict[int, np.ndarray] = {}
    for split in SPLITS:
        d = ds.data_table(split)
        if d.num_rows == 0:
            continue
        q = _fixed_to_numpy(d.column("q"), ds.dof)
        pid = d.column("problem_id").to_numpy()
        cut = np.flatnonzero(np.diff(pid)) + 1
        for p, path in zip(pid[np.r_[0, cut]], np.split(q, cut), strict=True):
            out[int(p)] = path
    return out


def export_mcap(dataset_dir: str | os.PathLike, out: str | os.PathLike) -> int:
    """Write the dataset in ``dataset_dir`` (validated first) to ``out`` as MCAP; returns the message count."""
    from mcap.writer import CompressionType, Writer

    from pfdata.cliutil import atomic_path
    from pfdata.dataset import Dataset, _fixed_to_numpy, validate

    root, out = Path(dataset_dir), Path(out)
    if not root.is_dir():
        raise PFError(f"dataset directory not found: {root}")
    _check_out(root, out)
    validate(root)
    ds = Dataset(root)
    info = ds.info

    scenes = ds.scenes_table()
    wd = int(info["workspace_dim"])
    n_cloud = int(info["features"]["scenes"]["cloud"]["shape"][0])
    clouds = _fixed_to_numpy(scenes.column("cloud"), n_cloud * wd, np.float32).reshape(-1, n_cloud, wd)
    probs = ds.problems()
    dof = ds.dof
    starts = _fixed_to_numpy(probs.column("start"), dof)
    goals = _fixed_to_numpy(probs.column("goal"), dof)
    cols = {c: probs.column(c).to_pylist() for c in probs.column_names if c not in ("start", "goal")}
    paths = _paths_by_problem(ds)

    count = 0
    with atomic_path(out) as tmp:
        with open(tmp, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="", library=LIBRARY)
            chan = {}
            for topic, (name, schema) in SCHEMAS.items():
                sid = w.register_schema(name=name, encoding="jsonschema", data=_dumps(schema))
                meta = {"scenario": ds.scenario_name, "dof": str(dof), "codebase_version": info["codebase_version"]}
                chan[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid, metadata=meta)

            def emit(topic: str, t: int, msg: dict[str, Any]) -> None:
                nonlocal count
                w.add_message(chan[topic], log_time=int(t), publish_time=int(t), data=_dumps(msg), sequence=count)
                count += 1

            w.add_metadata(
                "pfdata",
                {
                    "codebase_version": str(info["codebase_version"]),
                    "scenario": ds.scenario_name,
                    "dof": str(dof),
                    "num_scenes": str(ds.num_scenes),
                    "num_problems": str(info["num_problems"]),
                },
            )
            emit(TOPIC_META, 0, info)

            rows = scenes.drop_columns(["cloud"]).to_pylist()
            for row in sorted(range(len(rows)), key=lambda j: rows[j]["scene_id"]):
                rec = rows[row]
                k = int(rec["scene_id"])
                msg = scene_message(
                    ds.scene(k), clouds[row], scene_id=k, split=rec["split"], scene_seed=int(rec["scene_seed"])
                )
                emit(TOPIC_SCENES, k, msg)

            for i, pid in enumerate(cols["problem_id"]):
                path = paths.get(int(pid))
                if path is None:
                    raise PFError(f"{root}: problem {pid} has no stored path")
                msg = {
                    "problem_id": int(pid),
                    "scene_id": int(cols["scene_id"][i]),
                    "split": cols["split"][i],
                    "pair_index": int(cols["pair_index"][i]),
                    "start": starts[i].tolist(),
                    "goal": goals[i].tolist(),
                    "path": path.tolist(),
                    "cost": float(cols["cost"][i]),
                    "raw_cost": float(cols["raw_cost"][i]),
                    "planner": cols["planner"][i],
                    "iterations": int(cols["iterations"][i]),
                    "planning_time_s": float(cols["planning_time_s"][i]),
                    "simplify_time_s": float(cols["simplify_time_s"][i]),
                    "num_configs": int(cols["num_configs"][i]),
                }
                emit(TOPIC_DEMOS, int(pid), msg)
            w.finish()
        os.chmod(tmp, 0o644)
    return count


# ----------------------------------------------------------------------------- reading
def read_mcap(path: str | os.PathLike) -> dict[str, Any]:
    """Read an export back: ``{"messages": {topic: [decoded JSON, ...]}, "log_times": {topic: [ns, ...]},
    "schemas": {topic: (name, encoding, schema dict)}, "metadata": {name: dict}, "library": str}``,
    messages in file order. Raises :class:`PFError` on a file that is not a readable MCAP."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    path = Path(path)
    if not path.is_file():
        raise PFError(f"MCAP file not found: {path}")
    out: dict[str, Any] = {"messages": {}, "log_times": {}, "schemas": {}, "metadata": {}, "library": ""}
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            out["library"] = reader.get_header().library
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                t = channel.topic
                if schema is not None and t not in out["schemas"]:
                    out["schemas"][t] = (schema.name, schema.encoding, json.loads(schema.data))
                if channel.message_encoding != "json":
                    raise PFError(f"{path}: channel {t} is not JSON encoded ({channel.message_encoding})")
                out["messages"].setdefault(t, []).append(json.loads(message.data))
                out["log_times"].setdefault(t, []).append(int(message.log_time))
            for md in reader.iter_metadata():
                out["metadata"][md.name] = dict(md.metadata)
    except (McapError, ValueError, EOFError, OSError, KeyError, struct.error) as exc:
        raise PFError(f"{path}: not a readable MCAP file ({' '.join(str(exc).split()) or type(exc).__name__})") from exc
    return out
