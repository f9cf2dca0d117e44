"""3-D worlds: generation (determinism, physical contact, layout), records, ω, JSON export."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

import pfdata
from pfdata.errors import PFError
from pfdata.scenarios import scene_from_record
from pfdata.scenes.world3d import BASE_CLEARANCE, POLE_SIZE, World3D, generate_world

SEEDS = range(25)


def _bottoms_tops(w: World3D):
    b, c = w.boxes, w.cylinders
    bottoms = np.concatenate([b[:, 2] - b[:, 5] / 2, c[:, 2] - c[:, 4] / 2])
    tops = np.concatenate([b[:, 2] + b[:, 5] / 2, c[:, 2] + c[:, 4] / 2])
    return bottoms, tops


def _footprints(w: World3D):
    b, c = w.boxes, w.cylinders
    lo = np.concatenate([b[:, :2] - b[:, 3:5] / 2, c[:, :2] - c[:, 3:4]])
    hi = np.concatenate([b[:, :2] + b[:, 3:5] / 2, c[:, :2] + c[:, 3:4]])
    return lo, hi


def test_deterministic_in_seed():
    a, b, c = generate_world(3), generate_world(3), generate_world(4)
    assert np.array_equal(a.boxes, b.boxes) and np.array_equal(a.cylinders, b.cylinders)
    assert a.params == b.params
    assert not (a.boxes.shape == c.boxes.shape and np.allclose(a.boxes, c.boxes))


@pytest.mark.parametrize("seed", SEEDS)
def test_every_object_rests_on_a_surface(seed):
    w = generate_world(seed)
    bottoms, tops = _bottoms_tops(w)
    lo, hi = _footprints(w)
    assert np.all(bottoms >= -1e-12)
    for k in range(len(bottoms)):
        if abs(bottoms[k]) < 1e-9:
            continue  # on the floor
        # otherwise on top faces of other obstacles (touching footprints) that hold its centre up
        support = [
            j
            for j in range(len(bottoms))
            if j != k and abs(tops[j] - bottoms[k]) < 1e-9 and np.all(lo[j] <= hi[k]) and np.all(lo[k] <= hi[j])
        ]
        if support:
            centre = 0.5 * (lo[k] + hi[k])
            slo, shi = lo[support].min(0), hi[support].max(0)
            assert np.all(slo <= centre) and np.all(centre <= shi), f"seed {seed}: obstacle {k} would tip over"
        assert support, f"seed {seed}: obstacle {k} floats at z = {bottoms[k]:.3f}"


@pytest.mark.parametrize("seed", SEEDS)
def test_layout_poles_table_objects(seed):
    w = generate_world(seed)
    b = w.boxes
    poles = b[np.isclose(b[:, 3], POLE_SIZE) & np.isclose(b[:, 4], POLE_SIZE) & (b[:, 5] >= 0.6 - 1e-9)]
    assert 4 <= len(poles) <= 10 and len(poles) == w.params["poles"]
    assert np.all(np.hypot(poles[:, 0], poles[:, 1]) <= 0.9 + 1e-9)
    assert np.all((poles[:, 5] >= 0.6) & (poles[:, 5] <= 1.5))
    assert np.allclose(poles[:, 2], poles[:, 5] / 2)  # standing on the floor
    top = b[0]
    assert np.allclose(top[3:5], 0.6) and abs(top[2] + top[5] / 2 - 0.6) <= 0.05 + 1e-9
    legs = b[1:5]
    assert np.allclose(legs[:, 2] - legs[:, 5] / 2, 0.0) and np.allclose(
        legs[:, 2] + legs[:, 5] / 2, top[2] - top[5] / 2
    )
    assert w.params["objects"] >= 1
    # nothing inside the clearance disc around the base
    lo, hi = _footprints(w)
    nearest = np.clip(0.0, lo, hi)
    assert np.all(np.hypot(nearest[:, 0], nearest[:, 1]) >= BASE_CLEARANCE - 1e-9)
    # no two floor-standing footprints overlap (legs sit inside the table's footprint)
    bottoms, _ = _bottoms_tops(w)
    floor = [k for k in range(len(bottoms)) if abs(bottoms[k]) < 1e-9 and k not in (1, 2, 3, 4)]
    for i in floor:
        for j in floor:
            if i < j:
                assert not (np.all(lo[i] < hi[j]) and np.all(lo[j] < hi[i])), f"seed {seed}: {i} and {j} overlap"


def test_robot_is_not_always_in_collision():
    sc = pfdata.scenario("6d", seed=0)
    assert sc.is_valid_one(np.zeros(6))
    rng = np.random.default_rng(0)
    assert sc.is_valid(sc.sample_uniform(rng, 2000)).mean() > 0.2


def test_record_round_trip_through_arrow():
    w = generate_world(11)
    rec = w.to_record()
    assert rec["kind"] == "world3d" and rec["num_boxes"] == len(w.boxes)
    row = pa.Table.from_pylist([rec, generate_world(12).to_record()]).to_pylist()[0]
    back = scene_from_record(row)
    assert isinstance(back, World3D)
    assert np.array_equal(back.boxes, w.boxes) and np.array_equal(back.cylinders, w.cylinders)
    assert back.seed == 11 and back.params == w.params
    empty = World3D(np.zeros((0, 6)), np.zeros((0, 5)))
    assert World3D.from_record(empty.to_record()).boxes.shape == (0, 6)
    bad = dict(rec, num_boxes=rec["num_boxes"] + 1)
    with pytest.raises(PFError):
        World3D.from_record(bad)


def test_obstacle_points_on_surfaces():
    w = generate_world(2)
    p = w.obstacle_points(4000, seed=1)
    assert p.shape == (4000, 3) and p.dtype == np.float32
    assert np.array_equal(p, w.obstacle_points(4000, seed=1))
    assert not np.array_equal(p, w.obstacle_points(4000, seed=2))
    # every point lies on the surface of some obstacle (distance 0 to it, not strictly inside)
    x = p.astype(np.float64)[:, None, :]
    b = w.boxes[None]
    d_out = np.maximum(np.abs(x - b[..., :3]) - b[..., 3:] / 2, 0).max(-1)
    d_in = (b[..., 3:] / 2 - np.abs(x - b[..., :3])).min(-1)
    on_box = (d_out < 1e-5) & (d_in < 1e-5)
    c = w.cylinders[None]
    rad = np.hypot(x[..., 0] - c[..., 0], x[..., 1] - c[..., 1])
    dz = np.abs(x[..., 2] - c[..., 2])
    on_side = (np.abs(rad - c[..., 3]) < 1e-5) & (dz <= c[..., 4] / 2 + 1e-5)
    on_cap = (rad <= c[..., 3] + 1e-5) & (np.abs(dz - c[..., 4] / 2) < 1e-5)
    assert np.all(on_box.any(1) | (on_side | on_cap).any(1))
    assert np.all(p[:, 2] >= -1e-6)  # the floor itself gets no points, nothing below it
    assert pfdata.scenario("6d", scene=w).point_cloud().shape == (512, 3)


def test_obstacle_points_are_area_weighted():
    # a 1 m cube (6 m²) and a cylinder of r = 0.5, h = 1 (1.5π ≈ 4.71 m²)
    w = World3D(np.array([[2.0, 0, 0.5, 1, 1, 1]]), np.array([[-2.0, 0, 0.5, 0.5, 1.0]]))
    p = w.obstacle_points(20000, seed=0)
    share = (p[:, 0] > 0).mean()
    assert abs(share - 6 / (6 + 1.5 * np.pi)) < 0.02


def test_invalid_worlds_rejected():
    with pytest.raises(PFError):
        World3D(np.array([[0, 0, 0, 1, -1, 1]]), np.zeros((0, 5)))
    with pytest.raises(PFError):
        World3D(np.zeros((0, 6)), np.array([[0, 0, 0, np.nan, 1]]))
