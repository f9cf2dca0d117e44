"""Generation: determinism, resume after SIGKILL, parameter checks, one-line errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pfdata.errors import PFError
from pfdata.generate import Job, generation_params, job_seed, scene_seed

GEN = ["--scenario", "2d", "--maps", "3", "--pairs", "4", "--seed", "5", "--expert-iters", "200", "--no-progress"]
TIMING = {"planning_time_s", "simplify_time_s"}


def cli(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pfdata.cli", *args], capture_output=True, text=True, **kw)


def content(d: Path) -> dict:
    """Everything that must be equal between two generations (timings excluded)."""
    out = {}
    for f in sorted(d.rglob("*.parquet")):
        t = pq.read_table(f)
        out[f.relative_to(d).as_posix()] = t.drop_columns([c for c in t.column_names if c in TIMING]).to_pylist()
    info = json.loads((d / "meta" / "info.json").read_text())
    out["counts"] = info["counts"]
    out["splits"] = info["splits"]
    out["generator"] = info["generator"]
    out["stats"] = (d / "meta" / "stats.json").read_text()
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ds"
    r = cli("generate", *GEN, "--out", str(out), "--workers", "2")
    assert r.returncode == 0, r.stderr
    return out


def test_resume_after_sigkill_equals_uninterrupted(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    # one pair per job: 12 jobs, one worker, so the kill lands mid-run
    args = [*GEN, "--out", str(out), "--workers", "1", "--pairs-per-job", "1"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "pfdata.cli", "generate", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    work = out / ".work"
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and not list(work.glob("scene-*.parquet")):
            time.sleep(0.05)
        assert list(work.glob("scene-*.parquet")), "no shard appeared"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert not (out / "meta" / "info.json").exists()
    done = len(list(work.glob("scene-*.parquet")))
    assert 1 <= done < 12
    r = cli("generate", *args)
    assert r.returncode == 0, r.stderr
    assert not work.exists()
    # a different job size changes the pair streams: compare against the same job size
    ref2 = tmp_path / "ref2"
    r = cli("generate", *[*GEN, "--out", str(ref2), "--workers", "2", "--pairs-per-job", "1"])
    assert r.returncode == 0, r.stderr
    assert content(out) == content(ref2)
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["num_problems"] == 12
    pids = pq.read_table(out / "meta" / "problems.parquet").column("pair_index").to_pylist()
    assert pids == [0, 1, 2, 3] * 3  # no lost or duplicated pair


def test_same_seed_same_dataset(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "again"
    r = cli("generate", *GEN, "--out", str(out), "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert content(out) == content(reference)


def test_rerun_complete_and_mismatch(reference: Path) -> None:
    r = cli("generate", *GEN, "--out", str(reference))
    assert r.returncode == 0 and "already complete" in r.stderr
    r = cli("generate", *[a if a != "4" else "5" for a in GEN], "--out", str(reference))
    assert r.returncode != 0 and "other parameters" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_unfinished_with_other_params(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    (out / ".work").mkdir(parents=True)
    params = generation_params("2d", 3, 4, 5)
    (out / ".work" / "params.json").write_text(json.dumps(params))
    r = cli("generate", *GEN, "--out", str(out))
    assert r.returncode != 0 and "unfinished generation with other parameters" in r.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--scenario", "9d", "--maps", "1", "--pairs", "1"], "unknown scenario '9d'"),
        (["--scenario", "2d", "--maps", "0", "--pairs", "1"], "--maps must be >= 1"),
        (["--scenario", "2d", "--maps", "1", "--pairs", "0"], "--pairs must be >= 1"),
        (["--scenario", "2d", "--maps", "1", "--pairs", "1", "--workers", "0"], "--workers must be >= 1"),
        (["--scenario", "2d", "--maps", "1", "--pairs", "1", "--expert-planner", "prm"], "unknown expert planner"),
    ],
)
def test_bad_inputs(args: list[str], message: str, tmp_path: Path) -> None:
    r = cli("generate", *args, "--out", str(tmp_path / "o"))
    assert r.returncode != 0
    assert r.stderr.startswith("error:") and message in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "meta").exists()


def test_unwritable_and_foreign_out(tmp_path: Path) -> None:
    f = tmp_path / "file"
    f.write_text("x")
    r = cli("generate", *GEN, "--out", str(f / "sub"))
    assert r.returncode != 0 and r.stderr.startswith("error:") and len(r.stderr.strip().splitlines()) == 1
    r = cli("generate", *GEN, "--out", str(f))
    assert r.returncode != 0 and "not a directory" in r.stderr
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "mine.txt").write_text("keep me")
    r = cli("generate", *GEN, "--out", str(foreign))
    assert r.returncode != 0 and "not empty" in r.stderr
    assert (foreign / "mine.txt").read_text() == "keep me"
    if os.geteuid() != 0:  # root ignores permissions
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        r = cli("generate", *GEN, "--out", str(ro / "ds"))
        assert r.returncode != 0 and "error:" in r.stderr


def test_seeds_and_jobs_are_picklable() -> None:
    import pickle

    assert scene_seed(0, 1) != scene_seed(0, 2) and scene_seed(3, 1) == scene_seed(3, 1)
    assert job_seed(0, 1, 0) != job_seed(0, 1, 1)
    job = Job("/tmp/x", "2d", 0, 1, 0, 0, 3, generation_params("2d", 1, 3, 0)["expert"])
    assert pickle.loads(pickle.dumps(job)) == job
    with pytest.raises(PFError, match="--seed"):
        generation_params("2d", 1, 1, -1)
