"""MCAP export of a tiny generated dataset: read back equal to the Parquet, CLI, errors, rerun."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pfdata
from pfdata.errors import PFError
from pfdata.executor import make_executor
from pfdata.expert import default_expert
from pfdata.generate import generate, generation_params
from pfdata.mcap_export import (
    SCHEMAS,
    TOPICS,
    export_mcap,
    occupancy_from_png,
    occupancy_png,
    read_mcap,
    scene_from_message,
    scene_message,
)
from pfdata.scenarios import generate_scene

RERUN = Path(sys.executable).with_name("rerun")
MAPS, PAIRS = 3, 2


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pfdata.cli", *args], capture_output=True, text=True, env=dict(os.environ), timeout=120
    )


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    """3 maps × 2 pairs of 2d, planned in this process (serial executor, short expert)."""
    out = tmp_path_factory.mktemp("mcap") / "ds"
    params = generation_params("2d", MAPS, PAIRS, 23, default_expert("2d", iterations=200))
    generate(out, params, make_executor("serial"), progress=False)
    return out


@pytest.fixture(scope="module")
def exported(tiny: Path) -> tuple[Path, int]:
    f = tiny.parent / "tiny.mcap"
    return f, export_mcap(tiny, f)


def _type_ok(value, spec: dict) -> bool:
    t = spec.get("type")
    return {
        "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
        "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
        "string": lambda v: isinstance(v, str),
        "array": lambda v: isinstance(v, list),
        "object": lambda v: isinstance(v, dict),
        None: lambda v: True,
    }[t](value)


def test_counts_and_schemas(tiny: Path, exported: tuple[Path, int]) -> None:
    f, n = exported
    info = json.loads((tiny / "meta" / "info.json").read_text())
    r = read_mcap(f)
    counts = {t: len(m) for t, m in r["messages"].items()}
    assert counts == {"/meta": 1, "/scenes": MAPS, "/demonstrations": MAPS * PAIRS}
    assert n == 1 + MAPS + MAPS * PAIRS == info["num_scenes"] + info["num_problems"] + 1
    assert r["log_times"] == {"/meta": [0], "/scenes": [0, 1, 2], "/demonstrations": list(range(MAPS * PAIRS))}
    assert r["metadata"]["pfdata"]["scenario"] == "2d" and r["metadata"]["pfdata"]["num_problems"] == "6"
    for topic in TOPICS:
        name, encoding, schema = r["schemas"][topic]
        assert (name, encoding) == (SCHEMAS[topic][0], "jsonschema") and schema == SCHEMAS[topic][1]
        props = schema["properties"]
        for msg in r["messages"][topic]:
            assert set(schema["required"]) <= set(msg), topic
            if topic != "/meta":  # info.json has more keys than the schema describes
                assert set(msg) <= set(props), (topic, set(msg) - set(props))
            assert all(_type_ok(v, props[k]) for k, v in msg.items() if k in props), topic


def test_round_trip_equals_parquet(tiny: Path, exported: tuple[Path, int]) -> None:
    ds = pfdata.load(str(tiny))
    r = read_mcap(exported[0])
    assert r["messages"]["/meta"][0] == ds.info

    demos = r["messages"]["/demonstrations"]
    probs = ds.problems().to_pylist()
    assert [d["problem_id"] for d in demos] == [p["problem_id"] for p in probs]
    paths = {}
    for split in ("train", "val", "test"):
        ids = [p["problem_id"] for p in ds.problems(split).to_pylist()]
        paths.update(zip(ids, ds.paths(split), strict=True))
    total = 0
    for d, p in zip(demos, probs, strict=True):
        path = np.asarray(d["path"], dtype=np.float64)
        assert path.dtype == paths[p["problem_id"]].dtype and np.array_equal(path, paths[p["problem_id"]])
        assert len(path) == d["num_configs"] == p["num_configs"]
        total += len(path)
        for k in ("scene_id", "split", "pair_index", "start", "goal", "cost", "raw_cost", "planner", "iterations"):
            assert d[k] == p[k], k
        assert d["planning_time_s"] == p["planning_time_s"] and d["simplify_time_s"] == p["simplify_time_s"]
        assert d["path"][0] == p["start"] and d["path"][-1] == p["goal"]
    assert total == ds.info["num_configs"]

    clouds = ds.clouds().numpy()
    for msg in r["messages"]["/scenes"]:
        k = msg["scene_id"]
        assert msg["split"] == next(s for s, ids in ds.splits.items() if k in ids)
        scene = scene_from_message(msg)
        ref = ds.scene(k)
        assert scene.kind == "map" and np.array_equal(scene.occupancy, ref.occupancy) and scene.seed == ref.seed
        assert np.array_equal(np.asarray(msg["cloud"], np.float32), clouds[k])
        # ω recomputed from the exported scene is the stored one
        assert np.array_equal(pfdata.scenario("2d", scene).point_cloud(), clouds[k])


def test_export_is_reproducible(tiny: Path, exported: tuple[Path, int], tmp_path: Path) -> None:
    again = tmp_path / "again.mcap"
    assert export_mcap(tiny, again) == exported[1]
    assert again.read_bytes() == exported[0].read_bytes()


def test_world3d_scene_message_round_trip() -> None:
    scene = generate_scene("6d", 5)
    cloud = pfdata.scenario("6d", scene).point_cloud()
    msg = json.loads(json.dumps(scene_message(scene, cloud, scene_id=0, split="train", scene_seed=5)))
    assert msg["kind"] == "world3d" and "occupancy_png" not in msg
    assert len(msg["world"]["boxes"]) == len(scene.boxes) and len(msg["world"]["cylinders"]) == len(scene.cylinders)
    back = scene_from_message(msg)
    assert np.array_equal(back.boxes, scene.boxes) and np.array_equal(back.cylinders, scene.cylinders)
    assert back.seed == scene.seed and back.params == scene.params
    assert np.array_equal(np.asarray(msg["cloud"], np.float32), cloud)
    assert np.array_equal(pfdata.scenario("6d", back).point_cloud(), cloud)


def test_occupancy_png_is_a_scene_file(tmp_path: Path) -> None:
    scene = generate_scene("2d", 3)
    data = occupancy_png(scene.occupancy)
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert np.array_equal(occupancy_from_png(data), scene.occupancy)
    f = tmp_path / "map.png"
    f.write_bytes(data)
    assert np.array_equal(pfdata.scenario("2d", scene=str(f)).scene.occupancy, scene.occupancy)


def test_cli_ok_and_errors(tiny: Path, exported: tuple[Path, int], tmp_path: Path) -> None:
    out = tmp_path / "cli.mcap"
    r = cli("export-mcap", str(tiny), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"{out}: {exported[1]} messages"
    assert out.read_bytes() == exported[0].read_bytes()

    def fails(args: list[str], message: str, target: Path) -> None:
        r = cli("export-mcap", *args, "--out", str(target))
        assert r.returncode != 0
        assert r.stderr.startswith("error:") and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert message in r.stderr, r.stderr
        assert not target.exists()

    empty = tmp_path / "empty"
    empty.mkdir()
    fails([str(empty)], "not a complete pfdata dataset", tmp_path / "a.mcap")
    fails([str(tmp_path / "missing")], "not found", tmp_path / "b.mcap")
    fails([str(tiny)], "must name a .mcap file", tmp_path / "c.txt")
    fails([str(tiny)], "inside the dataset directory", tiny / "x.mcap")
    bad = tmp_path / "corrupt"
    shutil.copytree(tiny, bad)
    f = bad / "data" / "train" / "file-000.parquet"
    b = bytearray(f.read_bytes())
    b[len(b) // 2] ^= 0x01
    f.write_bytes(bytes(b))
    fails([str(bad)], "checksum mismatch", tmp_path / "d.mcap")
    assert not list(tmp_path.glob(".tmp-*"))


def test_failed_export_leaves_no_file(tiny: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import pfdata.mcap_export as me

    def boom(*a, **k):
        raise PFError("boom")

    monkeypatch.setattr(me, "scene_message", boom)
    out = tmp_path / "x.mcap"
    with pytest.raises(PFError, match="boom"):
        me.export_mcap(tiny, out)
    assert list(tmp_path.iterdir()) == []


def test_read_mcap_errors(exported: tuple[Path, int], tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(exported[0].read_bytes()[:-200])
    with pytest.raises(PFError, match="not a readable MCAP"):
        read_mcap(cut)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(PFError, match="not a readable MCAP"):
        read_mcap(junk)
    with pytest.raises(PFError, match="not found"):
        read_mcap(tmp_path / "nope.mcap")


def test_rerun_reads_the_export(tiny: Path, exported: tuple[Path, int], tmp_path: Path) -> None:
    """rerun 0.41 opens JSON-schema MCAP: the channels (with schemas) and every message as a raw blob.

    Only Foxglove/ROS 2 protobuf schemas decode into rerun archetypes; JSON channels go through
    rerun's raw decoder (``McapMessage:data`` on the ``message_log_time`` timeline).
    """
    import rerun.chunk as rc

    f, n = exported
    ours = read_mcap(f)["messages"]
    reader = rc.McapReader(str(f), timeline_type="duration_ns")
    info = reader.info()
    assert info.message_count == n and info.library == "pfdata mcap export 1"
    chans = {c.topic: c for c in info.channels}
    assert set(chans) == set(TOPICS)
    for topic, c in chans.items():
        assert c.message_encoding == "json" and c.schema.encoding == "jsonschema"
        assert c.schema.name == SCHEMAS[topic][0] and c.message_count == len(ours[topic])
        assert c.metadata["scenario"] == "2d"

    blobs: dict[str, list] = {}
    channel_rows: set[str] = set()
    for chunk in reader.stream():
        batch = chunk.to_record_batch()
        if "McapMessage:data" in batch.schema.names:
            assert "message_log_time" in chunk.timeline_names
            for cell in batch.column("McapMessage:data").to_pylist():
                blobs.setdefault(chunk.entity_path, []).append(json.loads(bytes(cell[0])))
        if "McapChannel:topic" in batch.schema.names:
            channel_rows.add(chunk.entity_path)
    assert channel_rows == set(TOPICS)
    assert blobs == ours

    rrd = tmp_path / "export.rrd"
    r = subprocess.run([str(RERUN), "mcap", "convert", str(f), "-o", str(rrd)], capture_output=True, timeout=120)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([str(RERUN), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    entities = {c.entity_path for c in rc.RrdReader(str(rrd)).stream()}
    assert set(TOPICS) <= entities
    r = subprocess.run([str(RERUN), "mcap", "check", str(f)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "/demonstrations" in r.stdout, r.stdout + r.stderr
