"""Rerun recordings of planning runs (pfbench.rrd) and replay (pfbench.replay), read back with RrdReader."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import types
from pathlib import Path

import numpy as np
import pytest

import pfdata
from pfbench import replay
from pfbench.rrd import OUTCOMES, measure_overhead, write_run_rrd
from pfdata.errors import PFError
from pfdata.view import read_rrd

RERUN = Path(sys.executable).with_name("rerun")


def verify(path: Path) -> subprocess.CompletedProcess:
    """``rerun rrd verify`` of the venv's CLI."""
    return subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60)


# ------------------------------------------------------------------ a small real planner with a trace
def tiny_rrt(
    sc,
    start,
    goal,
    budget: int,
    seed: int = 0,
    step: float | None = None,
    goal_bias: float = 0.1,
    max_draws: int = 20000,
):
    """A plain RRT (nearest by the scenario's metric, steer, check, connect to goal) recording a RunTrace.

    Stands in for pfbench's planners: same trace fields, same counters.
    """
    rng = np.random.default_rng(seed)
    lo, hi = sc.bounds
    step = step if step is not None else 0.08 * float(np.linalg.norm(hi - lo))
    nodes, parents, cost, node_time = [np.asarray(start, float)], [-1], [0.0], [0.0]
    draws, outcome, draw_nodes, draw_time, best = [], [], [], [], []
    best_cost = np.inf
    t0 = time.perf_counter()
    while len(nodes) < budget and len(draws) < max_draws:
        q = goal if rng.random() < goal_bias else sc.sample_uniform(rng, 1)[0]
        draws.append(q)
        draw_nodes.append(len(nodes))
        draw_time.append(time.perf_counter() - t0)
        if not sc.is_valid_one(q):
            outcome.append(1)
            continue
        N = np.asarray(nodes)
        d = np.atleast_1d(sc.distance(N, q))
        i = int(np.argmin(d))
        new = q if d[i] <= step else sc.interpolate(N[i], q, step / d[i])
        if not (sc.is_valid_one(new) and sc.edge_valid(N[i], new)):
            outcome.append(2)
            continue
        outcome.append(0)
        nodes.append(new)
        parents.append(i)
        cost.append(cost[i] + float(sc.distance(N[i], new)))
        node_time.append(time.perf_counter() - t0)
        j = len(nodes) - 1
        dg = float(sc.distance(new, goal))
        if cost[j] + dg < best_cost and sc.edge_valid(new, goal):
            best_cost = cost[j] + dg
            chain = [goal]
            k = j
            while k >= 0:
                chain.append(nodes[k])
                k = parents[k]
            best.append((len(nodes), len(draws), time.perf_counter() - t0, best_cost, np.asarray(chain[::-1])))
    outcome = np.asarray(outcome, np.int8)
    trace = types.SimpleNamespace(
        draws=np.asarray(draws, float).reshape(-1, sc.dof),
        outcome=outcome,
        draw_nodes=np.asarray(draw_nodes, np.int32),
        draw_time=np.asarray(draw_time, float),
        nodes=np.asarray(nodes, float),
        parents=np.asarray(parents, np.int32),
        tree=np.zeros(len(nodes), np.int8),
        node_time=np.asarray(node_time, float),
        best=best,
    )
    return types.SimpleNamespace(
        scenario=sc.name,
        planner="tiny-rrt",
        seed=seed,
        success=bool(best),
        nodes=len(nodes),
        samples=len(draws),
        invalid_obstacles=int((outcome == 1).sum()),
        invalid_connections=int((outcome == 2).sum()),
        final_cost=float(best_cost),
        wall_time_s=time.perf_counter() - t0,
        path=best[-1][4] if best else np.zeros((0, sc.dof)),
        trace=trace,
        meta={"planner": "tiny-rrt", "sampler": "uniform", "seed": seed},
        start=np.asarray(start, float),
        goal=np.asarray(goal, float),
    )


def _pair(sc, seed=0):
    from pfdata.problems import sample_pair

    return sample_pair(sc, np.random.default_rng(seed))


def _sorted_by(entity: dict, key: str, col: str) -> list:
    order = np.argsort(np.asarray(entity["columns"][key]), kind="stable")
    vals = entity["columns"][col]
    return [vals[i] for i in order]


def check_recording(path: Path, res) -> dict:
    """The recording agrees with the run: counts by outcome, nodes, edges, final best cost."""
    assert verify(path).returncode == 0, verify(path).stderr
    e = read_rrd(path)
    samples = e["/world/samples"]
    assert samples["rows"] == res.samples
    assert {"samples", "nodes", "time"} <= samples["timelines"]
    cls = np.array(
        [c[0] for c in samples["columns"]["Points2D:class_ids" if res.scenario != "6d" else "Points3D:class_ids"]]
    )
    assert (cls == 1).sum() == res.invalid_obstacles
    assert (cls == 2).sum() == res.invalid_connections
    assert (cls == 0).sum() == res.nodes - 1  # every node but the root came from a draw
    assert e["/world/tree/nodes"]["rows"] == res.nodes
    assert e["/world/tree/edges"]["rows"] == res.nodes - 1
    assert e["/metrics/samples"]["rows"] == res.samples
    inv = _sorted_by(e["/metrics/invalid_obstacles"], "samples", "Scalars:scalars")
    assert inv[-1] == [float(res.invalid_obstacles)]
    best = _sorted_by(e["/metrics/best_cost"], "samples", "Scalars:scalars")
    assert best[-1][0] == pytest.approx(res.final_cost, rel=1e-12)
    assert e["/world/best_path"]["rows"] == len(res.trace.best)
    meta = e["/run/meta"]["columns"]
    assert meta["planner"] == [["tiny-rrt"]] and meta["sampler"] == [["uniform"]] and meta["seed"] == [[res.seed]]
    assert "rerun-sdk" in meta["versions"][0][0]
    assert e["/run/result"]["columns"]["samples"] == [[res.samples]]
    assert e.get("/world/scene", e.get("/world/scene/boxes"))["static"]
    return e


@pytest.fixture(scope="module")
def run2d():
    sc = pfdata.scenario("2d", seed=3)
    s, g = _pair(sc, 3)
    return sc, tiny_rrt(sc, s, g, budget=300, seed=1)


def test_2d_run_recording_matches_the_run(tmp_path, run2d):
    sc, res = run2d
    assert res.success and res.invalid_obstacles > 0 and res.invalid_connections > 0
    path = write_run_rrd(tmp_path / "runs" / "r0.rrd", sc, res)
    assert path == tmp_path / "runs" / "r0.rrd"
    assert [p.name for p in path.parent.iterdir()] == ["r0.rrd"]  # no temp file left
    e = check_recording(path, res)
    pos = _sorted_by(e["/world/samples"], "samples", "Points2D:positions")
    np.testing.assert_allclose(np.array([p[0] for p in pos]), res.trace.draws, rtol=1e-6)
    assert e["/world/start"]["columns"]["Points2D:positions"][0][0] == pytest.approx(list(res.start))
    assert e["/world/scene"]["columns"]["Image:format"]


def test_4d_run_logs_base_positions_and_arm(tmp_path):
    from pfdata.scenes.maps import generate_blob_map

    sc = pfdata.scenario("4d", scene=generate_blob_map(2, size=128, ratio_range=(0.08, 0.1)))
    s, g = _pair(sc, 2)
    res = tiny_rrt(sc, s, g, budget=300, seed=2, step=5.0, goal_bias=0.2)
    assert res.success
    e = check_recording(write_run_rrd(tmp_path / "r4.rrd", sc, res), res)
    pos = _sorted_by(e["/world/samples"], "samples", "Points2D:positions")
    np.testing.assert_allclose(np.array([p[0] for p in pos]), res.trace.draws[:, :2], rtol=1e-6)
    assert e["/world/best_arm"]["rows"] == len(res.trace.best)
    strips = e["/world/best_arm"]["columns"]["LineStrips2D:strips"][0]
    assert len(strips) > len(res.path) and len(strips[0]) == 3  # arms along the path: base, elbow, tip


def test_run_without_solution_logs_no_best_cost(tmp_path, run2d):
    sc, res = run2d
    trace = types.SimpleNamespace(**{**vars(res.trace), "best": []})
    path = write_run_rrd(tmp_path / "none.rrd", sc, types.SimpleNamespace(**{**vars(res), "trace": trace}))
    assert verify(path).returncode == 0
    e = read_rrd(path)
    assert e["/world/samples"]["rows"] == res.samples
    assert "/metrics/best_cost" not in e and "/world/best_path" not in e


def test_6d_run_logs_end_effector_and_posed_meshes(tmp_path):
    sc = pfdata.scenario("6d", seed=0)
    rng = np.random.default_rng(0)
    Q = sc.sample_uniform(rng, 400)
    Q = Q[sc.is_valid(Q)]
    res = tiny_rrt(sc, Q[0], Q[1], budget=60, seed=0, goal_bias=0.3)
    assert res.success
    path = write_run_rrd(tmp_path / "r6.rrd", sc, res)
    e = check_recording(path, res)
    pos = _sorted_by(e["/world/samples"], "samples", "Points3D:positions")
    ee = sc.end_effector(res.trace.draws)
    np.testing.assert_allclose(np.array([p[0] for p in pos]), ee, rtol=1e-5, atol=1e-6)
    meshes = [k for k in e if k.startswith("/world/robot/link_")]
    assert meshes and all("Mesh3D:vertex_positions" in e[k]["columns"] for k in meshes)
    steps = e[meshes[0]]["rows"]
    assert steps >= len(res.path) and "path_step" in e[meshes[0]]["timelines"]
    assert "/world/scene/boxes" in e


def test_bad_input_is_a_one_line_error(tmp_path, run2d):
    sc, res = run2d
    with pytest.raises(PFError, match="no trace"):
        write_run_rrd(tmp_path / "a.rrd", sc, types.SimpleNamespace(trace=None))
    broken = types.SimpleNamespace(**{**vars(res.trace), "outcome": res.trace.outcome[:-1]})
    with pytest.raises(PFError, match="outcome"):
        write_run_rrd(tmp_path / "a.rrd", sc, types.SimpleNamespace(**{**vars(res), "trace": broken}))
    with pytest.raises(PFError, match=".rrd"):
        write_run_rrd(tmp_path / "a.txt", sc, res)
    assert not list(tmp_path.iterdir())


def test_outcome_palette_covers_the_trace_codes():
    assert sorted(OUTCOMES) == [0, 1, 2, 3]
    assert len({c for _, c in OUTCOMES.values()}) == 4


def test_measure_overhead_reports_the_write_time(tmp_path, run2d):
    sc, res = run2d
    m = measure_overhead(sc, res, tmp_path, repeats=1)
    assert m["rrd_write_s"] > 0 and m["rrd_bytes"] > 0
    assert m["rrd_overhead"] == pytest.approx(m["rrd_write_s"] / res.wall_time_s)
    assert not list(tmp_path.iterdir())


def test_killed_writer_leaves_no_rrd_or_one_that_verifies(tmp_path):
    """SIGKILL a process writing recordings one after another: every ``*.rrd`` there verifies."""
    script = textwrap.dedent(
        f"""
        import sys, types, numpy as np, pfdata
        from pfbench.rrd import write_run_rrd
        sc = pfdata.scenario("2d", seed=1)
        rng = np.random.default_rng(0)
        S, V = 8000, 4000
        tr = types.SimpleNamespace(draws=sc.sample_uniform(rng, S), outcome=rng.integers(0, 4, S).astype(np.int8),
            draw_nodes=np.sort(rng.integers(1, V, S)), draw_time=np.linspace(0, 1, S), nodes=sc.sample_uniform(rng, V),
            parents=np.concatenate([[-1], rng.integers(0, np.arange(1, V))]), tree=np.zeros(V, np.int8),
            node_time=np.linspace(0, 1, V), best=[])
        res = types.SimpleNamespace(trace=tr, samples=S, nodes=V, meta={{}})
        for i in range(10000):
            print("writing", i, flush=True)
            write_run_rrd(r"{tmp_path}/run_%05d.rrd" % i, sc, res)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "writing 0"
        assert proc.stdout.readline().strip() == "writing 1"  # one recording done, the next one under way
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    rrds = sorted(tmp_path.glob("*.rrd"))
    assert rrds, "at least the first recording was complete"
    for p in rrds:
        assert verify(p).returncode == 0, p
    leftovers = [p for p in tmp_path.iterdir() if p.suffix != ".rrd"]
    assert all(p.name.startswith(".tmp-") for p in leftovers)


# ------------------------------------------------------------------ replay
def test_replay_runs_the_rerun_viewer_on_the_file(tmp_path, run2d, monkeypatch):
    sc, res = run2d
    path = write_run_rrd(tmp_path / "r.rrd", sc, res)
    cmd = replay.viewer_command(path)
    assert Path(cmd[0]).name == "rerun" and cmd[-1] == str(path.resolve())
    assert shutil.which(cmd[0]) or Path(cmd[0]).is_file()
    seen = {}

    def fake_run(argv, check=False):
        seen["argv"] = argv
        return subprocess.CompletedProcess(argv, 0)

    monkeypatch.setattr(replay.subprocess, "run", fake_run)
    assert replay.main(types.SimpleNamespace(file=str(path))) == 0
    assert seen["argv"] == cmd


@pytest.mark.parametrize("kind", ["missing", "directory", "not_rrd", "wrong_suffix"])
def test_replay_rejects_bad_files(tmp_path, kind):
    if kind == "missing":
        p = tmp_path / "nope.rrd"
    elif kind == "directory":
        p = tmp_path / "d.rrd"
        p.mkdir()
    elif kind == "not_rrd":
        p = tmp_path / "fake.rrd"
        p.write_bytes(b"hello, not a recording")
    else:
        p = tmp_path / "x.txt"
        p.write_bytes(b"RRF2")
    with pytest.raises(PFError):
        replay.main(types.SimpleNamespace(file=str(p)))


@pytest.mark.parametrize("planner", ["rrtstar", "birrtstar"])
def test_real_planner_run_recording(tmp_path, planner):
    """A real pfbench planner run with its trace, logged and read back against its result row."""
    from pfbench.planners import run_planner

    sc = pfdata.scenario("2d", seed=4)
    s, g = _pair(sc, 4)
    res = run_planner(planner, sc, s, g, budget=2000, seed=1, trace=True)
    path = write_run_rrd(tmp_path / f"{planner}.rrd", sc, res, meta={"run_id": "x1"}, start=s, goal=g)
    assert verify(path).returncode == 0
    e = read_rrd(path)
    cls = np.array([c[0] for c in e["/world/samples"]["columns"]["Points2D:class_ids"]])
    assert len(cls) == e["/world/samples"]["rows"] == res.samples
    assert (cls == 1).sum() == res.invalid_obstacles and (cls == 2).sum() == res.invalid_connections
    assert e["/world/tree/nodes"]["rows"] == res.nodes
    roots = int((res.trace.parents < 0).sum())
    assert e["/world/tree/edges"]["rows"] == res.nodes - roots
    assert res.success
    best = _sorted_by(e["/metrics/best_cost"], "samples", "Scalars:scalars")
    assert best[-1][0] == pytest.approx(res.final_cost, rel=1e-9)
    meta = e["/run/meta"]["columns"]
    assert meta["planner"] == [[planner]] and meta["run_id"] == [["x1"]] and meta["seed"] == [[1]]
    tree_colors = {tuple(c) for c in e["/world/tree/nodes"]["columns"]["Points2D:colors"]}
    assert len(tree_colors) == (2 if planner == "birrtstar" else 1)
