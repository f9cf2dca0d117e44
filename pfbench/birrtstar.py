"""Bidirectional RRT* — OMPL has none, so it is written here as a Python ``ob.Planner``.

Algorithm: Optimal B-RRT* (M. Jordan and A. Perez, "Optimal Bidirectional Rapidly-Exploring
Random Trees", MIT-CSAIL-TR-2013-021; cf. Akgun & Stilman 2011, B-RRT*). Two trees, rooted at
the start and at the goal, take turns. Each iteration draws one free configuration, extends the
current tree towards it (steering by ``range``; a colliding edge is an invalid connection),
picks the lowest-cost parent among the k nearest nodes (OMPL's ``k = ⌈1.1·(e + e/d)·log(n+1)⌉``,
within ``range``, delayed collision checking), rewires those neighbours through the new node,
then tries to *connect*: the k nearest nodes of the other tree within ``range``, best total cost
first, the first collision-free edge becomes a start-goal connection. The best solution over all
connections is re-evaluated every iteration (rewiring lowers costs in both trees). Each iteration
adds at most one node, so a node budget is met exactly.

Neighbour queries are brute-force numpy over the tree's preallocated arrays; edges are checked
with the scenario's compiled ``edge_valid_xy``.
"""

from __future__ import annotations

import math

import numpy as np

from pfbench.recorder import RunRecorder
from pfbench.samplers import ProposalStream, _base_distance


class _Tree:
    """Nodes, costs-to-root, parents and children of one tree (local indices)."""

    def __init__(self, capacity: int, dof: int, root: np.ndarray, root_global: int) -> None:
        self.X = np.empty((capacity, dof))
        self.cost = np.empty(capacity)
        self.parent = np.empty(capacity, dtype=np.int64)
        self.glob = np.empty(capacity, dtype=np.int64)
        self.children: list[list[int]] = []
        self.n = 0
        self.add(root, -1, 0.0, root_global)

    def add(self, q: np.ndarray, parent: int, cost: float, glob: int) -> int:
        i = self.n
        self.X[i] = q
        self.cost[i] = cost
        self.parent[i] = parent
        self.glob[i] = glob
        self.children.append([])
        if parent >= 0:
            self.children[parent].append(i)
        self.n += 1
        return i

    def reparent(self, i: int, parent: int, cost: float) -> None:
        self.children[self.parent[i]].remove(i)
        self.parent[i] = parent
        self.children[parent].append(i)
        delta = cost - self.cost[i]
        stack = [i]
        while stack:
            j = stack.pop()
            self.cost[j] += delta
            stack.extend(self.children[j])

    def chain(self, i: int) -> list[int]:
        """Local indices from node ``i`` to the root."""
        out = [i]
        while self.parent[out[-1]] >= 0:
            out.append(int(self.parent[out[-1]]))
        return out


class BiRRTstarCore:
    """The B-RRT* loop over a :class:`~pfbench.samplers.ProposalStream` and a recorder."""

    def __init__(self, scenario, stream: ProposalStream, rec: RunRecorder, budget: int, range_: float) -> None:
        self.sc = scenario
        self.stream = stream
        self.rec = rec
        self.budget = int(budget)
        self.range = float(range_)
        d = scenario.dof
        self.k_rrt = 1.1 * (math.e + math.e / d)
        euclid = (not np.any(scenario.continuous)) and type(scenario).distance is _base_distance()
        if euclid:

            def dist(X, q):
                D = X - q
                return np.sqrt(np.einsum("ij,ij->i", D, D))

        else:

            def dist(X, q):
                return scenario.distance(X, q)

        self.dist = dist
        self.euclid = euclid
        self.edge = scenario.edge_valid_xy
        self.conn_s: list[int] = []  # start-tree index of each connection
        self.conn_g: list[int] = []  # goal-tree index
        self.conn_d: list[float] = []
        self.best_pair: tuple[int, int] | None = None

    def _steer(self, a: np.ndarray, b: np.ndarray, d: float) -> np.ndarray:
        if d <= self.range:
            return np.array(b, dtype=np.float64)
        t = self.range / d
        if self.euclid:
            return a + (b - a) * t
        return self.sc.interpolate(a, b, t)

    def _near(self, dists: np.ndarray, n: int) -> np.ndarray:
        """Indices of the k nearest (k from the tree size) within range, nearest first."""
        k = min(n, int(math.ceil(self.k_rrt * math.log(n + 1))))
        if k < n:
            idx = np.argpartition(dists, k - 1)[:k]
        else:
            idx = np.arange(n)
        idx = idx[dists[idx] <= self.range]
        return idx[np.argsort(dists[idx], kind="stable")]

    def _path(self, trees: tuple[_Tree, _Tree], s: int, g: int) -> np.ndarray:
        S, G = trees
        a = S.X[S.chain(s)[::-1]]
        b = G.X[G.chain(g)]
        return np.concatenate([a, b])

    def run(self, start: np.ndarray, goal: np.ndarray, terminated) -> np.ndarray:
        """Plan until ``budget`` nodes or ``terminated()``; returns the best path (or empty)."""
        rec, stream, edge = self.rec, self.stream, self.edge
        cap = self.budget + 2
        rec.root(start, tree=0)
        rec.root(goal, tree=1)
        trees = (_Tree(cap, self.sc.dof, start, 0), _Tree(cap, self.sc.dof, goal, 1))
        cur = 0
        while rec.nodes < self.budget and not terminated():
            A, B = trees[cur], trees[1 - cur]
            q = stream.next()
            dA = self.dist(A.X[: A.n], q)
            i_near = int(np.argmin(dA))
            d = float(dA[i_near])
            if d == 0.0:
                rec.no_node()
                cur = 1 - cur
                continue
            x_near = A.X[i_near]
            q_new = self._steer(x_near, q, d)
            if not edge(*x_near, *q_new):
                rec.invalid_connection()
                cur = 1 - cur
                continue
            dn = self.dist(A.X[: A.n], q_new)
            near = self._near(dn, A.n)
            # choose parent: lowest cost-to-come first, first collision-free edge wins
            cand = np.union1d(near, [i_near])
            costs = A.cost[cand] + dn[cand]
            checked: dict[int, bool] = {i_near: True}
            parent = i_near
            for j in np.argsort(costs, kind="stable"):
                i = int(cand[j])
                ok = checked[i] if i in checked else bool(edge(*A.X[i], *q_new))
                checked[i] = ok
                if ok:
                    parent = i
                    break
            c_new = float(A.cost[parent] + dn[parent])
            new = A.add(q_new, parent, c_new, rec.nodes)
            rec.extend(q_new, int(A.glob[parent]), tree=cur)
            # rewire the neighbours through the new node
            for i in near:
                i = int(i)
                if i == parent:
                    continue
                c = c_new + float(dn[i])
                if c < A.cost[i]:
                    ok = checked[i] if i in checked else bool(edge(*q_new, *A.X[i]))
                    if ok:
                        A.reparent(i, new, c)
            # connect to the other tree
            dB = self.dist(B.X[: B.n], q_new)
            nearB = self._near(dB, B.n)
            if len(nearB):
                tot = c_new + dB[nearB] + B.cost[nearB]
                for j in np.argsort(tot, kind="stable"):
                    if not tot[j] < rec.best_cost:
                        break
                    i = int(nearB[j])
                    if edge(*q_new, *B.X[i]):
                        s, g = (new, i) if cur == 0 else (i, new)
                        self.conn_s.append(s)
                        self.conn_g.append(g)
                        self.conn_d.append(float(dB[i]))
                        break
            self._update_best(trees)
            cur = 1 - cur
        return self._path(trees, *self.best_pair) if self.best_pair is not None else np.zeros((0, self.sc.dof))

    def _update_best(self, trees: tuple[_Tree, _Tree]) -> None:
        if not self.conn_s:
            return
        S, G = trees
        cs = np.asarray(self.conn_s)
        cg = np.asarray(self.conn_g)
        tot = S.cost[cs] + np.asarray(self.conn_d) + G.cost[cg]
        j = int(np.argmin(tot))
        c = float(tot[j])
        if c < self.rec.best_cost:
            pair = (int(cs[j]), int(cg[j]))
            self.best_pair = pair
            self.rec.improve(c, lambda: self._path(trees, *pair))
            self.stream.set_cost(c)


def _planner_class():
    from ompl import base as ob
    from ompl import geometric as og

    class BiRRTstar(ob.Planner):
        """Optimal B-RRT* as an OMPL planner (``solve(ptc)``); configured by :func:`solve_birrtstar`."""

        def __init__(self, si, core: BiRRTstarCore, osp, start: np.ndarray, goal: np.ndarray) -> None:
            super().__init__(si, "BiRRTstar")
            self.core, self.osp, self.start, self.goal = core, osp, start, goal
            self.path_array = np.zeros((0, len(start)))
            self._keep: list = []

        def solve(self, ptc):
            P = self.core.run(self.start, self.goal, ptc.eval)
            self.path_array = P
            if not len(P):
                return ob.PlannerStatus(ob.PlannerStatus.TIMEOUT)
            path = og.PathGeometric(self.getSpaceInformation())
            for q in P:
                path.append(self.osp.alloc(q))
            self._keep.append(path)
            self.getProblemDefinition().addSolutionPath(path)
            return ob.PlannerStatus(ob.PlannerStatus.EXACT_SOLUTION)

    return BiRRTstar


def solve_birrtstar(
    scenario,
    start: np.ndarray,
    goal: np.ndarray,
    stream: ProposalStream,
    rec: RunRecorder,
    budget: int,
    range_: float,
    time_limit: float = math.inf,
) -> tuple[np.ndarray, int]:
    """Run B-RRT* as an OMPL planner until ``budget`` nodes; returns (path, node count)."""
    from ompl import base as ob

    from pfdata.ompl_bridge import OmplSpace, quiet_ompl

    quiet_ompl()
    osp = OmplSpace(scenario)
    pdef = ob.ProblemDefinition(osp.si)
    pdef.setStartAndGoalStates(osp.alloc(start), osp.alloc(goal))
    pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(osp.si))
    core = BiRRTstarCore(scenario, stream, rec, budget, range_)
    planner = _planner_class()(osp.si, core, osp, start, goal)
    planner.setProblemDefinition(pdef)
    planner.setup()
    planner.solve(ob.PlannerTerminationCondition(lambda: rec.now() >= time_limit))
    path = osp.path_to_array(pdef.getSolutionPath()) if pdef.hasExactSolution() else np.zeros((0, scenario.dof))
    return path, rec.nodes
