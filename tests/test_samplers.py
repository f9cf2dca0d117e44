"""Samplers: ε-mixture, informed set (direct spheroid sampling), the counting proposal stream."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pfdata
from pfbench.recorder import RunRecorder
from pfbench.samplers import EPSILON, InformedSet, MixtureSampler, ProposalStream, UniformSampler
from pfbench.trace import INVALID_OBSTACLE, OTHER


class OutOfBoundsModel:
    """A learned sampler that tries to leave the bounds; the mixture must not pass that on."""

    def __init__(self, sc):
        self.sc = sc
        self.rng = np.random.default_rng(0)

    def draw(self, n):
        Q = self.rng.normal(self.sc.high, 50.0, (n, self.sc.dof))
        return np.clip(Q, self.sc.low, self.sc.high)


@pytest.fixture(scope="module")
def sc2():
    return pfdata.scenario("2d", seed=1_000_001)


@pytest.fixture(scope="module")
def sc4():
    return pfdata.scenario("4d", seed=1_000_001)


def test_mixture_share_and_bounds(sc2):
    s = MixtureSampler(OutOfBoundsModel(sc2), sc2, np.random.default_rng(1))
    Q = np.concatenate([s.draw(10_000) for _ in range(3)])
    assert sc2.in_bounds(Q).all() and np.isfinite(Q).all()
    share = s.last_uniform.mean()
    assert abs(share - EPSILON) < 4 * math.sqrt(EPSILON * (1 - EPSILON) / 10_000)
    # uniform part is spread over the map, the model part sits at the upper corner
    U = Q[-10_000:][s.last_uniform]
    assert U[:, 0].min() < 30 and U[:, 0].max() > 220


def test_informed_direct_sampling_is_inside(sc2):
    start, goal = np.array([20.0, 30.0]), np.array([200.0, 180.0])
    iset = InformedSet(sc2, start, goal)
    assert iset.direct
    cost = 1.15 * iset.c_min
    assert iset.use_direct(cost)
    Q = iset.sample_direct(np.random.default_rng(0), 5000, cost)
    assert Q.shape == (5000, 2) and sc2.in_bounds(Q).all()
    assert iset.contains(Q, cost).all()
    # uniform in the spheroid: its centre of mass is the segment's midpoint
    np.testing.assert_allclose(Q.mean(0), 0.5 * (start + goal), atol=2.0)
    # and it fills it: some points near both focal tips
    along = (Q - start) @ (goal - start) / iset.c_min
    assert along.min() < 0 and along.max() > iset.c_min


def test_informed_set_wraps_angles(sc4):
    start = np.array([50.0, 50.0, 3.0, 0.0])
    goal = np.array([60.0, 50.0, -3.0, 0.0])
    iset = InformedSet(sc4, start, goal)
    assert not iset.direct  # continuous joints: rejection only
    c = float(sc4.distance(start, goal))
    assert c < 11.0  # the short way round over ±π
    inside = np.array([[55.0, 50.0, math.pi - 0.01, 0.0]])
    outside = np.array([[55.0, 50.0, 0.0, 0.0]])
    assert iset.contains(inside, c + 0.1)[0] and not iset.contains(outside, c + 0.1)[0]


@pytest.mark.parametrize("trace", [False, True])
def test_stream_counts_every_draw(sc2, trace):
    rec = RunRecorder(2, trace=trace)
    stream = ProposalStream(sc2, UniformSampler(sc2, np.random.default_rng(3)), np.random.default_rng(3), rec)
    got = []
    for _ in range(1200):  # crosses the first (500) batch into the second
        got.append(stream.next().copy())
        rec.no_node()
    got = np.array(got)
    assert sc2.is_valid(got).all()
    assert rec.samples == 1200 + rec.invalid_obstacles
    free_share = 1200 / rec.samples
    assert abs(free_share - (1 - sc2.scene.occupancy.mean())) < 0.06
    if trace:
        tr = rec.trace.finish()
        assert len(tr.draws) == rec.samples
        assert (tr.outcome == INVALID_OBSTACLE).sum() == rec.invalid_obstacles
        np.testing.assert_array_equal(tr.draws[tr.outcome == OTHER], got)


def test_stream_informed_rejection_and_goal_bias(sc2):
    rec = RunRecorder(2)
    rng = np.random.default_rng(5)
    ys, xs = np.nonzero(~sc2.scene.occupancy)
    free = np.stack([xs, ys], 1) + 0.5
    start, goal = free[0], free[-1]
    iset = InformedSet(sc2, start, goal)
    mix = MixtureSampler(OutOfBoundsModel(sc2), sc2, rng)
    stream = ProposalStream(sc2, mix, rng, rec, informed=iset, direct=False, goal=goal, goal_bias=0.05)
    cost = 1.2 * iset.c_min
    stream.set_cost(cost)
    n_goal = 0
    for _ in range(400):
        q = stream.next()
        n_goal += bool(np.all(q == goal))
        assert iset.contains(q[None], cost)[0] or np.all(q == goal)
        rec.no_node()
    assert rec.other == 400 and rec.samples == rec.invalid_obstacles + rec.other
    # proposals outside the informed set are thrown away by the sampler: counted apart, not samples
    assert rec.informed_rejections > 0
    assert 5 <= n_goal <= 40
    stream.goal_active = False
    assert not any(np.all(stream.next() == goal) for _ in range(50))
