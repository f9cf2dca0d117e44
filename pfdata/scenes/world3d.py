"""3-D worlds of the ``6d`` scenario: axis-aligned boxes and vertical cylinders, metres.

The floor z = 0 is always there (implicitly; it is not an obstacle of the scene and gets no
points in ω). The robot's base stands at the origin.

``generate_world(seed)`` builds the paper's structured worlds: thin poles standing on the floor
around the robot, a table, and a few objects resting on the table top or the floor (every object
is in contact with a surface). Obstacles keep out of a small disc around the robot base.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from pfdata.errors import PFError

#: Nothing is generated closer than this (horizontally, metres) to the robot's base axis.
BASE_CLEARANCE = 0.35
POLE_SIZE = 0.05
POLE_RANGE = 0.9


@dataclass
class World3D:
    """A 3-D scene: ``boxes (B, 6)`` = centre xyz + size xyz, ``cylinders (C, 5)`` = centre xyz,
    radius, height (axis along z)."""

    boxes: np.ndarray
    cylinders: np.ndarray
    seed: int | None = None
    params: dict[str, Any] = field(default_factory=dict)

    kind: ClassVar[str] = "world3d"

    def __post_init__(self) -> None:
        self.boxes = np.asarray(self.boxes, dtype=np.float64).reshape(-1, 6)
        self.cylinders = np.asarray(self.cylinders, dtype=np.float64).reshape(-1, 5)
        if not (np.all(np.isfinite(self.boxes)) and np.all(np.isfinite(self.cylinders))):
            raise PFError("world3d: obstacle values must be finite")
        if np.any(self.boxes[:, 3:] <= 0) or np.any(self.cylinders[:, 3:] <= 0):
            raise PFError("world3d: box sizes, cylinder radii and heights must be > 0")

    # ----------------------------------------------------------- geometry
    def box_bounds(self) -> np.ndarray:
        """``(B, 6)`` as ``(xmin, ymin, zmin, xmax, ymax, zmax)`` (the collision kernels' form)."""
        c, h = self.boxes[:, :3], 0.5 * self.boxes[:, 3:]
        return np.ascontiguousarray(np.concatenate([c - h, c + h], axis=1))

    def cylinder_bounds(self) -> np.ndarray:
        """``(C, 5)`` as ``(cx, cy, zmin, zmax, r)`` (the collision kernels' form)."""
        c = self.cylinders
        return np.ascontiguousarray(
            np.stack([c[:, 0], c[:, 1], c[:, 2] - c[:, 4] / 2, c[:, 2] + c[:, 4] / 2, c[:, 3]], axis=1)
        )

    # ----------------------------------------------------------- records
    def to_record(self) -> dict[str, Any]:
        """One row of the scenes table: flat float lists + counts, seed, params (JSON text)."""
        return {
            "kind": self.kind,
            "num_boxes": int(self.boxes.shape[0]),
            "boxes": self.boxes.reshape(-1).tolist(),
            "num_cylinders": int(self.cylinders.shape[0]),
            "cylinders": self.cylinders.reshape(-1).tolist(),
            "seed": -1 if self.seed is None else int(self.seed),
            "params": json.dumps(self.params, sort_keys=True),
        }

    @classmethod
    def from_record(cls, rec: dict[str, Any]) -> World3D:
        """Inverse of :meth:`to_record`."""
        try:
            nb, nc = int(rec["num_boxes"]), int(rec["num_cylinders"])
            boxes = np.asarray(rec["boxes"] if rec["boxes"] is not None else [], dtype=np.float64)
            cyls = np.asarray(rec["cylinders"] if rec["cylinders"] is not None else [], dtype=np.float64)
        except (KeyError, TypeError, ValueError) as exc:
            raise PFError(f"world3d record: missing or malformed field {exc}") from exc
        if boxes.size != 6 * nb or cyls.size != 5 * nc:
            raise PFError(f"world3d record: {boxes.size} box values for {nb} boxes, {cyls.size} for {nc} cylinders")
        seed = rec.get("seed")
        params = rec.get("params") or "{}"
        return cls(
            boxes.reshape(nb, 6),
            cyls.reshape(nc, 5),
            seed=None if seed is None or seed < 0 else int(seed),
            params=json.loads(params) if isinstance(params, str) else dict(params),
        )

    def to_json(self) -> str:
        """The contract's JSON scene format (round-trips through :func:`load_world_json`)."""
        doc = {
            "boxes": [{"center": b[:3].tolist(), "size": b[3:].tolist()} for b in self.boxes],
            "cylinders": [
                {"center": c[:3].tolist(), "radius": float(c[3]), "height": float(c[4])} for c in self.cylinders
            ],
        }
        return json.dumps(doc, indent=1)

    # ----------------------------------------------------------- ω
    def obstacle_points(self, n: int, seed: int = 0) -> np.ndarray:
        """``(n, 3)`` float32 points drawn uniformly (area-weighted) on the obstacles' surfaces."""
        faces = self._surface_patches()
        if not faces:
            return np.zeros((n, 3), dtype=np.float32)
        areas = np.array([f[0] for f in faces])
        rng = np.random.default_rng(seed)
        which = rng.choice(len(faces), size=n, p=areas / areas.sum())
        u = rng.random((n, 2))
        pts = np.empty((n, 3))
        for k, (_, fn) in enumerate(faces):
            m = which == k
            if m.any():
                pts[m] = fn(u[m])
        return pts.astype(np.float32)

    def _surface_patches(self) -> list[tuple[float, Any]]:
        """``(area, uv -> points)`` for every box face, cylinder side and cap."""
        out: list[tuple[float, Any]] = []
        for b in self.boxes:
            c, s = b[:3], b[3:]
            for ax in range(3):
                u_ax, v_ax = [a for a in range(3) if a != ax]
                for sign in (-1.0, 1.0):

                    def face(uv, c=c, s=s, ax=ax, u_ax=u_ax, v_ax=v_ax, sign=sign):
                        p = np.repeat(c[None], len(uv), axis=0)
                        p[:, ax] += sign * s[ax] / 2
                        p[:, u_ax] += (uv[:, 0] - 0.5) * s[u_ax]
                        p[:, v_ax] += (uv[:, 1] - 0.5) * s[v_ax]
                        return p

                    out.append((float(s[u_ax] * s[v_ax]), face))
        for cx, cy, cz, r, h in self.cylinders:

            def side(uv, cx=cx, cy=cy, cz=cz, r=r, h=h):
                a = 2 * np.pi * uv[:, 0]
                return np.stack([cx + r * np.cos(a), cy + r * np.sin(a), cz + (uv[:, 1] - 0.5) * h], axis=1)

            out.append((float(2 * np.pi * r * h), side))
            for sign in (-1.0, 1.0):

                def cap(uv, cx=cx, cy=cy, cz=cz, r=r, h=h, sign=sign):
                    a, rad = 2 * np.pi * uv[:, 0], r * np.sqrt(uv[:, 1])
                    return np.stack(
                        [cx + rad * np.cos(a), cy + rad * np.sin(a), np.full(len(uv), cz + sign * h / 2)], axis=1
                    )

                out.append((float(np.pi * r * r), cap))
        return out


# ---------------------------------------------------------------- generation
def _footprint(kind: str, o: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal bounding rectangle (min xy, max xy) of a box or cylinder."""
    if kind == "box":
        return o[:2] - o[3:5] / 2, o[:2] + o[3:5] / 2
    return o[:2] - o[3], o[:2] + o[3]


def _overlaps(lo: np.ndarray, hi: np.ndarray, taken: list[tuple[np.ndarray, np.ndarray]], gap: float) -> bool:
    return any(np.all(lo < h + gap) and np.all(l - gap < hi) for l, h in taken)


def _clear_of_base(lo: np.ndarray, hi: np.ndarray, clearance: float) -> bool:
    """The rectangle keeps ``clearance`` away from the base axis (the origin)."""
    nearest = np.clip(0.0, lo, hi)
    return float(np.hypot(*nearest)) >= clearance


def generate_world(
    seed: int,
    poles: tuple[int, int] = (4, 10),
    pole_height: tuple[float, float] = (0.6, 1.5),
    table_height: float = 0.6,
    table_size: float = 0.6,
    objects: tuple[int, int] = (2, 5),
) -> World3D:
    """A structured world: ``poles`` thin poles (0.05 m square) within 0.9 m of the base, a table
    (four legs, square top at about ``table_height``) and a few boxes/cylinders resting on the table
    top or the floor. Deterministic in ``seed``; nothing within ``BASE_CLEARANCE`` of the base."""
    rng = np.random.default_rng(seed)
    boxes: list[np.ndarray] = []
    cyls: list[np.ndarray] = []
    taken: list[tuple[np.ndarray, np.ndarray]] = []  # floor footprints

    # table: centre at 0.55..0.85 m from the base, top 3 cm thick, legs 4 cm square
    top_t, leg = 0.03, 0.04
    h = table_height + rng.uniform(-0.05, 0.05)
    for _ in range(1000):
        ang, dist = rng.uniform(-np.pi, np.pi), rng.uniform(0.55, 0.85)
        tc = np.array([dist * math.cos(ang), dist * math.sin(ang)])
        lo, hi = tc - table_size / 2, tc + table_size / 2
        if _clear_of_base(lo, hi, BASE_CLEARANCE):
            break
    else:  # pragma: no cover - the annulus always has room
        raise PFError("world3d: could not place the table")
    boxes.append(np.array([tc[0], tc[1], h - top_t / 2, table_size, table_size, top_t]))
    for sx in (-1, 1):
        for sy in (-1, 1):
            c = tc + np.array([sx, sy]) * (table_size / 2 - leg / 2)
            boxes.append(np.array([c[0], c[1], (h - top_t) / 2, leg, leg, h - top_t]))
    taken.append((lo, hi))

    # poles: on the floor, centres within POLE_RANGE of the base, apart from the rest
    n_poles = int(rng.integers(poles[0], poles[1] + 1))
    placed = 0
    for _ in range(2000):
        if placed == n_poles:
            break
        r, ang = POLE_RANGE * math.sqrt(rng.uniform(0, 1)), rng.uniform(-np.pi, np.pi)
        c = np.array([r * math.cos(ang), r * math.sin(ang)])
        ph = rng.uniform(*pole_height)
        lo, hi = c - POLE_SIZE / 2, c + POLE_SIZE / 2
        if not _clear_of_base(lo, hi, BASE_CLEARANCE) or _overlaps(lo, hi, taken, 0.05):
            continue
        boxes.append(np.array([c[0], c[1], ph / 2, POLE_SIZE, POLE_SIZE, ph]))
        taken.append((lo, hi))
        placed += 1

    # objects: boxes or cylinders resting on the table top or on the floor
    top_taken: list[tuple[np.ndarray, np.ndarray]] = []
    n_obj = int(rng.integers(objects[0], objects[1] + 1))
    for _ in range(n_obj):
        for _try in range(200):
            on_table = rng.random() < 0.6
            is_box = rng.random() < 0.5
            size = rng.uniform(0.06, 0.2, 3)
            if on_table:
                c = tc + rng.uniform(-1, 1, 2) * (table_size / 2 - size[:2].max() / 2)
                z0 = h
            else:
                r, ang = rng.uniform(BASE_CLEARANCE + 0.1, 1.1), rng.uniform(-np.pi, np.pi)
                c = np.array([r * math.cos(ang), r * math.sin(ang)])
                z0 = 0.0
            if is_box:
                o = np.array([c[0], c[1], z0 + size[2] / 2, size[0], size[1], size[2]])
            else:
                o = np.array([c[0], c[1], z0 + size[2] / 2, size[0] / 2, size[2]])
            lo, hi = _footprint("box" if is_box else "cyl", o)
            pool = top_taken if on_table else taken
            if not _clear_of_base(lo, hi, BASE_CLEARANCE) or _overlaps(lo, hi, pool, 0.02):
                continue
            (boxes if is_box else cyls).append(o)
            pool.append((lo, hi))
            break

    params = {
        "poles": placed,
        "table_center": tc.tolist(),
        "table_height": float(h),
        "table_size": table_size,
        "objects": len(boxes) + len(cyls) - 5 - placed,
        "base_clearance": BASE_CLEARANCE,
    }
    return World3D(np.array(boxes).reshape(-1, 6), np.array(cyls).reshape(-1, 5), seed=seed, params=params)


# ---------------------------------------------------------------- JSON import
def _vector(obj: dict, key: str, where: str, n: int) -> list[float]:
    if key not in obj:
        raise PFError(f"{where}: missing field {key!r}")
    v = obj[key]
    if (
        not isinstance(v, list)
        or len(v) != n
        or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
    ):
        raise PFError(f"{where}.{key} must be a list of {n} numbers, got {v!r}")
    return [float(x) for x in v]


def _number(obj: dict, key: str, where: str) -> float:
    if key not in obj:
        raise PFError(f"{where}: missing field {key!r}")
    v = obj[key]
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        raise PFError(f"{where}.{key} must be a number, got {v!r}")
    return float(v)


def world_from_dict(doc: Any, source: str = "scene") -> World3D:
    """Build a world from the contract's JSON structure (already parsed)."""
    if not isinstance(doc, dict):
        raise PFError(f"{source}: the top level must be an object with 'boxes' and/or 'cylinders'")
    unknown = set(doc) - {"boxes", "cylinders"}
    if unknown:
        raise PFError(f"{source}: unknown field(s) {', '.join(sorted(map(repr, unknown)))}")
    boxes, cyls = [], []
    for key, out in (("boxes", boxes), ("cylinders", cyls)):
        items = doc.get(key, [])
        if not isinstance(items, list):
            raise PFError(f"{source}: {key!r} must be a list")
        for i, item in enumerate(items):
            where = f"{source}: {key}[{i}]"
            if not isinstance(item, dict):
                raise PFError(f"{where} must be an object")
            c = _vector(item, "center", where, 3)
            if key == "boxes":
                s = _vector(item, "size", where, 3)
                if min(s) <= 0:
                    raise PFError(f"{where}.size must be > 0, got {s}")
                out.append(c + s)
            else:
                r, h = _number(item, "radius", where), _number(item, "height", where)
                if r <= 0 or h <= 0:
                    raise PFError(f"{where}: radius and height must be > 0")
                out.append(c + [r, h])
    if not all(np.all(np.isfinite(v)) for v in boxes + cyls):
        raise PFError(f"{source}: obstacle values must be finite")
    return World3D(np.array(boxes).reshape(-1, 6), np.array(cyls).reshape(-1, 5), params={"source": source})


def load_world_json(path: str | Path) -> World3D:
    """Read a ``6d`` scene file (contract JSON format); bad input raises a one-line :class:`PFError`."""
    path = Path(path)
    if not path.is_file():
        raise PFError(f"scene file not found: {path}")
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise PFError(f"cannot read scene file {path}: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise PFError(f"{path.name}: invalid JSON: {exc}") from exc
    return world_from_dict(doc, source=path.name)


def save_world_json(scene: World3D, path: str | Path) -> None:
    """Write the scene in the contract's JSON format, atomically."""
    from pfdata.cliutil import write_text_atomic

    write_text_atomic(path, scene.to_json())
