"""The pf1.0 dataset format on a tiny generated 2d dataset: load, round trip, validate, card."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

import pfdata
from pfdata.dataset import Dataset, split_scenes, validate
from pfdata.errors import PFError
from pfdata.generate import scene_seed
from pfdata.ompl_bridge import path_length, path_valid
from pfdata.scenarios import generate_scene

GEN = ["--scenario", "2d", "--maps", "3", "--pairs", "3", "--seed", "11", "--expert-iters", "200", "--no-progress"]


def pfdata_cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pfdata.cli", *args], capture_output=True, text=True, env=env or dict(os.environ)
    )


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ds") / "tiny"
    r = pfdata_cli("generate", *GEN, "--out", str(out), "--workers", "2")
    assert r.returncode == 0, r.stderr
    return out


def copy_of(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_layout_and_info(tiny: Path) -> None:
    info = json.loads((tiny / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "pf1.0"
    assert info["num_scenes"] == 3 and info["num_problems"] == 9
    assert info["splits"] == {"train": [0], "val": [1], "test": [2]}
    assert set(info["checksums"]) == {
        "README.md",
        "meta/stats.json",
        "meta/scenes.parquet",
        "meta/problems.parquet",
        "data/train/file-000.parquet",
        "data/val/file-000.parquet",
        "data/test/file-000.parquet",
    }
    assert info["features"]["data"]["q"] == {"dtype": "float64", "shape": [2], "names": ["x", "y"]}
    assert info["scenario"]["scenario"] == "2d" and info["generator"]["seed"] == 11
    assert not (tiny / ".work").exists()
    assert not list(tiny.rglob(".tmp-*"))


def test_load_tensors_match_parquet(tiny: Path) -> None:
    ds = pfdata.load(str(tiny))
    assert (ds.scenario_name, ds.dof, ds.num_scenes) == ("2d", 2, 3)
    low, high = ds.bounds
    assert low.tolist() == [0, 0] and high.tolist() == [256, 256]
    t = ds.tensors("train")
    raw = pq.read_table(tiny / "data" / "train" / "file-000.parquet")
    q = np.array(raw.column("q").to_pylist())
    assert np.array_equal(t["q"].numpy(), q.astype(np.float32))
    assert t["problem"].tolist() == raw.column("problem_id").to_pylist()
    assert t["step"].tolist() == raw.column("step").to_pylist()
    assert set(t["scene"].tolist()) == {0}
    probs = ds.problems("train").to_pylist()
    assert len(probs) == 3 and all(p["split"] == "train" for p in probs)
    for p in probs:
        rows = (t["problem"] == p["problem_id"]).numpy()
        assert rows.sum() == p["num_configs"]
        assert np.allclose(t["start"][rows].numpy(), np.float32(p["start"]))
        assert np.allclose(t["q"][rows][0].numpy(), np.float32(p["start"]))
        assert np.allclose(t["q"][rows][-1].numpy(), np.float32(p["goal"]))
    assert ds.clouds().shape == (3, 512, 2)
    assert ds.tensors("test")["scene"].unique().tolist() == [2]


def test_paths_valid_and_costs(tiny: Path) -> None:
    ds = Dataset(tiny)
    for split in ("train", "val", "test"):
        probs = ds.problems(split).to_pylist()
        paths = ds.paths(split)
        assert len(paths) == len(probs)
        for p, path in zip(probs, paths, strict=True):
            sc = ds.scenario(p["scene_id"])
            assert path_valid(sc, path)
            assert np.array_equal(path[0], p["start"]) and np.array_equal(path[-1], p["goal"])
            assert path_length(sc, path) == pytest.approx(p["cost"])
            assert p["cost"] <= p["raw_cost"] + 1e-9
            assert p["planner"] == "informedrrtstar"


def test_scenes_round_trip(tiny: Path) -> None:
    ds = Dataset(tiny)
    for k in range(3):
        ref = generate_scene("2d", scene_seed(11, k))
        assert np.array_equal(ds.scene(k).occupancy, ref.occupancy)
        assert np.array_equal(ds.clouds()[k].numpy(), pfdata.scenario("2d", ref).point_cloud())
    with pytest.raises(PFError, match="no scene 7"):
        ds.scene(7)


def test_stats(tiny: Path) -> None:
    ds = Dataset(tiny)
    st = ds.stats
    q = np.concatenate([ds.paths(s)[i] for s in ("train", "val", "test") for i in range(3)])
    assert st["all"]["count"] == len(q)
    assert np.allclose(st["all"]["q"]["mean"], q.mean(0)) and np.allclose(st["all"]["q"]["std"], q.std(0))
    train = np.concatenate(ds.paths("train"))
    assert st["train"]["count"] == len(train)
    assert np.allclose(st["train"]["q"]["min"], train.min(0)) and np.allclose(st["train"]["q"]["max"], train.max(0))


def test_validate_ok_and_cli(tiny: Path) -> None:
    assert validate(tiny, check_paths=True)["num_problems"] == 9
    r = pfdata_cli("validate", str(tiny))
    assert r.returncode == 0 and r.stdout.startswith("ok:")
    r = pfdata_cli("info", str(tiny))
    assert r.returncode == 0 and "split train" in r.stdout and "pf1.0" in r.stdout


def test_validate_flipped_byte(tiny: Path, tmp_path: Path) -> None:
    d = copy_of(tiny, tmp_path / "d")
    f = d / "data" / "val" / "file-000.parquet"
    b = bytearray(f.read_bytes())
    b[len(b) // 2] ^= 0x01
    f.write_bytes(bytes(b))
    with pytest.raises(PFError, match="checksum mismatch for data/val/file-000.parquet"):
        validate(d)
    r = pfdata_cli("validate", str(d))
    assert r.returncode != 0 and r.stderr.startswith("error:") and len(r.stderr.strip().splitlines()) == 1


def test_validate_truncated_file_even_with_fixed_checksum(tiny: Path, tmp_path: Path) -> None:
    d = copy_of(tiny, tmp_path / "d")
    f = d / "meta" / "problems.parquet"
    f.write_bytes(f.read_bytes()[:-100])
    with pytest.raises(PFError, match="checksum mismatch"):
        validate(d)
    # someone "fixed" the checksum: the Parquet reader still refuses the truncated file
    from pfdata.dataset import sha256_file

    info = json.loads((d / "meta" / "info.json").read_text())
    info["checksums"]["meta/problems.parquet"] = sha256_file(f)
    (d / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(PFError, match="corrupt dataset file"):
        validate(d)
    r = pfdata_cli("validate", str(d))
    assert r.returncode != 0 and "corrupt dataset file" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_validate_inconsistent_tables(tiny: Path, tmp_path: Path) -> None:
    d = copy_of(tiny, tmp_path / "d")
    info = json.loads((d / "meta" / "info.json").read_text())
    info["num_configs"] += 1
    (d / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(PFError, match="configuration rows"):
        validate(d)
    info["num_configs"] -= 1
    info["codebase_version"] = "pf9.0"
    (d / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(PFError, match="unsupported dataset version"):
        validate(d)
    info["codebase_version"] = "pf1.0"
    (d / "meta" / "info.json").write_text(json.dumps(info))
    (d / "data" / "stray.parquet").write_bytes(b"x")
    with pytest.raises(PFError, match="not listed"):
        validate(d)


def test_load_errors(tmp_path: Path) -> None:
    with pytest.raises(PFError, match="not a complete pfdata dataset"):
        pfdata.load(str(tmp_path))
    with pytest.raises(PFError, match="not found"):
        pfdata.load(str(tmp_path / "nope"))


def test_card_yaml(tiny: Path) -> None:
    text = (tiny / "README.md").read_text()
    assert text.startswith("---\n")
    meta = yaml.safe_load(text.split("---\n")[1])
    assert meta["task_categories"] == ["robotics"] and meta["size_categories"] == ["n<1K"]
    assert "2d" in meta["tags"] and meta["license"]
    default = next(c for c in meta["configs"] if c["config_name"] == "default")
    assert {f["split"]: f["path"] for f in default["data_files"]} == {
        "train": "data/train/*.parquet",
        "val": "data/val/*.parquet",
        "test": "data/test/*.parquet",
    }
    assert "{{" not in text and "| train | 1 | 3 |" in text


def test_split_scenes() -> None:
    assert split_scenes(1) == {"train": [0], "val": [], "test": []}
    assert split_scenes(2) == {"train": [0], "val": [], "test": [1]}
    s = split_scenes(100)
    assert (len(s["train"]), len(s["val"]), len(s["test"])) == (80, 10, 10)
    assert sorted(s["train"] + s["val"] + s["test"]) == list(range(100))
