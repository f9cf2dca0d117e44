"""2-D point robot and 4-D planar arm against brute-force rasterisation references."""

from __future__ import annotations

import numpy as np
import pytest

import pfdata
from pfdata.errors import PFError
from pfdata.problems import sample_pair
from pfdata.scenes.maps import OccupancyMap, generate_blob_map, load_map_image, save_map_image


def _dense_points_free(occ: np.ndarray, P: np.ndarray) -> bool:
    """Reference: every point inside the map and on a free cell (plain numpy)."""
    h, w = occ.shape
    x, y = P[:, 0], P[:, 1]
    inside = (x >= 0) & (y >= 0) & (x < w) & (y < h)
    if not inside.all():
        return False
    return not occ[y.astype(int), x.astype(int)].any()


def _dense_segment(a: np.ndarray, b: np.ndarray, step: float = 0.01) -> np.ndarray:
    n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return a + t * (b - a)


def _arm_reference(sc, q: np.ndarray) -> bool:
    pts = sc.link_points(q)[0]
    dense = np.concatenate([_dense_segment(pts[0], pts[1]), _dense_segment(pts[1], pts[2])])
    return _dense_points_free(sc.scene.occupancy, dense)


@pytest.fixture(scope="module")
def blob_map() -> OccupancyMap:
    return generate_blob_map(7, size=128)


def test_blob_map_ratio_and_determinism():
    a, b = generate_blob_map(3), generate_blob_map(3)
    assert np.array_equal(a.occupancy, b.occupancy)
    assert a.occupancy.shape == (256, 256)
    assert 0.2 <= a.obstacle_ratio <= 0.62
    assert not np.array_equal(a.occupancy, generate_blob_map(4).occupancy)
    rec = a.to_record()
    assert np.array_equal(OccupancyMap.from_record(rec).occupancy, a.occupancy)


def test_point_is_valid_matches_lookup(blob_map):
    sc = pfdata.scenario("2d", blob_map)
    rng = np.random.default_rng(0)
    Q = rng.uniform(-5, 133, size=(20000, 2))
    ref = np.array([_dense_points_free(blob_map.occupancy, q[None]) for q in Q])
    assert np.array_equal(sc.is_valid(Q), ref)
    assert 0.05 < ref.mean() < 0.95


def test_point_edges_exact_traversal_never_misses(blob_map):
    sc = pfdata.scenario("2d", blob_map)
    rng = np.random.default_rng(1)
    A = rng.uniform(0, 128, size=(3000, 2))
    B = np.clip(A + rng.normal(0, 15, size=A.shape), 0, 127.999)
    fast = np.array([sc.edge_valid(a, b) for a, b in zip(A, B, strict=True)])
    dense = np.array(
        [_dense_points_free(blob_map.occupancy, _dense_segment(a, b, 0.002)) for a, b in zip(A, B, strict=True)]
    )
    # exact traversal flags every edge that the dense reference flags ...
    assert not np.any(fast & ~dense)
    # ... and differs only on corner clips thinner than the reference's step
    assert np.mean(fast != dense) < 0.01
    assert 0.1 < fast.mean() < 0.9
    # sampled checking at an explicit resolution agrees with the reference at that resolution
    coarse = np.array([sc.edge_valid(a, b, resolution=0.5) for a, b in zip(A[:300], B[:300], strict=True)])
    assert np.mean(coarse != dense[:300]) < 0.05


def test_arm_is_valid_matches_rasterised_links(blob_map):
    sc = pfdata.scenario("4d", blob_map)
    rng = np.random.default_rng(2)
    lo, hi = sc.bounds
    Q = rng.uniform(lo, hi, size=(4000, 4))
    fast = sc.is_valid(Q)
    ref = np.array([_arm_reference(sc, q) for q in Q])
    assert not np.any(fast & ~ref)
    assert np.mean(fast != ref) < 0.01
    assert fast.sum() > 50


def test_arm_edges_never_jump_an_obstacle(blob_map):
    sc = pfdata.scenario("4d", blob_map)
    rng = np.random.default_rng(3)
    lo, hi = sc.bounds
    Q = rng.uniform(lo, hi, size=(20000, 4))
    free = Q[sc.is_valid(Q)][:300]
    n_true = 0
    for a in free:
        b = sc.wrap(a + rng.normal(0, [4, 4, 0.3, 0.3]))
        if not sc.in_bounds(b)[0]:
            continue
        if sc.edge_valid(a, b):
            n_true += 1
            t = np.linspace(0, 1, 400)
            dense = sc.interpolate(a, b, t)
            assert all(_arm_reference(sc, q) for q in dense[::7])
            assert sc.is_valid(dense).all()
    assert n_true > 20


def test_arm_wraps_angles():
    sc = pfdata.scenario("4d", OccupancyMap(np.zeros((200, 200), bool)))
    a = np.array([100.0, 100.0, np.pi - 0.1, -np.pi + 0.05])
    b = np.array([100.0, 100.0, -np.pi + 0.1, np.pi - 0.05])
    assert sc.distance(a, b) == pytest.approx(0.3)
    mid = sc.interpolate(a, b, 0.5)
    assert abs(abs(mid[2]) - np.pi) < 1e-9
    assert sc.edge_valid(a, b)


def test_png_import_roundtrip_and_errors(tmp_path, blob_map):
    p = tmp_path / "map.png"
    save_map_image(blob_map, p)
    back = load_map_image(p)
    assert np.array_equal(back.occupancy, blob_map.occupancy)
    flipped = load_map_image(p, flip_y=True)
    assert np.array_equal(flipped.occupancy, blob_map.occupancy[::-1])
    sc = pfdata.scenario("2d", str(p))
    assert sc.bounds[1].tolist() == [128.0, 128.0]
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\nthis is not a png")
    with pytest.raises(PFError, match="cannot read scene image"):
        load_map_image(bad)
    with pytest.raises(PFError, match="not found"):
        load_map_image(tmp_path / "missing.png")


def test_check_configuration_errors(blob_map):
    sc = pfdata.scenario("2d", blob_map)
    with pytest.raises(PFError, match="outside the bounds"):
        sc.check_configuration([-3.0, 10.0], "start")
    with pytest.raises(PFError, match="must have 2 values"):
        sc.check_configuration([1.0, 2.0, 3.0], "goal")
    obstacle = np.argwhere(blob_map.occupancy)[0]
    with pytest.raises(PFError, match="in collision"):
        sc.check_configuration([obstacle[1] + 0.5, obstacle[0] + 0.5], "start")
    with pytest.raises(PFError, match="unknown scenario"):
        pfdata.scenario("3d")


@pytest.mark.parametrize("name", ["2d", "4d"])
def test_sample_pair(name, blob_map):
    sc = pfdata.scenario(name, blob_map)
    rng = np.random.default_rng(5)
    for _ in range(5):
        a, b = sample_pair(sc, rng)
        assert sc.is_valid(np.stack([a, b])).all()
        assert not sc.edge_valid(a, b)
    if name == "2d":
        labels = blob_map.free_components()
        assert labels[int(a[1]), int(a[0])] == labels[int(b[1]), int(b[0])]


def test_point_cloud_fixed_size(blob_map):
    sc = pfdata.scenario("2d", blob_map)
    pc = sc.point_cloud()
    assert pc.shape == (512, 2) and pc.dtype == np.float32
    assert sc.is_valid(pc.astype(np.float64)).sum() == 0  # all points on obstacles
    empty = pfdata.scenario("2d", OccupancyMap(np.zeros((64, 64), bool)))
    assert empty.point_cloud().shape == (512, 2)
