"""RRT* and Informed RRT* run on OMPL 2.0.1 with our samples, counters and an exact node budget.

How samples reach OMPL (measured, see ``docs/ompl.md``): Python sampler overrides are never
called by 2.0.1, so the goal is a Python ``ob.GoalSampleableRegion`` and the planner's goal bias
is 1.0 — every sample of every iteration comes from :meth:`_Goal.sampleGoal`, which hands over
the next configuration of a :class:`~pfbench.samplers.ProposalStream` (the real goal with
OMPL's usual probability 0.05). ``distanceGoal`` is exact and the threshold tiny, so only the
goal configuration itself satisfies the goal.

Counting: the termination condition is called once per iteration, before its sample; it marks
the iteration, and the first ``checkMotion`` after the mark is that iteration's extension (a
free sample whose edge collides is an invalid connection, a valid edge adds exactly one node).
It stops at exactly ``budget`` nodes. Informed RRT* runs OMPL's ``InformedRRTstar`` with
``setInformedSampling(False)`` (2.0.1 would hang enumerating goal samples) and tree pruning
off (so that the node budget counts tree nodes); the informed subset is the stream's, over all
dimensions.
"""

from __future__ import annotations

import math

import numpy as np

from pfbench.recorder import RunRecorder
from pfbench.samplers import ProposalStream
from pfdata.ompl_bridge import OmplSpace, quiet_ompl


class _Iteration:
    """Per-iteration state shared by the termination condition and the motion validator."""

    def __init__(self) -> None:
        self.fresh = False  # the next checkMotion is the iteration's extension
        self.new: tuple | None = None  # the node the iteration added
        self.index: dict[tuple, int] | None = None  # node configuration -> index (trace only)


def _motion_validator_class(rec: RunRecorder, it: _Iteration, stream: ProposalStream, goal: tuple):
    from ompl import base as ob

    class CountingMotionValidator(ob.MotionValidator):
        def __init__(self, osp: OmplSpace) -> None:
            super().__init__(osp.si)
            self._read = osp.read
            self._edge = osp.scenario.edge_valid_xy

        def checkMotion(self, s1, s2, *rest):  # noqa: N802 - OMPL name
            a = self._read(s1)
            b = self._read(s2)
            ok = bool(self._edge(*a, *b))
            if it.fresh:
                it.fresh = False
                if ok:
                    parent = -1
                    if it.index is not None:
                        parent = it.index.get(a, -1)
                        it.index.setdefault(b, rec.nodes)
                    rec.extend(b, parent)
                    it.new = b
                    if b == goal:
                        stream.goal_active = False
                else:
                    it.new = None
                    rec.invalid_connection()
            elif ok and it.index is not None and b == it.new:
                # choose-parent (delayed collision checking: the first valid one is the parent)
                rec.trace.set_parent(rec.nodes - 1, it.index.get(a, -1))
            return ok

    return CountingMotionValidator


def _goal_class(osp: OmplSpace, stream: ProposalStream, goal: np.ndarray):
    from ompl import base as ob

    sc = osp.scenario
    write = osp.write
    read = osp.read

    class StreamGoal(ob.GoalSampleableRegion):
        """The goal configuration, whose ``sampleGoal`` is the planner's sampler."""

        def __init__(self, si) -> None:
            super().__init__(si)
            self.setThreshold(1e-9)

        def distanceGoal(self, s):  # noqa: N802 - OMPL name
            return float(sc.distance(np.array(read(s)), goal))

        def sampleGoal(self, s):  # noqa: N802 - OMPL name
            write(s, stream.next())

        def maxSampleCount(self):  # noqa: N802 - OMPL name
            return 1 << 30

        def couldSample(self):  # noqa: N802 - OMPL name
            return True

    return StreamGoal


def _best_path(osp: OmplSpace, planner, pd_cls) -> np.ndarray:
    """The current best start-goal path of an RRT* tree (from its planner data; trace only)."""
    pd = pd_cls(osp.si)
    planner.getPlannerData(pd)
    sc = osp.scenario
    best, best_cost = np.zeros((0, osp.dof)), math.inf
    for g in range(pd.numGoalVertices()):
        v = pd.getGoalIndex(g)
        chain = [v]
        while True:
            inc = pd.getIncomingEdges(chain[-1])
            if not inc:
                break
            chain.append(inc[0])
        P = np.array([osp.read(pd.getVertex(i).getState()) for i in reversed(chain)], dtype=np.float64)
        c = float(np.sum(sc.distance(P[:-1], P[1:]))) if len(P) > 1 else 0.0
        if c < best_cost:
            best, best_cost = P, c
    return best


def solve_rrtstar(
    scenario,
    start: np.ndarray,
    goal: np.ndarray,
    stream: ProposalStream,
    rec: RunRecorder,
    budget: int,
    range_: float,
    informed: bool = False,
    time_limit: float = math.inf,
) -> tuple[np.ndarray, int]:
    """Run OMPL's RRT* (or Informed RRT*) until ``budget`` nodes; returns (path, OMPL vertex count)."""
    from ompl import base as ob
    from ompl import geometric as og

    quiet_ompl()
    it = _Iteration()
    goal_t = tuple(float(v) for v in goal)
    if rec.trace is not None:
        it.index = {tuple(float(v) for v in start): 0}
    osp = OmplSpace(scenario, motion_validator=_motion_validator_class(rec, it, stream, goal_t))
    s0 = osp.alloc(start)
    pdef = ob.ProblemDefinition(osp.si)
    pdef.addStartState(s0)
    g = _goal_class(osp, stream, np.asarray(goal, dtype=np.float64))(osp.si)
    pdef.setGoal(g)
    obj = ob.PathLengthOptimizationObjective(osp.si)
    pdef.setOptimizationObjective(obj)
    if informed:
        planner = og.InformedRRTstar(osp.si)
        planner.setInformedSampling(False)
        planner.setTreePruning(False)
    else:
        planner = og.RRTstar(osp.si)
    planner.setRange(float(range_))
    planner.setGoalBias(1.0)
    planner.setProblemDefinition(pdef)
    planner.setup()
    rec.root(start)
    path_fn = (lambda: _best_path(osp, planner, ob.PlannerData)) if rec.trace is not None else None

    def term() -> bool:
        if rec.pending:  # the last iteration made no motion check (e.g. the sample equals its nearest node)
            rec.no_node()
        it.fresh = False
        c = planner.bestCost().value()
        if c < rec.best_cost:
            rec.improve(c, path_fn)
            stream.set_cost(c)
        if rec.nodes >= budget or rec.now() >= time_limit:
            return True
        it.fresh = True
        return False

    planner.solve(ob.PlannerTerminationCondition(term))
    pd = ob.PlannerData(osp.si)
    planner.getPlannerData(pd)
    n_vertices = pd.numVertices()
    path = np.zeros((0, scenario.dof))
    if pdef.hasExactSolution():
        path = osp.path_to_array(pdef.getSolutionPath())
    return path, n_vertices
