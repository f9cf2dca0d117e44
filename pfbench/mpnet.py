"""The ``mpnet`` planner: MPNet's neural planner with the hybrid fall-back to RRT*.

Algorithm (Qureshi et al., "Motion Planning Networks", ICRA 2019, Alg. 1-3, and its hybrid
with a classical planner), on a trained ``arch = "mpnet"`` model (:mod:`pfmodels.mpnet`):

1. **Bidirectional neural planning**: two paths grow from the start and from the goal; in turn,
   the network predicts the next configuration of one path's end towards the other path's end
   (dropout on), the prediction is appended (lazily, without a collision check, as in MPNet)
   and the planner tries to steer it to the other end with one edge check; it stops when they
   join or after ``max_steps`` predictions.
2. **Lazy states contraction**: every state that a collision-free direct edge can skip is
   removed (greedy, farthest first).
3. **Re-planning**: while the path is infeasible (at most ``replan_tries`` passes), colliding
   states are dropped, and every pair of consecutive remaining ("beacon") states that cannot be
   joined directly is re-planned by bidirectional neural planning (``replan_steps``
   predictions); then contraction again. Dropout makes each pass different.
4. **Fall-back** (the hybrid MPNet), when neural planning failed: if a start-goal chain exists,
   pfbench's RRT* (:func:`pfbench.ompl_rrt.solve_rrtstar`, uniform sampling, the same stream and
   counters as ``rrtstar``) re-plans each infeasible segment between beacons, each with an equal
   share of half the remaining node budget; if there is no chain, or a segment fails, RRT* plans
   from the start to the goal with all the remaining budget. Its solutions are RRT*'s (it runs
   until its budget, improving the path).

Counting, in the same columns as every planner (one :class:`~pfbench.recorder.RunRecorder`):
every network prediction is a drawn configuration (``samples``): in collision → an *invalid
obstacle*; free but its edge from the path end it extends collides → an *invalid connection*;
otherwise it *extends* a tree (a node; tree 0 grows from the start side, 1 from the goal side).
This bookkeeping costs one state and one edge check per prediction and does not change MPNet's
lazy decisions. Start and goal are roots; so is each fall-back RRT* run's root (a new tree), so
``samples == nodes - roots + invalid_obstacles + invalid_connections + other_samples`` with
``roots = meta["roots"]``. The fall-back's draws are counted exactly as ``rrtstar``'s. The run
stops at ``budget`` nodes at the latest (neural planning stops early when it succeeds, so MPNet
runs usually end far below the budget). ``first_solution_*`` is the first feasible start-goal
path (neural, stitched segments, or the fall-back's first solution); ``final_cost`` is the
returned path's length. ``sampling_time_s`` = time in the network (encoding included) + the
fall-back's sampling time. ``meta`` has ``neural_success``, ``replans``, ``fallback``
(``none`` | ``segments`` | ``rrtstar``), ``network_proposals``, ``fallback_samples``, ``roots``.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from pfbench.planners import DEFAULT_RANGE, GOAL_BIAS, PlanResult, register_planner, versions
from pfbench.recorder import RunRecorder
from pfbench.samplers import ProposalStream, UniformSampler
from pfbench.trace import INVALID_OBSTACLE
from pfdata.errors import PFError
from pfdata.ompl_bridge import path_length

#: Network predictions of the first bidirectional neural plan.
MAX_STEPS = 200
#: Network predictions per re-planned segment, and re-planning passes.
REPLAN_STEPS = 50
REPLAN_TRIES = 10
#: Cap on all network predictions of one run (then the fall-back takes over).
MAX_PROPOSALS = 2000


class _Recorder(RunRecorder):
    """A recorder whose solution improvements can be muted: a fall-back RRT* run on one segment
    reports the segment's cost, not a start-goal path's."""

    mute = False

    def improve(self, cost: float, path_fn=None) -> bool:
        if self.mute:
            return False
        return super().improve(cost, path_fn)


def _model(model: Any, scenario: Any) -> Any:
    if model is None:
        raise PFError(f"planner mpnet needs an mpnet model (--model DIR | repo id | pretrained:{scenario.name})")
    if isinstance(model, str):
        import pfmodels

        model = pfmodels.load(model)
    arch = str(getattr(model, "config", {}).get("arch", "?"))
    if arch != "mpnet" or not hasattr(model, "planner_net"):
        raise PFError(f"planner mpnet needs an mpnet model, got a {arch} model")
    model.check_scenario(scenario)
    return model


class MPNetPlanner:
    """One MPNet run (see the module docstring); :meth:`solve` returns the path."""

    def __init__(
        self,
        scenario: Any,
        net: Any,
        rec: _Recorder,
        budget: int,
        seed: int,
        range_: float,
        time_limit: float = math.inf,
        max_proposals: int = MAX_PROPOSALS,
    ) -> None:
        self.sc = scenario
        self.net = net
        self.rec = rec
        self.budget = int(budget)
        self.range = float(range_)
        self.time_limit = float(time_limit)
        self.max_proposals = int(max_proposals)
        self.rng = np.random.default_rng([int(seed), 1])
        self.node_of: dict[tuple, int] = {}
        self.streams: list[ProposalStream] = []
        self.fallback_samples = 0

    # -------------------------------------------------------------- neural
    def exhausted(self) -> bool:
        rec = self.rec
        return rec.nodes >= self.budget or self.net.calls >= self.max_proposals or rec.now() >= self.time_limit

    def _count(self, x: np.ndarray, pred: np.ndarray, side: int) -> None:
        rec = self.rec
        if not self.sc.is_valid_one(x):
            rec.samples += 1
            rec.invalid_obstacles += 1
            if rec.trace is not None:
                rec.trace.add_draws(x[None], np.array([INVALID_OBSTACLE], np.int8), rec.nodes, rec.now())
            return
        rec.drawn(x[None], 0, np.array([-1], np.int8) if rec.trace is not None else None)
        if self.sc.edge_valid(pred, x):
            parent = self.node_of.get(tuple(pred), -1)
            self.node_of.setdefault(tuple(x), rec.nodes)
            rec.extend(x, parent, side)
        else:
            rec.invalid_connection()

    def neural_plan(self, a: np.ndarray, b: np.ndarray, steps: int) -> list[np.ndarray] | None:
        """MPNet's bidirectional neural planner from ``a`` to ``b`` (None when it does not join)."""
        ta, tb, side = [a], [b], 0
        for _ in range(int(steps)):
            if self.exhausted():
                return None
            x = self.net.next(ta[-1], tb[-1])
            self._count(x, ta[-1], side)
            ta.append(x)
            if self.sc.edge_valid(x, tb[-1]):
                fwd, bwd = (ta, tb) if side == 0 else (tb, ta)
                return fwd + bwd[::-1]
            ta, tb, side = tb, ta, 1 - side
        return None

    def contract(self, path: list[np.ndarray]) -> list[np.ndarray]:
        """Lazy states contraction: skip every state a free direct edge can skip (farthest first)."""
        path = list(path)
        i = 0
        while i < len(path) - 2:
            for j in range(len(path) - 1, i + 1, -1):
                if self.sc.edge_valid(path[i], path[j]):
                    path = path[: i + 1] + path[j:]
                    break
            i += 1
        return path

    def feasible(self, path: list[np.ndarray]) -> bool:
        return all(self.sc.edge_valid(a, b) for a, b in zip(path[:-1], path[1:], strict=True))

    def replan(self, path: list[np.ndarray], steps: int) -> list[np.ndarray]:
        """One re-planning pass: drop colliding states, neural-plan the gaps between beacons."""
        beacons = [q for q in path if self.sc.is_valid_one(q)]
        out = [beacons[0]]
        for a, b in zip(beacons[:-1], beacons[1:], strict=True):
            if self.sc.edge_valid(a, b):
                out.append(b)
                continue
            mini = self.neural_plan(a, b, steps)
            out.extend(mini[1:] if mini is not None else [b])
        return out

    # ------------------------------------------------------------ fall-back
    def rrtstar(self, a: np.ndarray, b: np.ndarray, node_cap: int, mute: bool) -> np.ndarray:
        """pfbench's RRT* (uniform) from ``a`` to ``b`` into the shared recorder, up to ``node_cap``
        total nodes; returns its path (empty when unsolved)."""
        from pfbench.ompl_rrt import solve_rrtstar

        rec = self.rec
        stream = ProposalStream(
            self.sc, UniformSampler(self.sc, self.rng), self.rng, rec, direct=True, goal=b, goal_bias=GOAL_BIAS
        )
        self.streams.append(stream)
        n0, s0 = rec.nodes, rec.samples
        rec.mute = mute
        try:
            path, n_vertices = solve_rrtstar(
                self.sc, a, b, stream, rec, node_cap, self.range, time_limit=self.time_limit
            )
        finally:
            rec.mute = False
        if rec.pending:
            rec.no_node()
        if n_vertices != rec.nodes - n0:
            raise RuntimeError(f"mpnet fall-back: node count mismatch (planner {n_vertices}, counted {rec.nodes - n0})")
        if rec.trace is not None:  # solve_rrtstar indexes its root as node 0; here it is node n0
            for i in range(n0 + 1, rec.nodes):
                if rec.trace._parents[i] == 0:
                    rec.trace.set_parent(i, n0)
        self.fallback_samples += rec.samples - s0
        return path

    def fallback_segments(self, path: list[np.ndarray]) -> list[np.ndarray] | None:
        """RRT* on each infeasible segment between beacons (half the remaining budget, shared)."""
        beacons = [q for q in path if self.sc.is_valid_one(q)]
        bad = [k for k in range(len(beacons) - 1) if not self.sc.edge_valid(beacons[k], beacons[k + 1])]
        share = (self.budget - self.rec.nodes) // (2 * max(len(bad), 1))
        if not bad or share < 2:
            return None
        out = [beacons[0]]
        for k in range(len(beacons) - 1):
            if k not in bad:
                out.append(beacons[k + 1])
                continue
            seg = self.rrtstar(beacons[k], beacons[k + 1], self.rec.nodes + share, mute=True)
            if len(seg) == 0:
                return None
            out.extend(list(seg[1:]))
        out = self.contract(out)
        return out if self.feasible(out) else None


def plan_mpnet(
    scenario: Any,
    start: Any,
    goal: Any,
    budget: int = 10_000,
    seed: int = 0,
    model: Any = None,
    trace: bool = False,
    time_limit: float = 300.0,
    range_: float | None = None,
    max_steps: int = MAX_STEPS,
    replan_steps: int = REPLAN_STEPS,
    replan_tries: int = REPLAN_TRIES,
    max_proposals: int = MAX_PROPOSALS,
    **_: Any,
) -> PlanResult:
    """Run MPNet (with the RRT* fall-back) from ``start`` to ``goal``; see the module docstring."""
    start = scenario.check_configuration(start, "start")
    goal = scenario.check_configuration(goal, "goal")
    budget = int(budget)
    if budget < 2:
        raise PFError(f"node budget must be >= 2, got {budget}")
    model = _model(model, scenario)
    rec = _Recorder(scenario.dof, trace=trace)
    t_wall = time.perf_counter()
    net = model.planner_net(scenario, seed=seed)
    rng_range = float(range_) if range_ is not None else DEFAULT_RANGE.get(scenario.name, 10.0)
    pl = MPNetPlanner(scenario, net, rec, budget, seed, rng_range, time_limit, max_proposals)
    rec.root(start, 0)
    rec.root(goal, 1)
    pl.node_of[tuple(start)] = 0
    pl.node_of[tuple(goal)] = 1

    replans = 0
    path = pl.neural_plan(start, goal, max_steps)
    if path is not None:
        path = pl.contract(path)
        while not pl.feasible(path) and replans < replan_tries and not pl.exhausted():
            replans += 1
            path = pl.contract(pl.replan(path, replan_steps))
    neural_ok = path is not None and pl.feasible(path)
    fallback = "none"
    result = np.zeros((0, scenario.dof))
    if neural_ok:
        result = np.array(path, dtype=np.float64)
        rec.improve(path_length(scenario, result), lambda: result)
    else:
        stitched = pl.fallback_segments(path) if path is not None else None
        if stitched is not None:
            fallback = "segments"
            result = np.array(stitched, dtype=np.float64)
            rec.improve(path_length(scenario, result), lambda: result)
        elif budget - rec.nodes >= 2 and rec.now() < time_limit:
            fallback = "rrtstar"
            result = pl.rrtstar(start, goal, budget, mute=False)
    rec.finish()
    wall = time.perf_counter() - t_wall
    streams = pl.streams
    return PlanResult.from_recorder(
        rec,
        scenario,
        result,
        wall,
        net.time_s + sum(s.sampling_time for s in streams),
        proposal_time_s=net.time_s + sum(s.proposal_time for s in streams),
        nonfinite=int(net.nonfinite),
        uniform_share=math.nan,
        budget=budget,
        finished=fallback != "rrtstar",  # no RRT* loop ran: it ended on its own
        meta={
            "planner": "mpnet",
            "label": "MPNet",
            "sampler": "own",
            "seed": int(seed),
            "budget": budget,
            "range": rng_range,
            "epsilon": 0.0,
            "versions": versions(),
            "neural_success": bool(neural_ok),
            "replans": replans,
            "fallback": fallback,
            "network_proposals": int(net.calls),
            "fallback_samples": int(pl.fallback_samples),
            "roots": int(rec.roots),
        },
    )


register_planner("mpnet", plan_mpnet)
