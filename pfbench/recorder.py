"""Counting a planner run the paper's way, shared by every planner.

A :class:`RunRecorder` holds the counters of one run: ``samples`` (every configuration drawn,
i.e. handed to the collision checker: the paper's count), ``invalid_obstacles`` (drawn
configurations in collision), ``invalid_connections`` (free ones whose connection to the tree
collides), ``other`` (free draws that added no node for another reason, e.g. skipped by the
planner), ``nodes``; ``informed_rejections`` (proposals a sampler threw away because they lay
outside Informed RRT*'s informed set: part of drawing from the informed set, never collision
checked, so not samples; reported beside them); the best cost with
the first solution's time, cost and samples; the curve rows every :data:`CURVE_EVERY` nodes;
and, when tracing, a :class:`~pfbench.trace.TraceBuilder`.

Invariant: ``samples == (nodes - roots) + invalid_obstacles + invalid_connections + other``
once the last draw is resolved.
"""

from __future__ import annotations

import math
import time

import numpy as np

from pfbench.trace import EXTENDED, INVALID_CONNECTION, OTHER, TraceBuilder

#: Curve rows are recorded every this many tree nodes.
CURVE_EVERY = 25


class RunRecorder:
    """Counters, curve and (optional) trace of one planner run."""

    def __init__(self, dof: int, trace: bool = False) -> None:
        self.t0 = time.perf_counter()
        self.samples = 0
        self.invalid_obstacles = 0
        self.invalid_connections = 0
        self.other = 0
        self.informed_rejections = 0
        self.nodes = 0
        self.roots = 0
        self.extended = 0
        self.pending = False
        self.best_cost = math.inf
        self.first_time = math.inf
        self.first_cost = math.inf
        self.first_samples = -1
        self.curve: list[dict] = []
        self.trace = TraceBuilder(dof) if trace else None

    def now(self) -> float:
        return time.perf_counter() - self.t0

    # ----------------------------------------------------------------- draws
    def drawn(self, Q: np.ndarray, n_obstacle: int, outcomes: np.ndarray | None) -> None:
        """``len(Q)`` configurations consumed: all but the last were in collision
        (``n_obstacle`` of them), the last is pending."""
        self.samples += len(Q)
        self.invalid_obstacles += n_obstacle
        self.pending = True
        if self.trace is not None:
            self.trace.add_draws(Q, outcomes, self.nodes, self.now())

    def _resolve(self, outcome: int) -> None:
        self.pending = False
        if self.trace is not None:
            self.trace.resolve(outcome)

    def invalid_connection(self) -> None:
        """The pending draw is free but its connection to the tree collides."""
        self.invalid_connections += 1
        self._resolve(INVALID_CONNECTION)

    def no_node(self) -> None:
        """The pending draw added no node for another reason (category ``other``)."""
        self.other += 1
        self._resolve(OTHER)

    # ----------------------------------------------------------------- nodes
    def root(self, q, tree: int = 0) -> None:
        """A tree root (start; BiRRT*'s goal): a node that no draw made."""
        self.roots += 1
        self._node(q, -1, tree)

    def extend(self, q, parent: int, tree: int = 0) -> None:
        """The pending draw extended a tree with the node ``q`` (parent index at insertion)."""
        self.extended += 1
        self._resolve(EXTENDED)
        self._node(q, parent, tree)

    def _node(self, q, parent: int, tree: int) -> None:
        self.nodes += 1
        if self.trace is not None:
            self.trace.add_node(q, parent, tree, self.now())
        if self.nodes % CURVE_EVERY == 0:
            self.curve_row()

    def curve_row(self) -> None:
        row = {
            "nodes": self.nodes,
            "time_s": self.now(),
            "samples": self.samples,
            "invalid_obstacles": self.invalid_obstacles,
            "invalid_connections": self.invalid_connections,
            "best_cost": self.best_cost,
        }
        if self.curve and self.curve[-1]["nodes"] == self.nodes:
            self.curve[-1] = row
        else:
            self.curve.append(row)

    # ------------------------------------------------------------- solutions
    def improve(self, cost: float, path_fn=None) -> bool:
        """Record a better solution cost (``path_fn()`` gives its path, called only when tracing)."""
        if not cost < self.best_cost:
            return False
        if not math.isfinite(self.best_cost):
            self.first_time = self.now()
            self.first_cost = cost
            self.first_samples = self.samples
        self.best_cost = cost
        if self.trace is not None and path_fn is not None:
            self.trace.add_best(self.nodes, self.samples, self.now(), cost, path_fn())
        return True

    def finish(self) -> None:
        """Close the run: a pending draw counts as ``other``; the last curve row = the totals."""
        if self.pending:
            self.no_node()
        self.curve_row()
