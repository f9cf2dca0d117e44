"""The run trace: every draw with its outcome, every node with its parent, every improvement.

Produced by every planner run with ``trace=True`` (see ``docs/INTERFACES.md``) and consumed by
:mod:`pfbench.rrd`. :class:`RunTrace` is the finished record; :class:`TraceBuilder` collects it
during a run in growable chunks (no per-draw Python objects kept).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Outcome codes of a draw.
EXTENDED, INVALID_OBSTACLE, INVALID_CONNECTION, OTHER = 0, 1, 2, 3


@dataclass
class RunTrace:
    """What happened in one planner run, in order (field meanings as in ``docs/INTERFACES.md``)."""

    draws: np.ndarray
    outcome: np.ndarray
    draw_nodes: np.ndarray
    draw_time: np.ndarray
    nodes: np.ndarray
    parents: np.ndarray
    tree: np.ndarray
    node_time: np.ndarray
    best: list[tuple[int, int, float, float, np.ndarray]] = field(default_factory=list)


class TraceBuilder:
    """Collects a :class:`RunTrace`; the last draw stays *pending* until the planner resolves it."""

    def __init__(self, dof: int) -> None:
        self.dof = dof
        self._draws: list[np.ndarray] = []
        self._outcome: list[np.ndarray] = []
        self._draw_n: list[int] = []  # draws per call, with the node count and time of the call
        self._draw_nodes: list[int] = []
        self._draw_time: list[float] = []
        self._nodes: list[tuple] = []
        self._parents: list[int] = []
        self._tree: list[int] = []
        self._node_time: list[float] = []
        self.best: list[tuple[int, int, float, float, np.ndarray]] = []

    def add_draws(self, Q: np.ndarray, outcome: np.ndarray, nodes: int, t: float) -> None:
        """Append drawn configurations (the last one may carry outcome -1 = pending).

        ``Q`` is kept as given when it is float64 (callers hand over rows they never change);
        ``outcome`` is copied. Per call only these two arrays are stored (this runs once per
        draw, so it must stay cheap: it is most of the ``--rrd`` overhead)."""
        self._draws.append(np.asarray(Q, dtype=np.float64))
        self._outcome.append(np.array(outcome, dtype=np.int8))
        self._draw_n.append(len(Q))
        self._draw_nodes.append(nodes)
        self._draw_time.append(t)

    def resolve(self, outcome: int) -> None:
        """Set the outcome of the last (pending) draw."""
        self._outcome[-1][-1] = outcome

    def add_node(self, q, parent: int, tree: int, t: float) -> None:
        self._nodes.append(tuple(q))
        self._parents.append(parent)
        self._tree.append(tree)
        self._node_time.append(t)

    def set_parent(self, index: int, parent: int) -> None:
        self._parents[index] = parent

    def add_best(self, nodes: int, samples: int, t: float, cost: float, path: np.ndarray) -> None:
        self.best.append((nodes, samples, t, cost, np.asarray(path, dtype=np.float64)))

    def finish(self) -> RunTrace:
        cat = np.concatenate
        d = self.dof
        return RunTrace(
            draws=cat(self._draws).reshape(-1, d) if self._draws else np.zeros((0, d)),
            outcome=cat(self._outcome) if self._outcome else np.zeros(0, np.int8),
            draw_nodes=np.repeat(np.array(self._draw_nodes, dtype=np.int32), self._draw_n),
            draw_time=np.repeat(np.array(self._draw_time, dtype=np.float64), self._draw_n),
            nodes=np.array(self._nodes, dtype=np.float64).reshape(-1, d),
            parents=np.array(self._parents, dtype=np.int32),
            tree=np.array(self._tree, dtype=np.int8),
            node_time=np.array(self._node_time, dtype=np.float64),
            best=list(self.best),
        )
