"""The ``pfbench`` command line: run (resumable), report, flow runs with recordings, demo, perf keys, bad inputs."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image
from safetensors.torch import load_file, save_file

from pfbench import cli

PFBENCH = str(Path(sys.executable).with_name("pfbench"))
CONTRACT_COLUMNS = [
    "scenario",
    "scene",
    "pair",
    "repeat",
    "planner",
    "seed",
    "success",
    "nodes",
    "samples",
    "invalid_obstacles",
    "invalid_connections",
    "first_solution_time_s",
    "first_solution_cost",
    "first_solution_samples",
    "final_cost",
    "wall_time_s",
    "sampling_time_s",
]
CURVE_COLUMNS = ["run_id", "nodes", "time_s", "samples", "invalid_obstacles", "invalid_connections", "best_cost"]
COUNTERS = ("nodes", "samples", "invalid_obstacles", "invalid_connections")
UNIFORM = ["rrtstar", "birrtstar", "informedrrtstar"]


def pfbench(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run([PFBENCH, *args], capture_output=True, text=True, timeout=timeout, env=env)


def one_line_error(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("error: "), stderr
    return lines[0]


def fails(capsys, *argv: str) -> str:
    """Run ``pfbench argv`` in-process: exit code 2 and one ``error:`` line on stderr."""
    rc = cli.main(list(argv))
    err = capsys.readouterr().err
    assert rc == 2
    return one_line_error(err)


def results(out: Path) -> list[dict]:
    return pq.read_table(out / "results.parquet").to_pylist()


def check_curves(out: Path, rows: list[dict]) -> None:
    curves = pq.read_table(out / "curves.parquet")
    assert curves.column_names[: len(CURVE_COLUMNS)] == CURVE_COLUMNS
    by_run: dict[str, list[dict]] = {}
    for c in curves.to_pylist():
        by_run.setdefault(c["run_id"], []).append(c)
    assert set(by_run) == {r["run_id"] for r in rows}
    for r in rows:
        cs = by_run[r["run_id"]]
        nodes = [c["nodes"] for c in cs]
        assert nodes == sorted(nodes) and all(n % 25 == 0 for n in nodes[:-1])
        for k in COUNTERS:
            assert cs[-1][k] == r[k], (r["run_id"], k)
        assert cs[-1]["best_cost"] == pytest.approx(r["final_cost"], rel=1e-6)


def check_png(path: Path) -> None:
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as im:
        assert im.size[0] > 400 and im.size[1] > 200


@pytest.fixture(scope="module")
def tiny_flow(tmp_path_factory) -> Path:
    """A real (untrained, tiny) 2-D flow model saved as a model folder."""
    import pfdata
    import pfmodels
    from pfmodels.data import scenario_meta
    from pfmodels.io import save_model

    sc = pfdata.scenario("2d", seed=0)
    config = pfmodels.make_config("flow", scenario_meta(sc), {"blocks": 2, "hidden": 16, "encoder_widths": [16, 32]})
    model = pfmodels.build(config)
    model.eval()
    return save_model(model, tmp_path_factory.mktemp("model") / "flow2d")


# ------------------------------------------------------------------ run, resume, report
def test_run_resume_report(tmp_path, capsys):
    out = tmp_path / "bench"
    args = ["run", "--scenario", "2d", "--envs", "1", "--pairs", "1", "--repeats", "1", "--budget", "300"]
    args += ["--planners", ",".join(UNIFORM), "--out", str(out), "--workers", "1"]
    p = pfbench(*args)
    assert p.returncode == 0, p.stderr
    assert "0 of 3 runs already done, 3 to run" in p.stdout
    assert all(f"[{i}/3] 2d-s000-p00-r00-" in p.stdout for i in (1, 2, 3))
    assert "## Table 1" in p.stdout

    rows = results(out)
    cols = pq.read_table(out / "results.parquet").column_names
    assert all(c in cols for c in CONTRACT_COLUMNS)
    assert sorted(r["planner"] for r in rows) == sorted(UNIFORM)
    assert len({r["seed"] for r in rows}) == 1  # every planner gets the same run seed
    for r in rows:
        assert r["scenario"] == "2d" and r["scene"] == 0 and r["pair"] == 0 and r["repeat"] == 0
        assert r["nodes"] == 300
        roots = 2 if r["planner"] == "birrtstar" else 1
        assert (
            r["samples"] == r["nodes"] - roots + r["invalid_obstacles"] + r["invalid_connections"] + r["other_samples"]
        )
        assert r["success"] == math.isfinite(r["final_cost"])
        assert r["wall_time_s"] > 0 and 0 <= r["sampling_time_s"] <= r["wall_time_s"]
    check_curves(out, rows)

    table = (out / "table.md").read_text()
    for name in UNIFORM:
        assert f"(`{name}`)" in table
    assert "Learned vs uniform" not in table  # no learned planner ran
    for r in rows:  # Table 1 shows each planner's samples
        assert f"{r['samples']:,} (n=1)" in table
    check_png(out / "fig_2d.png")
    settings = json.loads((out / "benchmark.json").read_text())
    assert settings["budget"] == 300 and settings["scenario"] == "2d" and settings["command"].startswith("pfbench run")

    # resume: nothing runs again, the rows stay as they were
    stamps = {f.name: f.stat().st_mtime_ns for f in (out / "rows").iterdir()}
    assert cli.main(args) == 0
    printed = capsys.readouterr().out
    assert "3 of 3 runs already done, 0 to run" in printed
    assert "[1/" not in printed
    assert {f.name: f.stat().st_mtime_ns for f in (out / "rows").iterdir()} == stamps
    assert json.dumps(results(out)) == json.dumps(rows)  # (NaN-safe comparison)

    # report rewrites the table and figures from the parquet files
    (out / "table.md").unlink()
    (out / "fig_2d.png").unlink()
    assert cli.main(["report", str(out)]) == 0
    assert capsys.readouterr().out.startswith(table)
    assert (out / "table.md").read_text() == table
    check_png(out / "fig_2d.png")

    # resuming with another budget or seed into the same directory is refused
    other = list(args)
    other[other.index("--budget") + 1] = "400"
    assert "budget = 300, not 400" in fails(capsys, *other)
    other[other.index("--budget") + 1] = "300"
    other[other.index("--planners") + 1] = "rrtstar"
    assert "seed = 0, not 5" in fails(capsys, *other, "--seed", "5")
    assert {f.name: f.stat().st_mtime_ns for f in (out / "rows").iterdir()} == stamps


def test_run_flow_with_recordings(tmp_path, capsys, tiny_flow):
    out = tmp_path / "flow"
    p = pfbench(
        "run",
        "--scenario",
        "2d",
        "--envs",
        "1",
        "--pairs",
        "1",
        "--repeats",
        "1",
        "--budget",
        "300",
        "--planners",
        "rrtstar,rrtstar-flow",
        "--model",
        str(tiny_flow),
        "--out",
        str(out),
        "--workers",
        "1",
        "--rrd",
        "--seed",
        "3",
    )
    assert p.returncode == 0, p.stderr
    rows = {r["planner"]: r for r in results(out)}
    assert set(rows) == {"rrtstar", "rrtstar-flow"}
    flow, uni = rows["rrtstar-flow"], rows["rrtstar"]
    assert flow["sampler"] == "flow" and uni["sampler"] == "uniform"
    assert flow["seed"] == uni["seed"] and flow["start"] == uni["start"] and flow["goal"] == uni["goal"]
    assert flow["nodes"] == 300 and abs(flow["uniform_share"] - 0.1) < 0.07
    assert flow["sampling_time_s"] > 0
    check_curves(out, list(rows.values()))
    for r in rows.values():
        rrd = out / "runs" / f"{r['run_id']}.rrd"
        assert rrd.read_bytes()[:4] == b"RRF2"
    table = (out / "table.md").read_text()
    assert "## Learned vs uniform" in table
    line = next(ln for ln in table.splitlines() if ln.startswith("| `2d` | RRT* flow"))
    ratio = float(line.split("|")[5])
    assert ratio == pytest.approx(round(flow["samples"] / uni["samples"], 3), abs=1e-3)
    assert json.loads((out / "benchmark.json").read_text())["model"] == f"flow={tiny_flow}"
    check_png(out / "fig_2d.png")

    # resuming the learned runs with another model is refused
    other = tmp_path / "other-model"
    shutil.copytree(tiny_flow, other)
    argv = ["run", "--scenario", "2d", "--envs", "1", "--pairs", "1", "--budget", "300", "--seed", "3"]
    argv += ["--planners", "rrtstar-flow", "--model", str(other), "--out", str(out), "--workers", "1"]
    assert "made with the model" in fails(capsys, *argv)
    # ... and so is resuming with the same model name that now holds other weights
    out2 = tmp_path / "bench-digest"
    argv = ["run", "--scenario", "2d", "--envs", "1", "--pairs", "1", "--budget", "300", "--seed", "3"]
    argv += ["--planners", "rrtstar-flow", "--model", str(other), "--out", str(out2), "--workers", "1"]
    assert cli.main(argv) == 0
    assert results(out2)[0]["model_digest"]
    weights = other / "model.safetensors"
    tensors = load_file(str(weights))
    name = sorted(tensors)[0]
    tensors[name] = tensors[name] + 0.5
    save_file(tensors, str(weights))
    assert "made with other weights" in fails(capsys, *argv)


# ------------------------------------------------------------------ user scene and problems files
def _scene_png(path: Path) -> Path:
    img = np.full((128, 128), 255, np.uint8)
    img[40:88, 40:88] = 0  # one square obstacle in the middle
    Image.fromarray(img).save(path)
    return path


def test_scene_and_problems_files(tmp_path, capsys):
    scene = _scene_png(tmp_path / "map.png")
    problems = tmp_path / "pairs.json"
    problems.write_text(json.dumps([{"start": [10.0, 10.0], "goal": [118.0, 118.0]}]))
    out = tmp_path / "user"
    argv = ["run", "--scenario", "2d", "--scenes", str(scene), "--problems", str(problems), "--repeats", "2"]
    argv += ["--budget", "100", "--planners", "rrtstar", "--out", str(out), "--workers", "1"]
    assert cli.main(argv) == 0
    capsys.readouterr()
    rows = results(out)
    assert len(rows) == 2 and {r["repeat"] for r in rows} == {0, 1}
    assert all(r["start"] == [10.0, 10.0] and r["goal"] == [118.0, 118.0] for r in rows)
    assert rows[0]["scene_source"] == str(scene)
    assert rows[0]["seed"] != rows[1]["seed"]
    check_curves(out, rows)

    # a directory grows by planners; the runs already there are kept, only new ones run
    grow = list(argv)
    grow[grow.index("--planners") + 1] = "rrtstar,birrtstar"
    assert cli.main(grow) == 0
    assert "2 of 4 runs already done, 2 to run" in capsys.readouterr().out
    assert sorted(r["planner"] for r in results(out)) == ["birrtstar", "birrtstar", "rrtstar", "rrtstar"]
    # ... but the same run ids for another problem are refused
    moved = tmp_path / "moved.json"
    moved.write_text(json.dumps([{"start": [12.0, 10.0], "goal": [118.0, 118.0]}]))
    argv[argv.index(str(problems))] = str(moved)
    assert "already holds run 2d-s000-p00-r00-rrtstar for another problem" in fails(capsys, *argv)

    base = ["run", "--scenario", "2d", "--scenes", str(scene), "--budget", "100", "--planners", "rrtstar"]
    bad = tmp_path / "bad"
    base += ["--out", str(bad), "--workers", "1"]
    cases = {
        "collides.json": ([{"start": [64.0, 64.0], "goal": [118.0, 118.0]}], "in collision"),
        "outside.json": ([{"start": [10.0, 10.0], "goal": [500.0, 118.0]}], "outside the bounds"),
        "dof.json": ([{"start": [10.0, 10.0, 0.0], "goal": [118.0, 118.0]}], "3 values"),
        "nogoal.json": ([{"start": [10.0, 10.0]}], '"goal"'),
        "empty.json": ([], "non-empty list"),
        "text.json": (["a"], '"start"'),
    }
    for name, (content, message) in cases.items():
        f = tmp_path / name
        f.write_text(json.dumps(content))
        assert message in fails(capsys, *base, "--problems", str(f)), name
    (tmp_path / "broken.json").write_text('[{"start": [1, 2],')
    assert "not valid JSON" in fails(capsys, *base, "--problems", str(tmp_path / "broken.json"))
    assert "not found" in fails(capsys, *base, "--problems", str(tmp_path / "missing.json"))
    assert "between 1 and the 1 pairs" in fails(capsys, *base, "--problems", str(problems), "--pairs", "2")
    assert not bad.exists()  # nothing planned, nothing written


# ------------------------------------------------------------------ bad inputs
def test_bad_inputs(tmp_path, capsys, tiny_flow, monkeypatch):
    import pfmodels.io

    out = tmp_path / "never"
    run = ["run", "--scenario", "2d", "--envs", "1", "--pairs", "1", "--budget", "100", "--out", str(out)]
    assert "unknown planner 'rrtstar-magic'" in fails(capsys, *run, "--planners", "rrtstar,rrtstar-magic")
    # (argparse keeps the last of a repeated option)
    assert "--pairs must be >= 1" in fails(capsys, *run, "--pairs", "0", "--planners", "rrtstar")
    assert "--repeats must be >= 1" in fails(capsys, *run, "--planners", "rrtstar", "--repeats", "0")
    assert "--budget must be >= 2" in fails(capsys, *run, "--budget", "1", "--planners", "rrtstar")
    # a learned planner without --model uses the shipped default; none shipped -> one-line error
    monkeypatch.setattr(pfmodels.io, "PRETRAINED_DIR", tmp_path / "no-pretrained")
    assert "no pretrained model 2d is shipped" in fails(capsys, *run, "--planners", "rrtstar,birrtstar-flow")
    assert "no pretrained model 2d-cvae is shipped" in fails(capsys, *run, "--planners", "rrtstar-cvae")
    monkeypatch.undo()
    assert "listed twice" in fails(capsys, *run, "--planners", "rrtstar,rrtstar")
    assert "--planners is empty" in fails(capsys, *run, "--planners", " , ")
    assert "model folder not found" in fails(
        capsys, *run, "--planners", "rrtstar-flow", "--model", str(tmp_path / "nomodel")
    )
    assert "scene file not found" in fails(
        capsys, "run", "--scenario", "2d", "--scenes", str(tmp_path / "no.png"), "--pairs", "1",
        "--planners", "rrtstar", "--out", str(out),
    )  # fmt: skip
    (tmp_path / "notanimage.png").write_text("hello")
    assert "cannot read scene image" in fails(
        capsys, "run", "--scenario", "2d", "--scenes", str(tmp_path / "notanimage.png"), "--pairs", "1",
        "--planners", "rrtstar", "--out", str(out),
    )  # fmt: skip
    assert "not both" in fails(
        capsys, "run", "--scenario", "2d", "--scenes", str(tmp_path / "notanimage.png"), "--envs", "2",
        "--pairs", "1", "--planners", "rrtstar", "--out", str(out),
    )  # fmt: skip
    assert "invalid choice" in fails(capsys, *run[:2], "5d", *run[3:], "--planners", "rrtstar")
    assert "required" in fails(capsys, "run", "--scenario", "2d", "--envs", "1", "--pairs", "1", "--out", str(out))
    assert not out.exists()

    # report: no such directory, no results
    assert "no such benchmark directory" in fails(capsys, "report", str(tmp_path / "nothing"))
    (tmp_path / "empty").mkdir()
    assert "has no results.parquet" in fails(capsys, "report", str(tmp_path / "empty"))
    # replay: not a recording
    assert "no such recording" in fails(capsys, "replay", str(tmp_path / "x.rrd"))
    (tmp_path / "fake.rrd").write_bytes(b"not rerun")
    assert "bad header" in fails(capsys, "replay", str(tmp_path / "fake.rrd"))

    # the console script itself: exit code and a single error line
    p = pfbench("run", "--scenario", "2d", "--envs", "1", "--pairs", "0", "--planners", "rrtstar", "--out", str(out))
    assert p.returncode == 2 and "--pairs must be >= 1" in one_line_error(p.stderr)
    p = pfbench("--help")
    assert p.returncode == 0 and "run" in p.stdout and "demo" in p.stdout


def test_model_for_another_scenario(tmp_path, capsys, tiny_flow):
    msg = fails(
        capsys, "run", "--scenario", "4d", "--envs", "1", "--pairs", "1", "--budget", "50",
        "--planners", "rrtstar-flow", "--model", str(tiny_flow), "--out", str(tmp_path / "o"),
    )  # fmt: skip
    assert "cannot sample scenario 4d" in msg
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ demo and perf
def test_demo_without_shipped_model(tmp_path, capsys, monkeypatch):
    import pfmodels.io

    monkeypatch.setattr(pfmodels.io, "PRETRAINED_DIR", tmp_path / "no-pretrained")
    msg = fails(capsys, "demo", "--out", str(tmp_path / "demo"))
    assert "pretrained:2d" in msg and "no pretrained model 2d is shipped" in msg
    assert not (tmp_path / "demo").exists()


def test_demo_small(tmp_path, capsys, tiny_flow):
    out = tmp_path / "demo"
    argv = ["demo", "--out", str(out), "--model", str(tiny_flow), "--envs", "1", "--pairs", "1", "--budget", "60"]
    assert cli.main([*argv, "--workers", "1"]) == 0
    printed = capsys.readouterr().out
    assert "## Table 1" in printed and "In.RRT* flow (`informedrrtstar-flow`)" in printed
    rows = results(out)
    assert sorted(r["planner"] for r in rows) == sorted(cli.DEMO_PLANNERS.split(","))
    assert len(list((out / "runs").glob("*.rrd"))) == 6
    check_png(out / "fig_2d.png")


def test_perf_quick_keys(tmp_path, capsys, tiny_flow):
    path = tmp_path / "perf.json"
    argv = ["perf", "--quick", "--repeats", "1", "--model2d", str(tiny_flow), "--out", str(path)]
    assert cli.main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    data = json.loads(path.read_text())
    assert data == printed
    for key in ("flow_sample_10k_ms", "is_valid_per_s", "edge_valid_median_us"):
        assert set(data[key]) == {"2d", "4d", "6d"}
    assert set(data["rrtstar_10k_2d_wall_s"]) == {"uniform", "flow", "ompl_reference"}
    assert all(v > 0 for v in data["rrtstar_10k_2d_wall_s"].values())
    assert data["flow_sample_10k_ms"]["2d"] > 0
    assert all(v > 0 for v in data["is_valid_per_s"].values())
    assert 0 < data["sampling_share"] < 1 and data["rrd_write_share"] > 0
    # one repeat: the overhead is exactly its two parts (the trace part may be noise-negative on tiny runs)
    assert data["rrd_overhead"] == pytest.approx(data["rrd_trace_share"] + data["rrd_write_share"], rel=1e-9)
    assert data["rrtstar_10k_6d_wall_s"]["uniform"] > 0
    ref = data["rrtstar_10k_2d_runs"]["ompl_reference"][0]
    assert ref["nodes"] == data["settings"]["budget_2d"]  # OMPL's own RRT* stopped at the node budget
    assert data["machine"]["cores"] >= 1 and data["machine"]["cpu_model"]
    assert data["versions"]["ompl"] == "2.0.1"
    assert data["settings"]["quick"] is True and all(v is None for v in data["targets"].values())
