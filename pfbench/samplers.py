"""Samplers: where the planners' configurations come from.

One protocol, :class:`Sampler` (``draw(n) -> (n, dof)`` float64 inside the bounds), with
:class:`UniformSampler` and :class:`MixtureSampler` (a learned ``ConditionedSampler`` mixed with
uniform draws at ε = 0.1, as in the paper). :class:`InformedSet` is Informed RRT*'s subset
``{q : d(q_init, q) + d(q, q_target) < c_best}`` over **all** dimensions, with direct
prolate-hyperspheroid sampling where the space has no continuous joints (Gammell et al. 2018).
:class:`ProposalStream` turns a sampler into the planner's one-at-a-time supply of free
configurations, checking whole batches with one ``scenario.is_valid`` call and counting every
draw in a :class:`~pfbench.recorder.RunRecorder`.
"""

from __future__ import annotations

import math
import time
from typing import Any, Protocol, runtime_checkable

import numpy as np

from pfbench.recorder import RunRecorder
from pfbench.trace import INVALID_OBSTACLE

#: Probability of a uniform draw in a learned sampler (the paper's ε, the same for every model).
EPSILON = 0.1
#: Batch sizes: a small first batch so that the first solution is not delayed, then the paper's.
FIRST_BATCH = 500
BATCH = 10_000
#: Batch size of direct informed (spheroid) sampling.
PHS_BATCH = 500


@runtime_checkable
class Sampler(Protocol):
    """Batched draws of configurations inside the scenario's bounds."""

    def draw(self, n: int) -> np.ndarray:
        """``(n, dof)`` float64 configurations."""
        ...


class UniformSampler:
    """Uniform over the scenario's bounds, from a seeded numpy Generator."""

    def __init__(self, scenario: Any, rng: np.random.Generator) -> None:
        self.scenario = scenario
        self.rng = rng
        self.last_uniform: np.ndarray | None = None

    def draw(self, n: int) -> np.ndarray:
        self.last_uniform = None
        return self.scenario.sample_uniform(self.rng, n)


class MixtureSampler:
    """A learned sampler mixed with uniform: each draw is uniform with probability ``epsilon``.

    ``last_uniform`` is the mask of the last batch's uniform draws; ``nonfinite`` forwards the
    learned sampler's count of replaced non-finite draws.
    """

    def __init__(self, learned: Any, scenario: Any, rng: np.random.Generator, epsilon: float = EPSILON) -> None:
        self.learned = learned
        self.scenario = scenario
        self.rng = rng
        self.epsilon = float(epsilon)
        self.last_uniform: np.ndarray | None = None

    @property
    def nonfinite(self) -> int:
        return int(getattr(self.learned, "nonfinite", 0))

    def draw(self, n: int) -> np.ndarray:
        mask = self.rng.random(n) < self.epsilon
        Q = np.empty((n, self.scenario.dof), dtype=np.float64)
        k = int(mask.sum())
        Q[mask] = self.scenario.sample_uniform(self.rng, k)
        if n - k:
            Q[~mask] = np.asarray(self.learned.draw(n - k), dtype=np.float64)
        self.last_uniform = mask
        return Q


def _unit_ball(rng: np.random.Generator, n: int, d: int) -> np.ndarray:
    x = rng.standard_normal((n, d))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return x * rng.random((n, 1)) ** (1.0 / d)


class InformedSet:
    """``{q : d(start, q) + d(q, goal) < cost}`` in the scenario's metric, over all dimensions."""

    def __init__(self, scenario: Any, start: np.ndarray, goal: np.ndarray) -> None:
        self.scenario = scenario
        self.start = np.asarray(start, dtype=np.float64)
        self.goal = np.asarray(goal, dtype=np.float64)
        self.c_min = float(scenario.distance(self.start, self.goal))
        sc = scenario
        #: Direct sampling needs a Euclidean metric without wrapping.
        self.direct = (not np.any(sc.continuous)) and type(sc).distance is _base_distance()
        d = sc.dof
        self.box_volume = float(np.prod(sc.high - sc.low))
        self.center = 0.5 * (self.start + self.goal)
        if self.direct and self.c_min > 0:
            a1 = (self.goal - self.start) / self.c_min
            M = np.outer(a1, np.eye(d)[0])
            U, _, Vt = np.linalg.svd(M)
            D = np.eye(d)
            D[-1, -1] = np.linalg.det(U) * np.linalg.det(Vt.T)
            self.rotation = U @ D @ Vt
        else:
            self.direct = False

    def contains(self, Q: np.ndarray, cost: float) -> np.ndarray:
        if not math.isfinite(cost):
            return np.ones(len(Q), dtype=bool)
        sc = self.scenario
        return sc.distance(self.start, Q) + sc.distance(Q, self.goal) < cost

    def phs_volume(self, cost: float) -> float:
        d = self.scenario.dof
        r1 = cost / 2.0
        ri = math.sqrt(max(cost * cost - self.c_min * self.c_min, 0.0)) / 2.0
        unit = math.pi ** (d / 2) / math.gamma(d / 2 + 1)
        return unit * r1 * ri ** (d - 1)

    def use_direct(self, cost: float) -> bool:
        """Direct hyperspheroid sampling pays when the spheroid is smaller than the box."""
        return self.direct and math.isfinite(cost) and self.phs_volume(cost) < self.box_volume

    def sample_direct(self, rng: np.random.Generator, n: int, cost: float) -> np.ndarray:
        """``n`` configurations uniform in the spheroid ∩ bounds (out-of-bounds points redrawn)."""
        sc = self.scenario
        d = sc.dof
        r1 = cost / 2.0
        ri = math.sqrt(max(cost * cost - self.c_min * self.c_min, 0.0)) / 2.0
        L = np.full(d, ri)
        L[0] = r1
        out = np.empty((0, d))
        while len(out) < n:
            m = max(2 * (n - len(out)), 64)
            X = _unit_ball(rng, m, d) * L
            Q = X @ self.rotation.T + self.center
            Q = Q[sc.in_bounds(Q)]
            out = np.concatenate([out, Q])
        return out[:n]


def _base_distance():
    from pfdata.scenarios.base import Scenario

    return Scenario.distance


#: Trace outcomes of a consumed run of draws: in collision, then the pending one (a view is taken
#: per call; the trace copies it).
_PENDING_AFTER_OBSTACLES = np.append(np.full(BATCH + PHS_BATCH, INVALID_OBSTACLE, np.int8), np.int8(-1))


def _pending_after_obstacles(n: int) -> np.ndarray:
    """``n`` trace outcomes: ``n - 1`` invalid obstacles, then the pending draw (-1)."""
    if n <= len(_PENDING_AFTER_OBSTACLES):
        return _PENDING_AFTER_OBSTACLES[len(_PENDING_AFTER_OBSTACLES) - n :]
    return np.append(np.full(n - 1, INVALID_OBSTACLE, np.int8), np.int8(-1))


class ProposalStream:
    """The planner's supply of free configurations, one per call of :meth:`next`.

    Draws batches from ``sampler`` (``FIRST_BATCH`` then ``BATCH``), checks each batch with one
    ``scenario.is_valid`` call, and hands out the free ones in order. Every configuration handed
    over or skipped is counted in ``recorder``: skipped ones as invalid obstacles (in collision)
    or informed rejections (outside the informed set: not samples, see
    :mod:`pfbench.recorder`); the one handed over stays pending until the planner resolves it.
    Configurations of a batch that are never reached are not counted (an unbatched planner
    would not have checked them). With ``goal_bias`` > 0 the goal itself is handed over
    with that probability while :attr:`goal_active` (OMPL's usual goal bias, stopped once the
    goal is in the tree, as OMPL does for one goal state).

    ``informed``: an :class:`InformedSet`; ``set_cost`` narrows it. With ``direct=True``
    (uniform sampling) the spheroid is sampled directly; otherwise draws outside are rejected.
    """

    def __init__(
        self,
        scenario: Any,
        sampler: Sampler,
        rng: np.random.Generator,
        recorder: RunRecorder,
        informed: InformedSet | None = None,
        direct: bool = False,
        goal: np.ndarray | None = None,
        goal_bias: float = 0.0,
        first_batch: int = FIRST_BATCH,
        batch: int = BATCH,
    ) -> None:
        self.scenario = scenario
        self.sampler = sampler
        self.rng = rng
        self.rec = recorder
        self.informed = informed
        self.direct = direct
        self.goal = None if goal is None else np.asarray(goal, dtype=np.float64)
        self.goal_bias = float(goal_bias) if goal is not None else 0.0
        self.goal_active = self.goal_bias > 0
        self.next_batch = int(first_batch)
        self.batch = int(batch)
        self.cost = math.inf
        self.sampling_time = 0.0  # inside sampler.draw / spheroid sampling
        self.proposal_time = 0.0  # everything in next(): draws, batch validity, bookkeeping
        self.uniform_drawn = 0  # consumed draws that came from the uniform part of a mixture
        self.mixture_drawn = 0  # consumed draws from a mixture sampler
        self._Q = np.zeros((0, scenario.dof))
        self._k = 0
        self._ok = np.zeros(0, dtype=np.int64)
        self._p = 0

    # --------------------------------------------------------------- batches
    def _refill(self) -> None:
        n = self.next_batch
        self.next_batch = self.batch
        t = time.perf_counter()
        from_phs = self.informed is not None and self.direct and self.informed.use_direct(self.cost)
        if from_phs:
            # small batches: the spheroid shrinks often and the rest of a batch is then dropped
            Q = self.informed.sample_direct(self.rng, min(n, PHS_BATCH), self.cost)
            uni = None
        else:
            Q = self.sampler.draw(n)
            uni = getattr(self.sampler, "last_uniform", None)
        self.sampling_time += time.perf_counter() - t
        self._Q = np.ascontiguousarray(Q, dtype=np.float64)
        self._valid = self.scenario.is_valid(self._Q)
        self._uni_cum = None if uni is None else np.concatenate([[0], np.cumsum(uni)])
        self._phs = from_phs
        self._k = 0
        self._mask(0)

    def _mask(self, k0: int) -> None:
        """Recompute which configurations from ``k0`` on are usable, and the skip counts."""
        Q = self._Q
        inside = np.ones(len(Q), dtype=bool)
        if self.informed is not None and math.isfinite(self.cost) and not self._phs:
            inside[k0:] = self.informed.contains(Q[k0:], self.cost)
        ok = inside & self._valid
        self._ok = np.flatnonzero(ok[k0:]) + k0
        self._p = 0
        self._obs_cum = np.concatenate([[0], np.cumsum(inside & ~self._valid)])
        self._out_cum = np.concatenate([[0], np.cumsum(~inside)])
        self._inside = inside

    def set_cost(self, cost: float) -> None:
        """The best solution cost improved: narrow the informed set."""
        if self.informed is None or not cost < self.cost:
            return
        self.cost = cost
        if self.direct and self.informed.use_direct(cost):
            # Uniform in the new spheroid: drop the rest of the batch (never reached, not counted).
            self._Q = np.zeros((0, self.scenario.dof))
            self._ok = np.zeros(0, dtype=np.int64)
            self._k = self._p = 0
        elif len(self._Q):
            self._mask(self._k)

    def _consume(self, j: int) -> None:
        """Hand over ``Q[j]``, skipping ``Q[k:j]``; count them (proposals outside the informed
        set as informed rejections, the others as drawn samples)."""
        k = self._k
        n_obs = int(self._obs_cum[j] - self._obs_cum[k])
        n_out = int(self._out_cum[j] - self._out_cum[k])
        drawn = self._Q[k : j + 1][self._inside[k : j + 1]] if n_out else self._Q[k : j + 1]
        outcomes = _pending_after_obstacles(len(drawn)) if self.rec.trace is not None else None
        if self._uni_cum is not None:
            self.uniform_drawn += int(self._uni_cum[j + 1] - self._uni_cum[k])
            self.mixture_drawn += j + 1 - k
        self.rec.informed_rejections += n_out
        self.rec.drawn(drawn, n_obs, outcomes)
        self._k = j + 1

    def _skip_rest(self) -> None:
        """Count the rest of an exhausted batch (all rejected) before drawing the next one."""
        k, n = self._k, len(self._Q)
        if k >= n:
            return
        n_obs = int(self._obs_cum[n] - self._obs_cum[k])
        n_out = int(self._out_cum[n] - self._out_cum[k])
        if self._uni_cum is not None:
            self.uniform_drawn += int(self._uni_cum[n] - self._uni_cum[k])
            self.mixture_drawn += n - k
        rec = self.rec
        rec.samples += n - k - n_out
        rec.invalid_obstacles += n_obs
        rec.informed_rejections += n_out
        if rec.trace is not None and n - k - n_out:
            drawn = self._Q[k:n][self._inside[k:n]]
            rec.trace.add_draws(drawn, np.full(len(drawn), INVALID_OBSTACLE, np.int8), rec.nodes, rec.now())
        self._k = n

    # ------------------------------------------------------------------ next
    def next(self) -> np.ndarray:
        """The next free configuration (pending in the recorder until the planner resolves it)."""
        t = time.perf_counter()
        if self.goal_active and self.rng.random() < self.goal_bias:
            self.rec.drawn(self.goal[None], 0, np.array([-1], np.int8) if self.rec.trace is not None else None)
            self.proposal_time += time.perf_counter() - t
            return self.goal
        while self._p >= len(self._ok):
            self._skip_rest()
            self._refill()
        j = int(self._ok[self._p])
        self._p += 1
        q = self._Q[j]
        self._consume(j)
        self.proposal_time += time.perf_counter() - t
        return q

    @property
    def uniform_share(self) -> float:
        """Share of a mixture's consumed draws that were uniform (NaN without a mixture)."""
        return self.uniform_drawn / self.mixture_drawn if self.mixture_drawn else math.nan
