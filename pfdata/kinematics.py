"""The 6-D robot (Stäubli TX90L + PR2 gripper): reading Klamp't ``.rob`` files, forward kinematics.

A :class:`RobotModel` is a tree of links; link ``i`` has a fixed transform ``T_parent[i]`` from its
parent's frame and a revolute joint about ``axis[i]`` applied after it:
``T_world[i] = T_world[parent[i]] · T_parent[i] · Rot(axis[i], q[i])``. ``mount L "file.rob" R t``
appends the sub-robot's links (renumbered after the main ones) with its root attached to link
``L`` by ``(R, t)``. Rotations in ``TParent`` and ``mount`` are written row by row.

Only the links whose joint limits differ (``qMin < qMax``) are degrees of freedom; the others
stay at their ``qDeg`` value (the gripper fingers) or 0. For the TX90 that leaves the 6 arm joints.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from pfdata.errors import PFError

#: Directory of the packaged robot files (``tx90pr2.rob``, meshes, ``spheres.npz``).
ROBOT_DIR = Path(__file__).resolve().parent / "robots"
TX90_FILE = ROBOT_DIR / "tx90pr2.rob"


@dataclass
class RobotModel:
    """A kinematic tree read from a ``.rob`` file (mounted sub-robots included)."""

    names: list[str]
    parents: np.ndarray  # (L,) int, -1 for the root
    t_parent: np.ndarray  # (L, 4, 4) fixed transform from the parent link
    axes: np.ndarray  # (L, 3) unit joint axes (link frame)
    q_min: np.ndarray  # (L,) rad
    q_max: np.ndarray  # (L,) rad
    q_fixed: np.ndarray  # (L,) rad: value of the joints that are not degrees of freedom
    geometry: list[Path | None]  # mesh file per link
    geom_scale: np.ndarray  # (L,)
    no_self_collision: set[tuple[int, int]] = field(default_factory=set)
    movable: np.ndarray | None = None  # (L,) bool: False for mounted sub-robots' joints (fixed at q_fixed)

    @property
    def num_links(self) -> int:
        return len(self.names)

    @property
    def dof_links(self) -> np.ndarray:
        """Indices of the links whose joint is a degree of freedom (``q_min < q_max``, not mounted)."""
        return np.flatnonzero((self.q_max > self.q_min) & self.movable)

    def __post_init__(self) -> None:
        if self.movable is None:
            self.movable = np.ones(len(self.names), dtype=bool)

    def self_collision_pairs(self) -> list[tuple[int, int]]:
        """Link pairs checked for self-collision: both have geometry, not parent/child, not listed
        in ``noselfcollision`` (the rule Klamp't applies)."""
        out = []
        for i in range(self.num_links):
            for j in range(i + 1, self.num_links):
                if self.geometry[i] is None or self.geometry[j] is None:
                    continue
                if self.parents[j] == i or self.parents[i] == j:
                    continue
                if (i, j) in self.no_self_collision:
                    continue
                out.append((i, j))
        return out

    def full_config(self, Q: np.ndarray) -> np.ndarray:
        """``(N, L)`` joint values of every link from ``(N, dof)`` degrees of freedom."""
        Q = np.atleast_2d(np.asarray(Q, dtype=np.float64))
        full = np.broadcast_to(self.q_fixed, (Q.shape[0], self.num_links)).copy()
        full[:, self.dof_links] = Q
        return full

    def link_transforms(self, Q: np.ndarray) -> np.ndarray:
        """``(N, L, 4, 4)`` world transform of every link for ``(N, dof)`` configurations."""
        full = self.full_config(Q)
        n = full.shape[0]
        out = np.empty((n, self.num_links, 4, 4))
        for i in range(self.num_links):
            rot = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
            rot[:, :3, :3] = axis_angle_matrices(self.axes[i], full[:, i])
            local = self.t_parent[i] @ rot
            p = self.parents[i]
            out[:, i] = local if p < 0 else out[:, p] @ local
        return out


def axis_angle_matrices(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """``(N, 3, 3)`` rotations about a unit ``axis`` by ``angles`` (Rodrigues)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.outer(angles, axis)).as_matrix()


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


_TOKEN = re.compile(r'"([^"]*)"|(\S+)')


def _read_rob_fields(path: Path) -> list[tuple[str, list[str]]]:
    """``(keyword, values)`` in file order. Like Klamp't, values run until the next bare word, so
    line breaks and ``\\`` continuations do not matter; quoted strings are values."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise PFError(f"cannot read robot file {path}: {exc}") from exc
    text = re.sub(r"#[^\n]*", " ", text).replace("\\", " ")
    out: list[tuple[str, list[str]]] = []
    for m in _TOKEN.finditer(text):
        quoted, bare = m.group(1), m.group(2)
        in_mount = bool(out) and out[-1][0] == "mount"
        mount_word = in_mount and (bare == "as" or out[-1][1][-1:] == ["as"])
        if quoted is not None or re.fullmatch(_NUMBER, bare) or mount_word:
            if not out:
                raise PFError(f"{path.name}: value {m.group(0)!r} before any keyword")
            out[-1][1].append(quoted if quoted is not None else bare)
        else:
            out.append((bare.lower(), []))
    return out


def _floats(tokens: list[str], what: str, path: Path) -> np.ndarray:
    try:
        return np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError as exc:
        raise PFError(f"{path.name}: {what} has a non-number: {exc}") from exc


def _rigid(values: np.ndarray) -> np.ndarray:
    """12 numbers (rotation row by row, then translation) -> 4×4."""
    t = np.eye(4)
    t[:3, :3] = values[:9].reshape(3, 3)
    t[:3, 3] = values[9:12]
    return t


def read_rob(path: str | Path) -> RobotModel:
    """Parse a Klamp't ``.rob`` file (the subset the TX90/PR2 files use), following ``mount``."""
    path = Path(path)
    fields: dict[str, list[str]] = {}
    mounts: list[list[str]] = []
    noself: list[tuple[int, int]] = []
    for key, rest in _read_rob_fields(path):
        if key == "mount":
            mounts.append(rest)
        elif key == "noselfcollision":
            vals = [int(v) for v in rest]
            noself.extend((min(a, b), max(a, b)) for a, b in zip(vals[0::2], vals[1::2], strict=True))
        else:
            fields.setdefault(key, []).extend(rest)
    try:
        parents = np.array([int(v) for v in fields["parents"]])
        n = parents.size
        tp = _floats(fields["tparent"], "TParent", path).reshape(n, 12)
        axes = _floats(fields["axis"], "axis", path).reshape(n, 3)
        q_min = np.radians(_floats(fields["qmindeg"], "qMinDeg", path))
        q_max = np.radians(_floats(fields["qmaxdeg"], "qMaxDeg", path))
    except (KeyError, ValueError) as exc:
        raise PFError(f"{path.name}: missing or malformed field {exc}") from exc
    q_fixed = np.radians(_floats(fields["qdeg"], "qDeg", path)) if "qdeg" in fields else np.zeros(n)
    geom = [None if g == "" else path.parent / g for g in fields.get("geometry", [""] * n)]
    scale = _floats(fields["geomscale"], "geomscale", path) if "geomscale" in fields else np.ones(n)
    if len(geom) != n or scale.size != n or q_min.size != n or q_max.size != n or q_fixed.size != n:
        raise PFError(f"{path.name}: per-link fields must have {n} values (one per link)")
    model = RobotModel(
        names=[f"link{i}" for i in range(n)],
        parents=parents,
        t_parent=np.stack([_rigid(v) for v in tp]),
        axes=axes / np.linalg.norm(axes, axis=1, keepdims=True),
        q_min=q_min,
        q_max=q_max,
        q_fixed=q_fixed,
        geometry=geom,
        geom_scale=scale,
        no_self_collision=set(noself),
    )
    for m in mounts:
        link, sub_file = int(m[0]), m[1]
        mount_t = _rigid(_floats(m[2:14], "mount", path))
        name = m[15] if len(m) > 15 and m[14] == "as" else Path(sub_file).stem
        model = _mount(model, read_rob(path.parent / sub_file), link, mount_t, name)
    return model


def _mount(base: RobotModel, sub: RobotModel, link: int, mount_t: np.ndarray, name: str) -> RobotModel:
    off = base.num_links
    parents = np.where(sub.parents < 0, link, sub.parents + off)
    t_parent = sub.t_parent.copy()
    roots = sub.parents < 0
    t_parent[roots] = mount_t @ t_parent[roots]
    out = RobotModel(
        names=base.names + [f"{name}:{s}" for s in sub.names],
        parents=np.concatenate([base.parents, parents]),
        t_parent=np.concatenate([base.t_parent, t_parent]),
        axes=np.concatenate([base.axes, sub.axes]),
        q_min=np.concatenate([base.q_min, sub.q_min]),
        q_max=np.concatenate([base.q_max, sub.q_max]),
        q_fixed=np.concatenate([base.q_fixed, sub.q_fixed]),
        geometry=base.geometry + sub.geometry,
        geom_scale=np.concatenate([base.geom_scale, sub.geom_scale]),
        no_self_collision=base.no_self_collision | {(a + off, b + off) for a, b in sub.no_self_collision},
        # A mounted sub-robot's joints (the gripper fingers) stay at their qDeg values.
        movable=np.concatenate([base.movable, np.zeros(sub.num_links, dtype=bool)]),
    )
    return out


def read_off(path: str | Path, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (V, 3) float64, faces (F, 3) int32)`` of an OFF mesh (polygons fanned into triangles)."""
    path = Path(path)
    try:
        tokens = re.sub(r"#[^\n]*", " ", path.read_text()).split()
    except OSError as exc:
        raise PFError(f"cannot read mesh {path}: {exc}") from exc
    if not tokens or tokens[0] != "OFF":
        raise PFError(f"{path.name}: not an OFF file")
    nv, nf = int(tokens[1]), int(tokens[2])
    pos = 4
    verts = np.array(tokens[pos : pos + 3 * nv], dtype=np.float64).reshape(nv, 3) * scale
    pos += 3 * nv
    faces = []
    for _ in range(nf):
        k = int(tokens[pos])
        idx = [int(v) for v in tokens[pos + 1 : pos + 1 + k]]
        pos += 1 + k
        faces.extend((idx[0], idx[i], idx[i + 1]) for i in range(1, k - 1))
    return verts, np.asarray(faces, dtype=np.int32).reshape(-1, 3)


@lru_cache(maxsize=2)
def tx90_model(path: str = str(TX90_FILE)) -> RobotModel:
    """The packaged TX90L + PR2 gripper (12 links: arm 0..6, gripper 7..11; 6 DOF)."""
    return read_rob(path)


def link_meshes(model: RobotModel | None = None) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """Per link: ``(vertices in the link frame, metres; faces)`` from the shipped ``.off`` files,
    ``None`` for a link without geometry."""
    model = tx90_model() if model is None else model
    return [
        _mesh_cached(str(g), float(s)) if g is not None else None
        for g, s in zip(model.geometry, model.geom_scale, strict=True)
    ]


@lru_cache(maxsize=32)
def _mesh_cached(path: str, scale: float) -> tuple[np.ndarray, np.ndarray]:
    v, f = read_off(path, scale)
    v.flags.writeable = False
    f.flags.writeable = False
    return v, f
