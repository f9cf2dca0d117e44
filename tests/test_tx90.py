"""The ``6d`` scenario: FK against Klamp't, the sphere model against exact mesh checks (python-fcl),
edges against dense checks, JSON import errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

import pfdata
from pfdata.errors import PFError
from pfdata.kinematics import TX90_FILE, link_meshes, tx90_model
from pfdata.scenes.world3d import World3D, generate_world, load_world_json

EMPTY = World3D(np.zeros((0, 6)), np.zeros((0, 5)))


@pytest.fixture(scope="module")
def empty():
    return pfdata.scenario("6d", scene=EMPTY)


# ------------------------------------------------------------------ kinematics
def test_robot_model_matches_the_file():
    m = tx90_model()
    assert m.num_links == 12
    assert m.dof_links.tolist() == [1, 2, 3, 4, 5, 6]
    assert np.allclose(np.degrees(m.q_min[1:7]), [-179, -147.5, -145, -179, -140, -179])
    assert np.allclose(np.degrees(m.q_max[1:7]), [179, 130, 145, 179, 115, 179])
    assert np.allclose(np.degrees(m.q_fixed[7:]), [0, 2.751, 2.751, -2.751, 2.751])
    assert m.geometry[6] is None and all(g is not None for i, g in enumerate(m.geometry) if i != 6)


_KLAMPT_WORLDS = []  # the robot is only valid while its world lives


def _klampt_robot():
    klampt = pytest.importorskip("klampt")
    world = klampt.WorldModel()
    assert world.loadElement(str(TX90_FILE)) >= 0
    _KLAMPT_WORLDS.append(world)
    return world.robot(0)


def test_fk_matches_klampt_every_link(empty):
    robot = _klampt_robot()
    m = tx90_model()
    assert robot.numLinks() == m.num_links
    rng = np.random.default_rng(0)
    Q = empty.sample_uniform(rng, 50)
    T = empty.link_transforms(Q)
    full = m.full_config(Q)
    for n in range(len(Q)):
        robot.setConfig(full[n].tolist())
        for i in range(m.num_links):
            R, t = robot.link(i).getTransform()
            assert np.abs(np.asarray(t) - T[n, i, :3, 3]).max() < 1e-6
            assert np.abs(np.asarray(R).reshape(3, 3).T - T[n, i, :3, :3]).max() < 1e-6
    # the numpy reference FK agrees with the numba kernel
    assert np.allclose(m.link_transforms(Q), T, atol=1e-9)


def test_meshes_and_self_collision_pairs_match_klampt():
    robot = _klampt_robot()
    m = tx90_model()
    for i, mesh in enumerate(link_meshes()):
        geom = robot.link(i).geometry()
        if mesh is None:
            assert geom.empty()
            continue
        kv = np.asarray(geom.getTriangleMesh().getVertices())
        assert kv.shape == mesh[0].shape and np.abs(kv - mesh[0]).max() < 1e-6  # geomscale applied
    klampt_pairs = [
        (i, j) for i in range(m.num_links) for j in range(i + 1, m.num_links) if robot.selfCollisionEnabled(i, j)
    ]
    assert m.self_collision_pairs() == klampt_pairs


def test_end_effector_is_between_the_fingertips(empty):
    q = np.zeros((1, 6))
    T = empty.link_transforms(q)[0]
    ee = empty.end_effector(q)[0]
    assert np.allclose(ee, 0.5 * (T[9, :3, 3] + T[11, :3, 3]))
    assert ee[2] > 1.7  # arm pointing up at q = 0


# ------------------------------------------------------------------ exact reference (python-fcl)
class ExactChecker:
    """Exact mesh collision with python-fcl: links vs obstacles and floor, and self pairs."""

    def __init__(self, scene: World3D):
        fcl = pytest.importorskip("fcl")
        self.fcl = fcl
        self.model = tx90_model()
        self.links = []
        for i, mesh in enumerate(link_meshes()):
            if mesh is None:
                continue
            bvh = fcl.BVHModel()
            bvh.beginModel(len(mesh[0]), len(mesh[1]))
            bvh.addSubModel(mesh[0], mesh[1])
            bvh.endModel()
            self.links.append((i, fcl.CollisionObject(bvh, fcl.Transform())))
        self.obstacles = []
        for b in scene.boxes:
            self.obstacles.append(fcl.CollisionObject(fcl.Box(*b[3:]), fcl.Transform(b[:3])))
        for c in scene.cylinders:
            self.obstacles.append(fcl.CollisionObject(fcl.Cylinder(c[3], c[4]), fcl.Transform(c[:3])))
        self.floor = fcl.CollisionObject(fcl.Box(20.0, 20.0, 1.0), fcl.Transform(np.array([0.0, 0.0, -0.5])))
        self.pairs = self.model.self_collision_pairs()

    def _hit(self, a, b) -> bool:
        return self.fcl.collide(a, b, self.fcl.CollisionRequest(), self.fcl.CollisionResult()) > 0

    def collides(self, T: np.ndarray) -> str | None:
        """What the exact meshes hit at link transforms ``T`` (L, 4, 4): None when free."""
        objs = {}
        for i, obj in self.links:
            obj.setTransform(self.fcl.Transform(T[i, :3, :3], T[i, :3, 3]))
            objs[i] = obj
            if i != 0 and self._hit(obj, self.floor):
                return f"floor/link{i}"
            for k, o in enumerate(self.obstacles):
                if self._hit(obj, o):
                    return f"obstacle{k}/link{i}"
        for a, b in self.pairs:
            if self._hit(objs[a], objs[b]):
                return f"self/{a}-{b}"
        return None


def test_sphere_model_never_misses_an_exact_collision():
    """10k random configurations over generated scenes: whatever the sphere model calls free is
    free for the exact meshes too (only those need the slow exact check)."""
    rng = np.random.default_rng(1)
    checked = free = 0
    for seed in range(4):
        scene = generate_world(seed)
        sc = pfdata.scenario("6d", scene=scene)
        exact = ExactChecker(scene)
        Q = sc.sample_uniform(rng, 2500)
        ok = sc.is_valid(Q)
        T = sc.link_transforms(Q[ok])
        for n in range(len(T)):
            hit = exact.collides(T[n])
            assert hit is None, f"scene {seed}: sphere model free but exact mesh collides ({hit}) at {Q[ok][n]}"
        checked += len(Q)
        free += int(ok.sum())
    assert checked == 10_000 and 0.2 < free / checked < 0.95  # both outcomes well represented


def test_sphere_model_finds_each_kind_of_collision(empty):
    """Floor, obstacles and self-collision each make configurations invalid, and the exact check
    agrees on those examples (so the exact reference is not vacuous)."""
    exact = ExactChecker(EMPTY)
    # shoulder at +125° with the elbow straight lays the arm forward into the floor
    q_floor = np.array([0.0, np.radians(125), 0.0, 0.0, 0.0, 0.0])
    assert not empty.is_valid_one(q_floor)
    assert exact.collides(empty.link_transforms(q_floor)[0]) is not None
    assert empty.is_valid_one(np.zeros(6))
    assert exact.collides(empty.link_transforms(np.zeros(6))[0]) is None
    # a box around the upright forearm
    box = World3D(np.array([[0.03, 0.05, 1.3, 0.3, 0.3, 0.1]]), np.zeros((0, 5)))
    sc = pfdata.scenario("6d", scene=box)
    assert not sc.is_valid_one(np.zeros(6)) and ExactChecker(box).collides(sc.link_transforms(np.zeros(6))[0])
    cyl = World3D(np.zeros((0, 6)), np.array([[0.03, 0.05, 1.3, 0.15, 0.1]]))
    assert not pfdata.scenario("6d", scene=cyl).is_valid_one(np.zeros(6))
    # self-collision: find configurations that only the self pairs reject (empty world, above floor)
    rng = np.random.default_rng(3)
    Q = empty.sample_uniform(rng, 20000)
    bad = Q[~empty.is_valid(Q)]
    T = empty.link_transforms(bad)
    above = np.array([all(T[n, i, 2, 3] > 0.45 for i in range(2, 12)) for n in range(len(T))])
    kinds = [exact.collides(T[n]) for n in np.flatnonzero(above)[:200]]
    assert any(k is not None and k.startswith("self/") for k in kinds)


def test_joint_limits_and_wrong_sizes(empty):
    q = np.zeros(6)
    q[1] = np.radians(131)  # above qMaxDeg 130 of joint 2
    assert not empty.is_valid_one(q)
    with pytest.raises(PFError):
        empty.is_valid(np.zeros((3, 5)))
    assert empty.dof == 6 and not empty.continuous.any()
    assert empty.point_cloud().shape == (512, 3)


# ------------------------------------------------------------------ edges
def test_edges_agree_with_dense_checks():
    sc = pfdata.scenario("6d", seed=5)
    rng = np.random.default_rng(2)
    Q = sc.sample_uniform(rng, 4000)
    A = Q[sc.is_valid(Q)][:150]
    D = rng.normal(size=A.shape)
    B = np.clip(A + 0.5 * D / np.linalg.norm(D, axis=1, keepdims=True), sc.low, sc.high)
    outcomes, near_miss = [], 0
    for a, b in zip(A, B, strict=True):
        ok = sc.edge_valid(a, b)
        # dense: 4x finer than the edge resolution (no point moves more than 2.5 mm)
        n = 4 * sc.edge_steps(a, b) + 1
        dense = sc.is_valid(a + np.linspace(0, 1, n)[:, None] * (b - a))
        if ok:
            assert dense.all(), "edge_valid accepted an edge with an invalid configuration on it"
        elif dense.all():
            near_miss += 1  # rejected on a grazing contact that falls between dense samples
        assert sc.edge_valid_xy(*a, *b) == ok
        outcomes.append(ok)
    assert 0 < sum(outcomes) < len(outcomes)
    assert near_miss <= 0.05 * (len(outcomes) - sum(outcomes))
    assert sc.edge_valid(A[0], A[0])


def test_edge_checks_endpoints():
    sc = pfdata.scenario("6d", scene=EMPTY)
    q_floor = np.array([0.0, np.radians(125), 0.0, 0.0, 0.0, 0.0])
    assert not sc.edge_valid(np.zeros(6), q_floor)
    assert not sc.edge_valid(q_floor, np.zeros(6))


def test_edge_cannot_jump_a_pole():
    """A pole in the gripper's path of a fast base rotation: the edge is rejected even though
    both ends are free."""
    q0 = np.array([-0.6, np.radians(90), np.radians(30), 0.0, 0.0, 0.0])  # arm stretched out forward
    q1 = q0.copy()
    q1[0] = 0.6
    sc0 = pfdata.scenario("6d", scene=EMPTY)
    assert sc0.edge_valid(q0, q1)
    tip = sc0.end_effector(q0[None] * [[0, 1, 1, 1, 1, 1]])[0]  # gripper position at joint 1 = 0
    h = tip[2] + 0.1  # a 5 cm pole from the floor to just above the gripper
    pole = World3D(np.array([[tip[0], tip[1], h / 2, 0.05, 0.05, h]]), np.zeros((0, 5)))
    sc = pfdata.scenario("6d", scene=pole)
    assert sc.is_valid_one(q0) and sc.is_valid_one(q1)
    assert not sc.edge_valid(q0, q1)


# ------------------------------------------------------------------ JSON import
def _write(tmp_path, doc) -> str:
    p = tmp_path / "scene.json"
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    return str(p)


def test_json_round_trip(tmp_path):
    w = generate_world(7)
    back = load_world_json(_write(tmp_path, w.to_json()))
    assert np.allclose(back.boxes, w.boxes) and np.allclose(back.cylinders, w.cylinders)
    only_boxes = load_world_json(_write(tmp_path, {"boxes": [{"center": [1, 0, 0.5], "size": [0.1, 0.1, 1]}]}))
    assert only_boxes.boxes.shape == (1, 6) and only_boxes.cylinders.shape == (0, 5)
    sc = pfdata.scenario(
        "6d", scene=_write(tmp_path, {"cylinders": [{"center": [1, 0, 0.5], "radius": 0.1, "height": 1}]})
    )
    assert sc.scene.cylinders.shape == (1, 5) and sc.is_valid_one(np.zeros(6))


@pytest.mark.parametrize(
    ("doc", "needle"),
    [
        ("{not json", "invalid JSON"),
        ([1, 2], "top level"),
        ({"boxes": {"center": [0, 0, 0]}}, "'boxes' must be a list"),
        ({"boxes": [{"size": [1, 1, 1]}]}, "'center'"),
        ({"boxes": [{"center": [0, 0], "size": [1, 1, 1]}]}, "boxes[0].center"),
        ({"boxes": [{"center": [0, 0, "a"], "size": [1, 1, 1]}]}, "boxes[0].center"),
        ({"boxes": [{"center": [0, 0, 0], "size": [1, 0, 1]}]}, "boxes[0].size"),
        ({"cylinders": [{"center": [0, 0, 0], "height": 1}]}, "'radius'"),
        ({"cylinders": [{"center": [0, 0, 0], "radius": "x", "height": 1}]}, "cylinders[0].radius"),
        ({"cylinders": [{"center": [0, 0, 0], "radius": 1, "height": -1}]}, "cylinders[0]"),
        ({"spheres": []}, "unknown field"),
    ],
)
def test_json_errors(tmp_path, doc, needle):
    with pytest.raises(PFError) as err:
        load_world_json(_write(tmp_path, doc))
    msg = str(err.value)
    assert needle in msg and "\n" not in msg


def test_json_missing_and_unreadable(tmp_path):
    with pytest.raises(PFError, match="not found"):
        load_world_json(tmp_path / "nope.json")
    p = tmp_path / "bin.json"
    p.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(PFError):
        load_world_json(p)
