"""Baselines: the CVAE sampler (Ichter et al. 2018) and MPNet (Qureshi et al. 2019).

Each is trained for a few epochs on tiny data and plans easy 2-D scenes through pfbench; the
CVAE through ``rrtstar-cvae`` & co., MPNet through the ``mpnet`` planner, whose RRT* fall-back is
forced with an untrained network on a scene it cannot solve. The CLI test trains both on a tiny
``pfdata generate`` dataset with ``pfmodels train --arch``.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import torch

import pfdata
import pfmodels
from pfbench import parse_planner, run_planner
from pfbench.trace import EXTENDED, INVALID_CONNECTION, INVALID_OBSTACLE, OTHER
from pfdata.errors import PFError
from pfdata.ompl_bridge import path_length, path_valid
from pfdata.problems import sample_pair
from pfdata.scenes.maps import OccupancyMap
from pfmodels.condition import scenario_cloud
from pfmodels.data import scenario_meta
from pfmodels.synthetic import straight_line_data
from pfmodels.train import train

torch.set_num_threads(1)

CVAE_HP = {"hidden": 128}
MPNET_HP = {"pnet_widths": [256, 256, 128, 64], "cae_widths": [256, 128]}


def trained(tmp_path_factory, arch: str, hp: dict, epochs: int):
    data = straight_line_data("2d", scenes=6, pairs=10, steps=20, seed=0)
    out = tmp_path_factory.mktemp(arch)
    summary = train(data, out, arch=arch, hparams=hp, epochs=epochs, batch_size=64, progress=False, log=lambda s: None)
    metrics = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    return pfmodels.load(out), out, data, summary, metrics


@pytest.fixture(scope="module")
def cvae(tmp_path_factory):
    return trained(tmp_path_factory, "cvae", CVAE_HP, epochs=12)


@pytest.fixture(scope="module")
def mpnet(tmp_path_factory):
    return trained(tmp_path_factory, "mpnet", MPNET_HP, epochs=6)


def easy_scene() -> OccupancyMap:
    """A 256 × 256 map with two small blocks."""
    occ = np.zeros((256, 256), dtype=bool)
    occ[40:80, 150:190] = True
    occ[170:200, 60:100] = True
    return OccupancyMap(occ)


def wall_scene() -> OccupancyMap:
    """A thick wall over the middle of the map with a gap at the bottom: the straight way and
    the centre of the map (where an untrained network's predictions land) are blocked."""
    occ = np.zeros((256, 256), dtype=bool)
    occ[:215, 80:176] = True
    return OccupancyMap(occ)


def check_run(sc, res, start, goal, roots: int) -> None:
    """A valid path from start to goal and the counters of pfbench's planners."""
    assert res.success, res.row()
    assert path_valid(sc, res.path)
    np.testing.assert_allclose(res.path[0], start, atol=1e-9)
    np.testing.assert_allclose(res.path[-1], goal, atol=1e-9)
    assert math.isclose(res.final_cost, path_length(sc, res.path))
    assert res.final_cost >= sc.distance(start, goal) - 1e-9
    assert res.samples == (res.nodes - roots) + res.invalid_obstacles + res.invalid_connections + res.other_samples
    last = res.curve[-1]
    for k in ("nodes", "samples", "invalid_obstacles", "invalid_connections"):
        assert last[k] == getattr(res, k)
    assert [r["nodes"] for r in res.curve] == sorted(r["nodes"] for r in res.curve)
    assert all(r["nodes"] % 25 == 0 for r in res.curve[:-1])
    assert 0 <= res.first_solution_samples <= res.samples
    assert res.first_solution_cost >= res.final_cost - 1e-9


# ----------------------------------------------------------------------- CVAE
@pytest.mark.parametrize("base", ["rrtstar", "birrtstar", "informedrrtstar"])
def test_cvae_trains_and_plans(cvae, base):
    model, _, data, summary, metrics = cvae
    assert model.config["arch"] == "cvae"
    assert summary["best_val_nll"] < metrics[0]["val_nll"]  # the negative ELBO went down
    sc = pfdata.scenario("2d", scene=easy_scene())
    start, goal = np.array([20.0, 20.0]), np.array([230.0, 235.0])
    res = run_planner(f"{base}-cvae", sc, start, goal, budget=600, seed=2, model=model)
    assert res.nodes == 600 and res.meta["sampler"] == "cvae"
    check_run(sc, res, start, goal, roots=2 if base == "birrtstar" else 1)
    assert abs(res.uniform_share - 0.1) < 0.05


def test_cvae_learned_something(cvae):
    """On an unseen scene, decoded samples lie nearer the query's straight line than uniform ones."""
    model, _, data, _, _ = cvae
    rows = data.split("test")
    sc = data.scenario(int(rows["scene"][0]))
    a, b = rows["start"][0].double().numpy(), rows["goal"][0].double().numpy()

    def dist_to_segment(Q):
        t = np.clip((Q - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        return np.linalg.norm(a + t[:, None] * (b - a) - Q, axis=1).mean()

    Q = model.sampler(sc, a, b, seed=0).draw(4000)
    U = sc.sample_uniform(np.random.default_rng(0), 4000)
    assert dist_to_segment(Q) < 0.6 * dist_to_segment(U)  # ~0.35 when trained


def test_cvae_save_load_identical_samples(cvae, tmp_path):
    model, _, data, _, _ = cvae
    sc = data.scenario(0)
    rows = data.split("train")
    a, b = rows["start"][0].double().numpy(), rows["goal"][0].double().numpy()
    model.save(tmp_path / "m")
    again = pfmodels.load(tmp_path / "m")
    assert json.loads((tmp_path / "m" / "config.json").read_text())["arch"] == "cvae"
    assert "conditional VAE" in (tmp_path / "m" / "README.md").read_text()
    for cond in ("all", "init", "goal", "none"):
        x = model.sampler(sc, a, b, condition=cond, seed=7).draw(300)
        y = again.sampler(sc, a, b, condition=cond, seed=7).draw(300)
        np.testing.assert_array_equal(x, y)
    z = again.sampler(sc, a, b, seed=8).draw(300)
    assert not np.array_equal(z, y)


def test_cvae_bounds_angles_and_errors():
    """4-D (two continuous joints): draws stay inside the bounds even from a saturated decoder."""
    sc = pfdata.scenario("4d", seed=3)
    model = pfmodels.build(pfmodels.make_config("cvae", scenario_meta(sc), {"hidden": 32}))
    model.eval()
    with torch.no_grad():
        model.decoder.out.weight.mul_(1e4)  # outputs far outside any sigmoid's soft range
    start, goal = sample_pair(sc, np.random.default_rng(0))
    for cond in ("all", "init", "goal", "none"):
        s = model.sampler(sc, start, goal, condition=cond, seed=1)
        Q = s.draw(2000)
        assert Q.shape == (2000, 4) and np.isfinite(Q).all()
        assert sc.in_bounds(Q).all()
        assert (Q[:, 2:] >= -np.pi).all() and (Q[:, 2:] < np.pi).all()
    with pytest.raises(PFError, match="needs a goal"):
        model.sampler(sc, start, None, condition="all")
    with pytest.raises(PFError, match="cannot sample"):
        model.sampler(pfdata.scenario("2d", seed=3), start[:2], goal[:2])
    with pytest.raises(PFError, match="unknown hyper-parameter"):
        pfmodels.make_config("cvae", scenario_meta(sc), {"blocks": 3})
    # training rows of a 4-D model: NLL finite, with gradients
    n = 16
    batch = {
        "q": torch.as_tensor(sc.sample_uniform(np.random.default_rng(1), n), dtype=torch.float32),
        "start": torch.as_tensor(np.repeat(start[None], n, 0), dtype=torch.float32),
        "goal": torch.as_tensor(np.repeat(goal[None], n, 0), dtype=torch.float32),
        "scene": torch.zeros(n, dtype=torch.int64),
    }
    clouds = torch.as_tensor(scenario_cloud(sc))[None]
    fresh = pfmodels.build(pfmodels.make_config("cvae", scenario_meta(sc), {"hidden": 32}))
    loss = fresh.loss(batch, clouds, torch.Generator().manual_seed(0))
    assert loss.shape == (n,) and torch.isfinite(loss).all()
    loss.mean().backward()
    assert all(p.grad is not None for p in fresh.decoder.parameters())
    fresh.eval()
    a, b = fresh.nll(batch, clouds, "all"), fresh.nll(batch, clouds, "all")
    torch.testing.assert_close(a, b)  # a fixed-seed ELBO estimate


# ---------------------------------------------------------------------- MPNet
def test_mpnet_training_rows_pair_consecutive_steps():
    data = straight_line_data("2d", scenes=2, pairs=3, steps=5, seed=1, split_sizes=(2, 0))
    model = pfmodels.build(pfmodels.make_config("mpnet", data.meta, {}))
    t = data.split("train")
    rows = model.prepare_split(t)
    n_pairs = 6 * 4  # 6 problems, 5 steps each
    assert rows["q"].shape[0] == 2 * n_pairs
    # forward: current = step k, next = step k+1 of the same problem, target = the goal
    np.testing.assert_array_equal(rows["current"][:4].numpy(), t["q"][:4].numpy())
    np.testing.assert_array_equal(rows["q"][:4].numpy(), t["q"][1:5].numpy())
    np.testing.assert_array_equal(rows["goal"][:4].numpy(), t["goal"][:4].numpy())
    assert not torch.equal(rows["current"][4], t["q"][4])  # no pair across problems
    # backward: towards the start
    np.testing.assert_array_equal(rows["q"][n_pairs : n_pairs + 4].numpy(), t["q"][:4].numpy())
    np.testing.assert_array_equal(rows["goal"][n_pairs : n_pairs + 4].numpy(), t["start"][:4].numpy())


def test_mpnet_trains_and_plans_neurally(mpnet):
    model, _, data, summary, metrics = mpnet
    assert model.config["arch"] == "mpnet"
    assert summary["best_val_nll"] < metrics[0]["val_nll"]
    sc = pfdata.scenario("2d", scene=easy_scene())
    rng = np.random.default_rng(5)
    for i in range(3):
        start, goal = sample_pair(sc, rng)
        res = run_planner("mpnet", sc, start, goal, budget=1500, seed=i, model=model)
        check_run(sc, res, start, goal, roots=2)
        assert res.meta["planner"] == "mpnet" and res.meta["roots"] == 2
        # solved by the network alone (an untrained one needs the fall-back on 2 of these 3
        # pairs), with a near-straight path, long before the node budget
        assert res.meta["neural_success"] and res.meta["fallback"] == "none", res.meta
        assert 0 < res.meta["network_proposals"] == res.samples and res.nodes < 1500
        assert res.stop_reason == "planner" and res.row()["stop_reason"] == "planner"
        assert res.final_cost < 1.7 * sc.distance(start, goal)
        assert res.first_solution_cost == res.final_cost


def test_mpnet_same_seed_same_run_and_save_load(mpnet, tmp_path):
    model, _, data, _, _ = mpnet
    sc = data.scenario(5)  # unseen scene
    start, goal = sample_pair(sc, np.random.default_rng(11))
    a = run_planner("mpnet", sc, start, goal, budget=1200, seed=4, model=model)
    model.save(tmp_path / "m")
    again = pfmodels.load(tmp_path / "m")
    assert "MPNet" in (tmp_path / "m" / "README.md").read_text()
    b = run_planner("mpnet", sc, start, goal, budget=1200, seed=4, model=again)
    for k in ("samples", "nodes", "invalid_obstacles", "invalid_connections", "final_cost"):
        assert getattr(a, k) == getattr(b, k), k
    assert a.meta["fallback"] == b.meta["fallback"]
    np.testing.assert_array_equal(a.path, b.path)
    # dropout is on at planning time: predictions vary, reproducibly for a seed
    p1, p2 = model.planner_net(sc, seed=1), again.planner_net(sc, seed=1)
    x = np.array([p1.next(start, goal) for _ in range(5)])
    y = np.array([p2.next(start, goal) for _ in range(5)])
    np.testing.assert_array_equal(x, y)
    assert len({tuple(r) for r in x}) > 1
    assert sc.in_bounds(x).all()
    # the planner's NumPy step is the network: without dropout it equals the torch forward pass
    det = model.planner_net(sc, use_dropout=False)
    cur = np.stack([start, goal, 0.5 * (start + goal)])
    tgt = np.stack([goal, start, goal])
    mine = np.array([det.next(c, g) for c, g in zip(cur, tgt, strict=True)])
    batch = {
        "current": torch.as_tensor(cur, dtype=torch.float32),
        "goal": torch.as_tensor(tgt, dtype=torch.float32),
    }
    with torch.no_grad():
        z = model.cae.encode(torch.as_tensor(scenario_cloud(sc)))
        ref = model._predict(batch, z.expand(3, -1), None, False).double().numpy()
    np.testing.assert_allclose(mine, ref, rtol=0, atol=1e-3)
    assert not np.allclose(mine[0], mine[1], atol=1e-2)  # the prediction depends on (current, goal)


def test_mpnet_untrained_network_falls_back_to_rrtstar():
    sc = pfdata.scenario("2d", scene=wall_scene())
    model = pfmodels.build(pfmodels.make_config("mpnet", scenario_meta(sc), MPNET_HP))
    model.eval()
    start, goal = np.array([30.0, 40.0]), np.array([226.0, 40.0])
    res = run_planner("mpnet", sc, start, goal, budget=1500, seed=0, model=model, trace=True)
    assert not res.meta["neural_success"]
    assert res.meta["fallback"] == "rrtstar"
    assert res.meta["roots"] == 3  # start, goal, and the fall-back tree's root
    assert res.meta["network_proposals"] > 0 and res.meta["fallback_samples"] > 0
    assert res.samples == res.meta["network_proposals"] + res.meta["fallback_samples"]
    assert res.nodes == 1500 and res.stop_reason == "budget"  # the fall-back runs to the node budget, like rrtstar
    check_run(sc, res, start, goal, roots=3)
    assert res.path[:, 1].max() > 215  # around the wall, through the gap
    tr = res.trace
    counts = np.bincount(tr.outcome, minlength=4)
    assert tr.draws.shape == (res.samples, 2)
    assert counts[EXTENDED] == res.nodes - 3
    assert counts[INVALID_OBSTACLE] == res.invalid_obstacles
    assert counts[INVALID_CONNECTION] == res.invalid_connections
    assert counts[OTHER] == res.other_samples
    assert not sc.is_valid(tr.draws[tr.outcome == INVALID_OBSTACLE]).any()
    assert tr.nodes.shape == (res.nodes, 2)
    for i in np.flatnonzero(tr.parents >= 0):  # every node joined its parent by a free edge
        assert tr.parents[i] < i and sc.edge_valid(tr.nodes[tr.parents[i]], tr.nodes[i])
    fallback_root = int(np.flatnonzero((tr.parents < 0) & np.all(tr.nodes == start, axis=1))[1])
    np.testing.assert_allclose(tr.nodes[fallback_root], start)
    assert (tr.parents[fallback_root + 1 :] >= fallback_root).all()


def test_mpnet_segment_fallback_replans_only_the_gap():
    """A start-goal chain whose one segment crosses the wall: RRT* plans only that segment."""
    from pfbench.mpnet import MPNetPlanner, _Recorder

    sc = pfdata.scenario("2d", scene=wall_scene())
    model = pfmodels.build(pfmodels.make_config("mpnet", scenario_meta(sc), MPNET_HP))
    start, mid, goal = np.array([30.0, 40.0]), np.array([40.0, 100.0]), np.array([226.0, 40.0])
    rec = _Recorder(2)
    rec.root(start, 0)
    rec.root(goal, 1)
    pl = MPNetPlanner(sc, model.planner_net(sc), rec, budget=2000, seed=0, range_=10.0, time_limit=60.0)
    out = pl.fallback_segments([start, mid, goal])
    assert out is not None and pl.feasible(out)
    np.testing.assert_allclose(out[0], start)
    np.testing.assert_allclose(out[-1], goal)
    assert rec.nodes == 2 + (2000 - 2) // 2  # one segment: half of the remaining budget (root included)
    assert math.isinf(rec.best_cost)  # a segment's cost is not a solution
    rec.finish()
    assert rec.samples == rec.nodes - rec.roots + rec.invalid_obstacles + rec.invalid_connections + rec.other


def test_mpnet_planner_errors_and_registration(cvae):
    sc = pfdata.scenario("2d", scene=easy_scene())
    start, goal = np.array([20.0, 20.0]), np.array([230.0, 235.0])
    with pytest.raises(PFError, match="needs an mpnet model"):
        run_planner("mpnet", sc, start, goal, budget=100)
    with pytest.raises(PFError, match="got a cvae model"):
        run_planner("mpnet", sc, start, goal, budget=100, model=cvae[0])
    mp = pfmodels.build(pfmodels.make_config("mpnet", scenario_meta(sc), MPNET_HP))
    with pytest.raises(PFError, match="in collision"):
        run_planner("mpnet", sc, np.array([170.0, 60.0]), goal, budget=100, model=mp)
    with pytest.raises(PFError, match="not a sampler"):
        mp.sampler(sc, start, goal)
    with pytest.raises(PFError, match="needs a cvae model"):
        run_planner("rrtstar-cvae", sc, start, goal, budget=100, model=mp)
    # `mpnet` is known as soon as pfbench.planners is imported (lazy registration)
    code = (
        "from pfbench.planners import parse_planner, needs_model; "
        "print(parse_planner('mpnet'), needs_model('mpnet'), parse_planner('informedrrtstar-cvae'))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.split() == ["('mpnet',", "'own')", "True", "('informedrrtstar',", "'cvae')"]
    with pytest.raises(PFError, match="mpnet"):
        parse_planner("mpnett")


# ------------------------------------------------------------------------ CLI
def test_cli_trains_cvae_and_mpnet_on_a_generated_dataset(tmp_path):
    from pfdata.cli import main as pfdata_main
    from pfmodels.cli import main as pfmodels_main

    ds = tmp_path / "ds"
    gen = ["generate", "--scenario", "2d", "--maps", "3", "--pairs", "4", "--seed", "5"]
    assert pfdata_main([*gen, "--expert-iters", "200", "--no-progress", "--out", str(ds), "--workers", "1"]) == 0
    problems = pfdata.load(ds).problems("test").to_pylist()
    dset = pfdata.load(ds)
    for arch, hp, planner in (("cvae", ["hidden=64"], "rrtstar-cvae"), ("mpnet", ["pnet_widths=[64,64]"], "mpnet")):
        out = tmp_path / arch
        args = ["train", "--data", str(ds), "--arch", arch, "--out", str(out), "--epochs", "2", "--no-progress"]
        assert pfmodels_main([*args, "--batch-size", "64", "--hp", *hp]) == 0
        cfg = json.loads((out / "config.json").read_text())
        assert cfg["arch"] == arch and cfg["training"]["epochs"] == 2
        assert f"PlannerFlows {arch}" in (out / "README.md").read_text()
        model = pfmodels.load(out)
        p = problems[0]
        sc = dset.scenario(p["scene_id"])
        start, goal = np.array(p["start"]), np.array(p["goal"])
        res = run_planner(planner, sc, start, goal, budget=800, seed=0, model=model)
        assert res.success and path_valid(sc, res.path)
    assert pfmodels_main(["train", "--data", str(ds), "--arch", "nosuch", "--out", str(tmp_path / "x")]) == 2
