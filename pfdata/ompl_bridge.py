"""Everything that touches the OMPL binding (``ompl==2.0.1``, nanobind) lives here.

A :class:`OmplSpace` turns a :class:`~pfdata.scenarios.base.Scenario` into an OMPL state space
and ``SpaceInformation`` whose validity checker and motion validator call the scenario's
compiled kernels directly (one Python call per state / per edge, no array building).

Layouts: scenarios without continuous joints use ``RealVectorStateSpace(dof)``; the ``4d`` arm
uses the compound ``R² × SO(2) × SO(2)`` (its metric is OMPL's compound metric, see
:mod:`pfdata.scenarios.arm4d`). OMPL cannot call a Python metric, so the scenario's
``distance`` is defined to equal the space's.

Facts this relies on (measured, see ``docs/ompl.md``): Python overrides of
``StateValidityChecker.isValid``, ``MotionValidator.checkMotion`` and
``GoalSampleableRegion.sampleGoal`` are called by OMPL's planners; Python overrides of state
space methods and samplers are not.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pfdata.errors import PFError
from pfdata.scenarios.base import Scenario


def _ompl():
    try:
        from ompl import base as ob
        from ompl import geometric as og
    except ImportError as exc:  # pragma: no cover - install problem
        raise PFError(f"OMPL is not installed (pip install ompl==2.0.1): {exc}") from exc
    return ob, og


def quiet_ompl() -> None:
    """Silence OMPL's informational console output (warnings and errors still print)."""
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_WARN)


class OmplSpace:
    """An OMPL state space + SpaceInformation for a scenario.

    Attributes: ``space``, ``si``, ``scenario``. ``read(state)`` returns a tuple of floats,
    ``write(state, q)`` sets a state from a sequence, ``alloc(q)`` allocates one (kept alive by
    this object so that OMPL never sees a freed state).
    """

    def __init__(self, scenario: Scenario, motion_validator: type | None = None) -> None:
        ob, _ = _ompl()
        self.scenario = scenario
        self.dof = scenario.dof
        self._keep: list = []
        low, high = scenario.bounds
        cont = scenario.continuous
        if not cont.any():
            space = ob.RealVectorStateSpace(self.dof)
            b = ob.RealVectorBounds(self.dof)
            for i in range(self.dof):
                b.setLow(i, float(low[i]))
                b.setHigh(i, float(high[i]))
            space.setBounds(b)
            self.compound = False
        elif scenario.name == "4d":
            space = ob.CompoundStateSpace()
            rv = ob.RealVectorStateSpace(2)
            b = ob.RealVectorBounds(2)
            for i in range(2):
                b.setLow(i, float(low[i]))
                b.setHigh(i, float(high[i]))
            rv.setBounds(b)
            space.addSubspace(rv, 1.0)
            space.addSubspace(ob.SO2StateSpace(), 1.0)
            space.addSubspace(ob.SO2StateSpace(), 1.0)
            self._keep.append(rv)
            self.compound = True
        else:  # pragma: no cover - no such scenario yet
            raise PFError(f"no OMPL layout for scenario {scenario.name} with continuous joints")
        self.space = space
        self.si = ob.SpaceInformation(space)
        self.read, self.write = self._accessors()
        self.validity_checker = make_validity_checker(self)
        self.si.setStateValidityChecker(self.validity_checker)
        mv_cls = motion_validator or make_motion_validator_class()
        self.motion_validator = mv_cls(self)
        self.si.setMotionValidator(self.motion_validator)
        self.si.setup()

    def _accessors(self) -> tuple[Callable, Callable]:
        if self.compound:

            def read(s):
                p = s[0]
                return p[0], p[1], s[1].value, s[2].value

            def write(s, q):
                p = s[0]
                p[0] = float(q[0])
                p[1] = float(q[1])
                s[1].value = float(q[2])
                s[2].value = float(q[3])

            return read, write
        d = self.dof
        if d == 2:
            return (lambda s: (s[0], s[1])), _writer(d)
        if d == 6:
            return (lambda s: (s[0], s[1], s[2], s[3], s[4], s[5])), _writer(d)
        return (lambda s: tuple(s[i] for i in range(d))), _writer(d)

    def alloc(self, q: np.ndarray | None = None):
        """A new OMPL state (owned by the space, kept referenced), optionally set to ``q``."""
        s = self.space.allocState()
        self._keep.append(s)
        if q is not None:
            self.write(s, q)
        return s

    def to_array(self, s) -> np.ndarray:
        return np.array(self.read(s), dtype=np.float64)

    def path_to_array(self, path) -> np.ndarray:
        """``(L, dof)`` configurations of an OMPL geometric path."""
        n = path.getStateCount()
        return np.array([self.read(path.getState(i)) for i in range(n)], dtype=np.float64).reshape(n, self.dof)

    def planner_data_vertices(self, data) -> np.ndarray:
        """``(V, dof)`` vertex configurations of an ``ob.PlannerData``."""
        n = data.numVertices()
        return np.array([self.read(data.getVertex(i).getState()) for i in range(n)], dtype=np.float64).reshape(
            n, self.dof
        )


def _writer(d: int) -> Callable:
    def write(s, q):
        for i in range(d):
            s[i] = float(q[i])

    return write


def make_validity_checker(osp: OmplSpace):
    """A StateValidityChecker calling the scenario's single-configuration kernel."""
    ob, _ = _ompl()
    sc = osp.scenario
    read = osp.read
    one = getattr(sc, "valid_xy", None)

    class ValidityChecker(ob.StateValidityChecker):
        def isValid(self, s):  # noqa: N802 - OMPL name
            if one is not None:
                return bool(one(*read(s)))
            return sc.is_valid_one(np.array(read(s)))

    return ValidityChecker(osp.si)


def make_motion_validator_class(on_check: Callable[[bool], None] | None = None) -> type:
    """A MotionValidator class whose ``checkMotion`` calls ``scenario.edge_valid_xy``.

    ``on_check(ok)`` (optional) is called after every edge check (for counters).
    """
    ob, _ = _ompl()

    class MotionValidator(ob.MotionValidator):
        def __init__(self, osp: OmplSpace) -> None:
            super().__init__(osp.si)
            self._read = osp.read
            self._edge = osp.scenario.edge_valid_xy

        def checkMotion(self, s1, s2, *rest):  # noqa: N802 - OMPL name
            ok = bool(self._edge(*self._read(s1), *self._read(s2)))
            if on_check is not None:
                on_check(ok)
            return ok

    return MotionValidator


def path_length(scenario: Scenario, path: np.ndarray) -> float:
    """Length of a ``(L, dof)`` path in the scenario's metric (``inf`` for no path)."""
    path = np.asarray(path)
    if path.ndim != 2 or len(path) == 0:
        return float("inf")
    if len(path) == 1:
        return 0.0
    return float(np.sum(scenario.distance(path[:-1], path[1:])))


def path_valid(scenario: Scenario, path: np.ndarray) -> bool:
    """Every configuration and every edge of the path is collision-free."""
    path = np.asarray(path, dtype=np.float64)
    if len(path) == 0 or not scenario.is_valid(path).all():
        return False
    return all(scenario.edge_valid(path[i], path[i + 1]) for i in range(len(path) - 1))
