"""pfbench planners on real OMPL: solving, exact counters, node budgets, determinism, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pfdata
from pfbench import parse_planner, run_planner
from pfbench.trace import EXTENDED, INVALID_CONNECTION, INVALID_OBSTACLE, OTHER
from pfdata.errors import PFError
from pfdata.ompl_bridge import path_valid
from pfdata.problems import sample_pair

BASES = ["rrtstar", "birrtstar", "informedrrtstar"]


class LineModel:
    """Test double of a learned model: Gaussian draws around the start-goal segment, clipped."""

    config = {"arch": "flow"}

    def sampler(self, scenario, start, goal, condition="all", seed=0):
        return _LineSampler(scenario, start, goal, seed)


class _LineSampler:
    def __init__(self, scenario, start, goal, seed):
        self.sc, self.a, self.b = scenario, np.asarray(start), np.asarray(goal)
        self.rng = np.random.default_rng(seed + 12345)
        self.nonfinite = 0

    def draw(self, n):
        t = self.rng.random((n, 1))
        span = self.sc.high - self.sc.low
        Q = self.a + t * (self.b - self.a) + self.rng.normal(0.0, 0.08, (n, self.sc.dof)) * span
        return np.clip(Q, self.sc.low, self.sc.high)


@pytest.fixture(scope="module")
def problems():
    out = {}
    for name in ("2d", "4d"):
        sc = pfdata.scenario(name, seed=1_000_003)
        rng = np.random.default_rng(7)
        out[name] = (sc, *sample_pair(sc, rng))
    return out


def check_counters(res, roots):
    assert res.samples == (res.nodes - roots) + res.invalid_obstacles + res.invalid_connections + res.other_samples
    last = res.curve[-1]
    for k in ("nodes", "samples", "invalid_obstacles", "invalid_connections"):
        assert last[k] == getattr(res, k)
    nodes = [r["nodes"] for r in res.curve]
    assert nodes == sorted(nodes) and all(n % 25 == 0 for n in nodes[:-1])
    samples = [r["samples"] for r in res.curve]
    assert samples == sorted(samples)
    costs = [r["best_cost"] for r in res.curve]
    assert all(b <= a for a, b in zip(costs, costs[1:], strict=False))


@pytest.mark.parametrize("scenario", ["2d", "4d"])
@pytest.mark.parametrize("base", BASES)
def test_planner_solves_with_exact_counts(problems, scenario, base):
    sc, start, goal = problems[scenario]
    budget = 1500 if scenario == "2d" else 2000
    res = run_planner(base, sc, start, goal, budget=budget, seed=3)
    assert res.nodes == budget
    assert res.success, res.row()
    assert path_valid(sc, res.path)
    np.testing.assert_allclose(res.path[0], start, atol=1e-9)
    np.testing.assert_allclose(res.path[-1], goal, atol=1e-9)
    assert math.isclose(res.final_cost, float(np.sum(sc.distance(res.path[:-1], res.path[1:]))))
    assert res.final_cost <= res.first_solution_cost + 1e-9
    assert res.final_cost >= sc.distance(start, goal) - 1e-9
    assert 0 < res.first_solution_samples <= res.samples
    assert 0 <= res.first_solution_time_s <= res.wall_time_s
    assert res.invalid_obstacles > 0 and res.invalid_connections > 0
    check_counters(res, roots=2 if base == "birrtstar" else 1)


@pytest.mark.parametrize("base", BASES)
def test_flow_sampler_planner(problems, base):
    sc, start, goal = problems["2d"]
    res = run_planner(f"{base}-flow", sc, start, goal, budget=1500, seed=5, model=LineModel())
    assert res.nodes == 1500 and res.success and path_valid(sc, res.path)
    assert res.meta["sampler"] == "flow"
    check_counters(res, roots=2 if base == "birrtstar" else 1)
    # ε = 0.1 of the draws are uniform (binomial sd ~ 0.006 for ~2500 draws)
    assert abs(res.uniform_share - 0.1) < 0.04
    assert res.sampling_time_s > 0


def test_node_budget_is_exact(problems):
    sc, start, goal = problems["2d"]
    for budget in (2, 3, 101, 777):
        for base in BASES:
            res = run_planner(base, sc, start, goal, budget=budget, seed=1)
            assert res.nodes == budget and res.stop_reason == "budget", (base, budget)
            check_counters(res, roots=2 if base == "birrtstar" else 1)


@pytest.mark.parametrize("base", BASES)
def test_time_limit_stops_a_run_and_says_so(problems, base):
    sc, start, goal = problems["4d"]
    res = run_planner(base, sc, start, goal, budget=10**7, seed=1, time_limit=0.5)
    assert res.stop_reason == "time_limit" and res.row()["stop_reason"] == "time_limit"
    assert 1 < res.nodes < 10**7 and res.wall_time_s < 5.0
    check_counters(res, roots=2 if base == "birrtstar" else 1)


@pytest.mark.parametrize("base", BASES)
def test_same_seed_same_run(problems, base):
    sc, start, goal = problems["4d"] if base == "rrtstar" else problems["2d"]
    a = run_planner(base, sc, start, goal, budget=800, seed=11)
    b = run_planner(base, sc, start, goal, budget=800, seed=11)
    c = run_planner(base, sc, start, goal, budget=800, seed=12)
    for k in ("samples", "invalid_obstacles", "invalid_connections", "first_solution_samples", "final_cost"):
        assert getattr(a, k) == getattr(b, k), k
    np.testing.assert_array_equal(a.path, b.path)
    assert (a.samples, a.final_cost) != (c.samples, c.final_cost)


@pytest.mark.parametrize("base", BASES)
def test_trace_matches_counters(problems, base):
    sc, start, goal = problems["2d"]
    res = run_planner(f"{base}-flow", sc, start, goal, budget=600, seed=2, model=LineModel(), trace=True)
    tr = res.trace
    assert tr.draws.shape == (res.samples, 2)
    counts = np.bincount(tr.outcome, minlength=4)
    roots = 2 if base == "birrtstar" else 1
    assert counts[EXTENDED] == res.nodes - roots
    assert counts[INVALID_OBSTACLE] == res.invalid_obstacles
    assert counts[INVALID_CONNECTION] == res.invalid_connections
    assert counts[OTHER] == res.other_samples
    if base == "informedrrtstar":  # once solved, the line model's proposals outside the informed set
        assert res.informed_rejections > 0, res.row()
    else:
        assert res.informed_rejections == 0
    assert not sc.is_valid(tr.draws[tr.outcome == INVALID_OBSTACLE]).any()
    # other = skipped by the planner; proposals outside the informed set are not draws (not traced)
    assert sc.is_valid(tr.draws[(tr.outcome == EXTENDED) | (tr.outcome == INVALID_CONNECTION)]).all()
    assert tr.nodes.shape == (res.nodes, 2) and len(tr.parents) == res.nodes
    np.testing.assert_allclose(tr.nodes[0], start)
    assert (tr.parents[roots:] >= 0).all() and (tr.parents[roots:] < np.arange(roots, res.nodes)).all()
    for i in range(roots, res.nodes):  # every node joined its parent by a free edge
        assert sc.edge_valid(tr.nodes[tr.parents[i]], tr.nodes[i])
    assert np.all(np.diff(tr.draw_nodes) >= 0) and np.all(np.diff(tr.draw_time) >= 0)
    assert tr.best and tr.best[0][3] == res.first_solution_cost
    costs = [b[3] for b in tr.best]
    assert costs == sorted(costs, reverse=True)
    for _, _, _, cost, path in tr.best:
        assert path_valid(sc, path) and math.isclose(cost, float(np.sum(sc.distance(path[:-1], path[1:]))))


def test_bad_start_goal_and_names(problems):
    sc, start, goal = problems["2d"]
    occ = sc.scene.occupancy
    ys, xs = np.nonzero(occ)
    blocked = np.array([xs[0] + 0.5, ys[0] + 0.5])
    with pytest.raises(PFError, match="collision"):
        run_planner("rrtstar", sc, blocked, goal, budget=100)
    with pytest.raises(PFError, match="outside the bounds"):
        run_planner("birrtstar", sc, start, np.array([-5.0, 3.0]), budget=100)
    with pytest.raises(PFError, match="must have 2 values"):
        run_planner("informedrrtstar", sc, start, np.zeros(3), budget=100)
    with pytest.raises(PFError, match="unknown planner"):
        parse_planner("rrt-flowy")
    with pytest.raises(PFError, match="need a model"):
        run_planner("rrtstar-flow", sc, start, goal, budget=100)
    assert parse_planner("birrtstar-cvae") == ("birrtstar", "cvae")


def test_real_tiny_flow_model(problems):
    pfmodels = pytest.importorskip("pfmodels")
    sc, start, goal = problems["2d"]
    meta = {
        "scenario": sc.name,
        "dof": sc.dof,
        "bounds": [sc.low.tolist(), sc.high.tolist()],
        "continuous": sc.continuous.tolist(),
        "workspace_dim": sc.workspace_dim,
    }
    model = pfmodels.build(pfmodels.make_config("flow", meta, {"blocks": 2, "hidden": 16, "encoder_widths": [16, 32]}))
    model.eval()
    res = run_planner("rrtstar-flow", sc, start, goal, budget=500, seed=4, model=model)
    assert res.nodes == 500
    check_counters(res, roots=1)
    assert abs(res.uniform_share - 0.1) < 0.05
