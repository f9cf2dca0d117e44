"""``6d``: the Stäubli TX90L arm with a PR2 gripper, base at the origin on the floor z = 0.

q = the six arm joint angles (rad), limits from ``tx90pr2.rob``; the gripper fingers are fixed at
the file's ``qDeg``. Collision uses the conservative sphere model shipped in
``pfdata/robots/spheres.npz`` (see :mod:`pfdata.robots.fit_spheres`): every link against the
scene's boxes/cylinders and the floor (the base link excepted), and the link pairs that the robot
file does not exclude (``noselfcollision``, parent/child) against each other.

Edges are checked at configurations where no point of the robot moves more than ``resolution``
metres (default 1 cm, well under the 5 cm poles), bounding the motion by Σ_j |Δq_j| · r_j with
``r_j`` the largest distance of any sphere point from joint j; in between, stretches that the
spheres' clearance proves free are skipped (conservative advancement), so an edge costs a few
configuration checks away from obstacles and one per ``resolution`` close to them.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from pfdata.kinematics import ROBOT_DIR, RobotModel, axis_angle_matrices, link_meshes, tx90_model
from pfdata.scenarios import kernels3d as k
from pfdata.scenarios.base import Scenario
from pfdata.scenes.world3d import World3D

SPHERES_FILE = ROBOT_DIR / "spheres.npz"
#: Default edge resolution (metres of workspace motion between two checked configurations).
DEFAULT_RESOLUTION = 0.01
#: Links exempt from the floor check (the base stands on the floor).
FLOOR_EXEMPT = (0,)


class RobotKernelData:
    """The robot's arrays in the layout of :mod:`pfdata.scenarios.kernels3d` (scene independent)."""

    def __init__(self, model: RobotModel, spheres: np.ndarray, sphere_link: np.ndarray) -> None:
        L = model.num_links
        self.model = model
        dof_links = model.dof_links
        self.dof = np.full(L, -1, dtype=np.int64)
        self.dof[dof_links] = np.arange(dof_links.size)
        tpar = model.t_parent.copy()
        for i in range(L):  # fold fixed joints (gripper fingers) into the parent transform
            if self.dof[i] < 0 and model.q_fixed[i] != 0.0:
                rot = np.eye(4)
                rot[:3, :3] = axis_angle_matrices(model.axes[i], np.array([model.q_fixed[i]]))[0]
                tpar[i] = tpar[i] @ rot
        self.tpar = np.ascontiguousarray(tpar[:, :3, :])
        self.parents = np.ascontiguousarray(model.parents, dtype=np.int64)
        self.axis = np.ascontiguousarray(model.axes, dtype=np.float64)
        order = np.argsort(sphere_link, kind="stable")
        self.sph = np.ascontiguousarray(spheres[order], dtype=np.float64)
        link = sphere_link[order]
        self.start = np.searchsorted(link, np.arange(L + 1)).astype(np.int64)
        self.bound = np.zeros((L, 4))
        for i in range(L):
            s = self.sph[self.start[i] : self.start[i + 1]]
            if len(s):
                c = 0.5 * (s[:, :3] - s[:, 3:]).min(0) + 0.5 * (s[:, :3] + s[:, 3:]).max(0)
                self.bound[i, :3] = c
                self.bound[i, 3] = (np.linalg.norm(s[:, :3] - c, axis=1) + s[:, 3]).max()
        self.floor = np.ones(L, dtype=np.bool_)
        self.floor[list(FLOOR_EXEMPT)] = False
        self.pairs = np.array(model.self_collision_pairs(), dtype=np.int64).reshape(-1, 2)
        self.lo = np.ascontiguousarray(model.q_min[dof_links])
        self.hi = np.ascontiguousarray(model.q_max[dof_links])
        self.reach = self._reach()

    def _reach(self) -> np.ndarray:
        """``(dof, L)``: ``reach[j, i]`` bounds the distance of any sphere point of link i from joint
        j's axis (0 if joint j does not move link i): the translations down the chain from joint j
        to link i plus link i's farthest sphere point."""
        L = self.model.num_links
        far = np.zeros(L)
        for i in range(L):
            s = self.sph[self.start[i] : self.start[i + 1]]
            far[i] = (np.linalg.norm(s[:, :3], axis=1) + s[:, 3]).max() if len(s) else 0.0
        trans = np.linalg.norm(self.tpar[:, :, 3], axis=1)
        reach = np.zeros((self.lo.size, L))
        for link in np.flatnonzero(self.dof >= 0):
            for i in range(L):  # every descendant i of `link` (itself included)
                chain, p = 0.0, i
                while p >= 0 and p != link:
                    chain += trans[p]
                    p = self.parents[p]
                if p == link:
                    reach[self.dof[link], i] = chain + far[i]
        return np.ascontiguousarray(reach)


@lru_cache(maxsize=1)
def robot_kernel_data() -> RobotKernelData:
    """The packaged TX90 model with its shipped spheres (cached)."""
    with np.load(SPHERES_FILE) as z:
        return RobotKernelData(tx90_model(), z["spheres"], z["link"])


class TX90(Scenario):
    """TX90L + PR2 gripper among boxes and cylinders (sphere-model collision, numba kernels)."""

    name = "6d"
    workspace_dim = 3

    def __init__(self, scene: World3D, resolution: float | None = None) -> None:
        self.robot = robot_kernel_data()
        self._boxes = scene.box_bounds()
        self._cyls = scene.cylinder_bounds()
        super().__init__(scene, self.robot.lo, self.robot.hi, resolution=resolution)
        r = self.robot
        self._kin = (r.parents, r.tpar, r.dof, r.axis)
        self._geo = (r.lo, r.hi, *self._kin, r.sph, r.start, r.bound, r.floor, r.pairs, self._boxes, self._cyls)

    def default_resolution(self) -> float:
        return DEFAULT_RESOLUTION

    def _valid_batch(self, Q: np.ndarray) -> np.ndarray:
        return k.configs_valid(Q, *self._geo)

    def _edge(self, a: np.ndarray, b: np.ndarray, resolution: float) -> bool:
        return k.edge_free(a, b, resolution, self.robot.reach, *self._geo)

    def edge_valid_xy(self, *c: float) -> bool:  # noqa: D102
        return k.edge_free(np.array(c[:6]), np.array(c[6:]), self.resolution, self.robot.reach, *self._geo)

    def edge_steps(self, a: np.ndarray, b: np.ndarray, resolution: float | None = None) -> int:
        """Segments of a → b so that no robot point moves more than ``resolution`` per segment
        (``edge_valid`` uses at most this many, fewer when swept-volume culling rules links out)."""
        res = self.resolution if resolution is None else float(resolution)
        return int(k.edge_steps(np.asarray(a, float), np.asarray(b, float), self.robot.reach, res))

    def sweeps(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``(L,)`` bound on how far (metres) any point of each link moves along a → b."""
        return k.link_sweeps(np.asarray(a, float), np.asarray(b, float), self.robot.reach)

    # ------------------------------------------------------------ visualisation
    @property
    def num_links(self) -> int:
        return self.robot.model.num_links

    def link_transforms(self, Q: np.ndarray) -> np.ndarray:
        """``(N, L, 4, 4)`` world transforms of the 12 links (arm 0..6, gripper 7..11)."""
        Q = np.ascontiguousarray(np.atleast_2d(Q), dtype=np.float64)
        T34 = k.transforms_batch(Q, *self._kin)
        out = np.zeros(T34.shape[:2] + (4, 4))
        out[..., :3, :] = T34
        out[..., 3, 3] = 1.0
        return out

    def end_effector(self, Q: np.ndarray) -> np.ndarray:
        """``(N, 3)`` tool point: midway between the two finger-tip frames (links 9 and 11)."""
        T = k.transforms_batch(np.ascontiguousarray(np.atleast_2d(Q), dtype=np.float64), *self._kin)
        return 0.5 * (T[:, 9, :, 3] + T[:, 11, :, 3])

    def link_meshes(self) -> list[tuple[np.ndarray, np.ndarray] | None]:
        """Per link: ``(vertices in the link frame, faces)`` or ``None`` (link 6 has no mesh)."""
        return link_meshes(self.robot.model)

    def link_spheres(self) -> list[np.ndarray]:
        """Per link: ``(S_i, 4)`` collision spheres (x, y, z, r) in the link frame."""
        r = self.robot
        return [r.sph[r.start[i] : r.start[i + 1]] for i in range(self.num_links)]

    def describe(self) -> dict:
        d = super().describe()
        d["robot"] = "tx90pr2"
        d["collision_model"] = f"spheres ({len(self.robot.sph)})"
        return d
