"""Rerun views of pfdata objects: scenes, configurations in the workspace, and a dataset's scene.

The helpers here are shared by every ``.rrd`` writer of the toolkit (``pfbench.rrd`` for planning
runs, ``pfmodels.views`` for sample plots, ``pfdata view`` for datasets):

- :func:`recording_file`: a rerun file recording written atomically (temp name, renamed once the
  recording is closed, so a killed writer leaves no ``.rrd`` or one that verifies);
- :func:`log_scene`: a 2-D map as an image, a 3-D world as boxes and cylinders;
- :func:`workspace_points` / :func:`arm_strips`: where configurations are drawn (the point itself,
  a 4-D arm's base, a 6-D arm's end effector) and the 4-D arm as line strips;
- :func:`log_robot_meshes` / :func:`send_robot_poses`: the 6-D arm's link meshes posed by
  ``rr.Transform3D`` along a sequence of configurations.

:func:`run_view` is ``pfdata view DIR --map K --rrd FILE.rrd``: the scene, its start/goal pairs and
its demonstrations (paths as line strips; 6-D through the end effector).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from pfdata.errors import PFError

#: Rerun application id of every recording the toolkit writes.
APP_ID = "plannerflows"

START_COLOR = np.array([40, 90, 255, 255], dtype=np.uint8)
GOAL_COLOR = np.array([230, 30, 30, 255], dtype=np.uint8)
OBSTACLE_GRAY = 60
FREE_GRAY = 245


# ------------------------------------------------------------------ files
@contextlib.contextmanager
def recording_file(path: str | os.PathLike, recording_id: str, blueprint: Any = None) -> Iterator[Any]:
    """A ``rr.RecordingStream`` whose file sink writes ``path`` atomically.

    The stream saves to a temporary name beside ``path``; on normal exit it is flushed and
    disconnected (which writes the footer) and only then renamed onto ``path``. On an exception
    (or a kill) nothing appears under ``path``.
    """
    import rerun as rr

    from pfdata.cliutil import atomic_path

    path = Path(path)
    if path.suffix != ".rrd":
        raise PFError(f"a rerun recording must end in .rrd, got {path.name}")
    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(APP_ID, recording_id=recording_id, send_properties=False)
        rec.save(str(tmp), default_blueprint=blueprint)
        try:
            yield rec
            rec.flush()
        finally:
            rec.disconnect()
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)


def read_rrd(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """Read a recording back (``rerun.chunk.RrdReader``): per entity path, ``rows`` (temporal
    rows), ``static`` (bool), ``timelines`` (set) and ``columns`` (component name -> Python list of
    per-row values, chunks concatenated in file order; times as int nanoseconds).
    For tests and checks of small files."""
    import pyarrow as pa
    import rerun.chunk as rc

    out: dict[str, dict[str, Any]] = {}
    for chunk in rc.RrdReader(str(path)).stream():
        e = out.setdefault(chunk.entity_path, {"rows": 0, "static": True, "timelines": set(), "columns": {}})
        batch = chunk.to_record_batch()
        if not chunk.is_static:
            e["rows"] += chunk.num_rows
            e["static"] = False
        e["timelines"].update(chunk.timeline_names)
        for name in batch.schema.names:
            if name == "rerun.controls.RowId":
                continue
            col = batch.column(name)
            if pa.types.is_duration(col.type) or pa.types.is_timestamp(col.type):
                col = col.cast(pa.int64())  # nanoseconds
            e["columns"].setdefault(name, []).extend(col.to_pylist())
    return out


def check_rrd_path(path: str | os.PathLike) -> Path:
    """``path`` as a :class:`Path` if it names an ``.rrd`` file in a usable place; one-line error otherwise."""
    path = Path(path)
    if path.suffix != ".rrd":
        raise PFError(f"--rrd must name a .rrd file, got {path}")
    if path.is_dir():
        raise PFError(f"--rrd {path} is a directory")
    return path


# ------------------------------------------------------------------ scenes
def workspace_dim(scenario: Any) -> int:
    """2 for the map scenarios, 3 for the 6-D world."""
    return 3 if scenario.name == "6d" else 2


def log_scene(rec: Any, entity: str, scene: Any) -> None:
    """Log a scene statically: a map as a grayscale image (pixel = 1 unit, row 0 at the top, as
    the configurations), a 3-D world as ``rr.Boxes3D`` + ``rr.Cylinders3D`` over a floor grid."""
    import rerun as rr

    kind = getattr(scene, "kind", None)
    if kind == "map":
        occ = np.asarray(scene.occupancy).astype(bool)
        img = np.where(occ, OBSTACLE_GRAY, FREE_GRAY).astype(np.uint8)
        rec.log(entity, rr.Image(img, color_model="L", draw_order=-10.0), static=True)
    elif kind == "world3d":
        boxes = np.asarray(scene.boxes, dtype=np.float64).reshape(-1, 6)
        cyls = np.asarray(scene.cylinders, dtype=np.float64).reshape(-1, 5)
        if len(boxes):
            rec.log(
                f"{entity}/boxes",
                rr.Boxes3D(centers=boxes[:, :3], sizes=boxes[:, 3:], colors=[150, 150, 160], fill_mode="solid"),
                static=True,
            )
        if len(cyls):
            rec.log(
                f"{entity}/cylinders",
                rr.Cylinders3D(
                    centers=cyls[:, :3], radii=cyls[:, 3], lengths=cyls[:, 4], colors=[170, 150, 120], fill_mode="solid"
                ),
                static=True,
            )
        rec.log(
            f"{entity}/floor",
            rr.Boxes3D(centers=[[0, 0, -0.005]], sizes=[[3, 3, 0.01]], colors=[220, 220, 220]),
            static=True,
        )
    else:
        raise PFError(f"cannot draw a scene of kind {kind!r}")


def workspace_points(scenario: Any, Q: np.ndarray) -> np.ndarray:
    """Where configurations ``(N, dof)`` are drawn: the point (2-D), the arm's base (4-D), the
    end effector (6-D). Returns ``(N, 2)`` or ``(N, 3)`` float32."""
    Q = np.asarray(Q, dtype=np.float64).reshape(-1, scenario.dof)
    if scenario.name == "6d":
        if len(Q) == 0:
            return np.zeros((0, 3), dtype=np.float32)
        if hasattr(scenario, "end_effector"):
            return np.asarray(scenario.end_effector(Q), dtype=np.float32)
        return link_transforms(scenario, Q)[:, -1, :3, 3].astype(np.float32)
    return np.ascontiguousarray(Q[:, :2], dtype=np.float32)


def arm_strips(scenario: Any, Q: np.ndarray) -> np.ndarray:
    """``(N, 3, 2)`` base, elbow and tip of a 4-D arm (one line strip per configuration)."""
    if not hasattr(scenario, "link_points"):
        raise PFError(f"scenario {scenario.name} has no planar arm to draw")
    return np.asarray(scenario.link_points(np.asarray(Q, dtype=np.float64).reshape(-1, scenario.dof)), np.float32)


def densify(scenario: Any, path: np.ndarray, steps: int) -> np.ndarray:
    """About ``steps`` configurations along ``path`` (waypoints kept), interpolated in C-space."""
    path = np.asarray(path, dtype=np.float64).reshape(-1, scenario.dof)
    if len(path) < 2:
        return path
    seg = np.atleast_1d(scenario.distance(path[:-1], path[1:]))
    total = float(seg.sum())
    out = [path[:1]]
    for a, b, d in zip(path[:-1], path[1:], seg, strict=True):
        k = max(1, int(np.ceil(steps * d / total))) if total > 0 else 1
        out.append(scenario.interpolate(a, b, np.arange(1, k + 1) / k))
    return np.concatenate(out, axis=0)


# ------------------------------------------------------------------ 6-D robot
def _robot_model(scenario: Any) -> Any:
    """The packaged TX90L model (for scenarios that do not pose their own links)."""
    from pfdata.kinematics import tx90_model

    return tx90_model()


def link_transforms(scenario: Any, Q: np.ndarray) -> np.ndarray:
    """``(N, L, 4, 4)`` link poses of the 6-D arm (the scenario's own, else the packaged TX90L)."""
    if hasattr(scenario, "link_transforms"):
        return np.asarray(scenario.link_transforms(Q), dtype=np.float64)
    return _robot_model(scenario).link_transforms(Q)


def log_robot_meshes(
    rec: Any, entity: str, scenario: Any, color: tuple[int, int, int, int] = (230, 140, 40, 200)
) -> list[int]:
    """Log every link mesh (link frame) statically under ``entity/link_<i>``; returns the link indices."""
    import rerun as rr

    from pfdata.kinematics import link_meshes

    meshes = scenario.link_meshes() if hasattr(scenario, "link_meshes") else link_meshes(_robot_model(scenario))
    links = []
    for i, mesh in enumerate(meshes):
        if mesh is None:
            continue
        v, f = mesh
        rec.log(
            f"{entity}/link_{i}",
            rr.Mesh3D(vertex_positions=v, triangle_indices=f, albedo_factor=color),
            static=True,
        )
        links.append(i)
    return links


def send_robot_poses(rec: Any, entity: str, scenario: Any, Q: np.ndarray, links: list[int], indexes: list[Any]) -> None:
    """Pose ``entity/link_<i>`` for every configuration of ``Q`` (one row per index value)."""
    import rerun as rr

    T = link_transforms(scenario, Q)
    for i in links:
        rec.send_columns(
            f"{entity}/link_{i}",
            indexes=indexes,
            columns=rr.Transform3D.columns(translation=T[:, i, :3, 3], mat3x3=T[:, i, :3, :3]),
        )


def log_configurations(rec: Any, entity: str, scenario: Any, Q: np.ndarray, color: np.ndarray, radius: float) -> None:
    """Log configurations statically as points in the workspace (2-D or 3-D)."""
    import rerun as rr

    P = workspace_points(scenario, Q)
    arch = rr.Points3D if P.shape[1] == 3 else rr.Points2D
    rec.log(entity, arch(P, colors=color, radii=radius), static=True)


def point_radius(scenario: Any) -> float:
    """A visible point radius in workspace units (map units or metres)."""
    return 0.015 if scenario.name == "6d" else 1.2


# ------------------------------------------------------------------ dataset view
def _path_strips(scenario: Any, q: np.ndarray, problem: np.ndarray) -> list[np.ndarray]:
    """Workspace line strips, one per problem, of rows ``q`` ordered by problem then step."""
    if len(q) == 0:
        return []
    cut = np.flatnonzero(np.diff(problem)) + 1
    P = workspace_points(scenario, q)
    return np.split(P, cut)


def log_dataset_scene(rec: Any, ds: Any, k: int) -> dict[str, int]:
    """Log scene ``k`` of dataset ``ds``: the scene, the start/goal pairs and the demonstrations.

    Returns the counts it logged (``pairs``, ``paths``, ``configs``).
    """
    import rerun as rr

    scenario = ds.scenario(k)
    table = ds.problems()
    scene_ids = np.asarray(table.column("scene_id").to_numpy())
    sel = np.flatnonzero(scene_ids == k)
    splits = np.asarray(table.column("split").to_pylist(), dtype=object)[sel] if len(sel) else np.array([])
    problem_ids = np.asarray(table.column("problem_id").to_numpy())[sel]
    starts = (
        np.asarray(table.column("start").to_pylist(), dtype=np.float64).reshape(-1, scenario.dof)[sel]
        if len(sel)
        else None
    )
    goals = (
        np.asarray(table.column("goal").to_pylist(), dtype=np.float64).reshape(-1, scenario.dof)[sel]
        if len(sel)
        else None
    )

    log_scene(rec, "world/scene", scenario.scene)
    rec.log("dataset/info", rr.AnyValues(scene=int(k), scenario=str(scenario.name), pairs=int(len(sel))), static=True)
    counts = {"pairs": int(len(sel)), "paths": 0, "configs": 0}
    if not len(sel):
        return counts
    r = point_radius(scenario)
    log_configurations(rec, "world/starts", scenario, starts, START_COLOR, r * 1.5)
    log_configurations(rec, "world/goals", scenario, goals, GOAL_COLOR, r * 1.5)

    strips: list[np.ndarray] = []
    for split in sorted(set(splits.tolist())):
        t = ds.tensors(split)
        prob = t["problem"].numpy()
        keep = np.isin(prob, problem_ids)
        if not keep.any():
            continue
        q = t["q"].numpy()[keep].astype(np.float64)
        pr = prob[keep]
        counts["configs"] += int(len(q))
        strips.extend(_path_strips(scenario, q, pr))
    counts["paths"] = len(strips)
    if strips:
        arch = rr.LineStrips3D if strips[0].shape[1] == 3 else rr.LineStrips2D
        rec.log("world/demonstrations", arch(strips, colors=[20, 160, 60, 255], radii=r * 0.4), static=True)
    if scenario.name == "4d" and strips:
        rec.log(
            "world/start_arms",
            rr.LineStrips2D(arm_strips(scenario, starts), colors=START_COLOR, radii=0.5),
            static=True,
        )
        rec.log(
            "world/goal_arms", rr.LineStrips2D(arm_strips(scenario, goals), colors=GOAL_COLOR, radii=0.5), static=True
        )
    return counts


def run_view(args: Any) -> int:
    """``pfdata view DIR --map K --rrd FILE.rrd`` (``args.dir``, ``args.map``, ``args.rrd``)."""
    import pfdata

    out = check_rrd_path(args.rrd)
    ds = pfdata.load(args.dir)
    k = int(args.map)
    if not 0 <= k < int(ds.num_scenes):
        raise PFError(f"--map {k} is out of range: the dataset has scenes 0..{int(ds.num_scenes) - 1}")
    with recording_file(out, recording_id=f"dataset-{Path(str(args.dir)).name}-scene-{k}") as rec:
        counts = log_dataset_scene(rec, ds, k)
    print(f"wrote {out}: scene {k}, {counts['pairs']} pairs, {counts['paths']} demonstrations")
    return 0
