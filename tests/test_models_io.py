"""Model files and the ``pfmodels`` CLI: save/load, corrupt and future files, hub (offline cache,
fake upload), ``pretrained:`` names, and ``train`` / ``eval`` / ``sample`` end to end."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from torch import nn

import pfdata
import pfmodels
from pfdata.errors import PFError
from pfdata.scenes.maps import save_map_image
from pfmodels.data import scenario_meta
from pfmodels.io import CARD_NAME, CONFIG_NAME, WEIGHTS_NAME, load_dir, push_model
from pfmodels.registry import FORMAT_VERSION, build, make_config

torch.set_num_threads(1)

HP = ["blocks=2", "hidden=16", "encoder_widths=[16]", "encoder_features=8"]
FILES = {CONFIG_NAME, WEIGHTS_NAME, CARD_NAME}


def run(module: str, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", **(env or {})}
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, env=env, timeout=300)


def one_line_error(r: subprocess.CompletedProcess, *words: str) -> None:
    assert r.returncode != 0, r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture(scope="module")
def sc4():
    return pfdata.scenario("4d", seed=2)


@pytest.fixture(scope="module")
def model4(sc4):
    torch.manual_seed(0)
    m = build(make_config("flow", scenario_meta(sc4), {"blocks": 4, "hidden": 32}))
    for b in m.blocks:
        nn.init.normal_(b.hyper.last.weight, 0.0, 0.1)
    return m.eval()


@pytest.fixture(scope="module")
def saved(model4, tmp_path_factory) -> Path:
    return model4.save(tmp_path_factory.mktemp("saved") / "m")


def draws(model, sc, seed: int = 5, n: int = 400, condition: str = "all") -> np.ndarray:
    a, g = sc.sample_uniform(np.random.default_rng(11), 2)
    return model.sampler(sc, a, g, condition=condition, seed=seed).draw(n)


# ---------------------------------------------------------------------------- files
def test_save_load_identical_samples(model4, saved, sc4) -> None:
    assert {p.name for p in saved.iterdir()} == FILES
    loaded = pfmodels.load(str(saved))
    assert loaded.config == json.loads((saved / CONFIG_NAME).read_text()) == model4.config
    sd, sd2 = model4.state_dict(), loaded.state_dict()
    assert sd.keys() == sd2.keys() and all(torch.equal(sd[k], sd2[k]) for k in sd)
    for cond in ("all", "none"):
        assert np.array_equal(draws(loaded, sc4, condition=cond), draws(model4, sc4, condition=cond))
    assert not np.array_equal(draws(loaded, sc4, seed=6), draws(model4, sc4, seed=5))
    card = (saved / CARD_NAME).read_text()
    assert card.startswith("---\nlibrary_name: plannerflows") and "scenario `4d`" in card
    assert f"Format version {FORMAT_VERSION}" in card
    # weights are plain safetensors (never pickle)
    assert (saved / WEIGHTS_NAME).read_bytes()[8:9] == b"{"


def corrupt_copy(saved: Path, dst: Path) -> Path:
    import shutil

    return Path(shutil.copytree(saved, dst))


@pytest.mark.parametrize(
    "how",
    ["truncated", "garbage", "empty", "flipped header"],
)
def test_corrupt_safetensors_is_one_line_error(saved, tmp_path, how) -> None:
    d = corrupt_copy(saved, tmp_path / "m")
    w = d / WEIGHTS_NAME
    data = w.read_bytes()
    if how == "truncated":
        w.write_bytes(data[: len(data) // 2])
    elif how == "garbage":
        w.write_bytes(os.urandom(4096))
    elif how == "empty":
        w.write_bytes(b"")
    else:
        w.write_bytes(data[:8] + b"}" + data[9:])
    with pytest.raises(PFError, match="corrupt .*model.safetensors") as exc:
        load_dir(d)
    assert "\n" not in str(exc.value)


def test_weights_not_matching_config(saved, tmp_path) -> None:
    d = corrupt_copy(saved, tmp_path / "m")
    cfg = json.loads((d / CONFIG_NAME).read_text())
    cfg["hparams"]["hidden"] = 16
    (d / CONFIG_NAME).write_text(json.dumps(cfg))
    with pytest.raises(PFError, match="has shape"):
        load_dir(d)
    cfg["hparams"]["hidden"], cfg["hparams"]["blocks"] = 32, 5
    (d / CONFIG_NAME).write_text(json.dumps(cfg))
    with pytest.raises(PFError, match="does not match its config"):
        load_dir(d)
    (d / WEIGHTS_NAME).unlink()
    with pytest.raises(PFError, match="has no model.safetensors"):
        load_dir(d)


def test_config_errors(saved, tmp_path) -> None:
    d = corrupt_copy(saved, tmp_path / "m")
    cfg = json.loads((d / CONFIG_NAME).read_text())
    (d / CONFIG_NAME).write_text(json.dumps({**cfg, "format_version": FORMAT_VERSION + 1}))
    with pytest.raises(PFError, match=f"format_version {FORMAT_VERSION + 1}, newer than") as exc:
        pfmodels.load(str(d))
    assert "\n" not in str(exc.value)
    (d / CONFIG_NAME).write_text(json.dumps({k: v for k, v in cfg.items() if k != "format_version"}))
    with pytest.raises(PFError, match="missing or invalid format_version"):
        load_dir(d)
    (d / CONFIG_NAME).write_text("{not json")
    with pytest.raises(PFError, match="corrupt"):
        load_dir(d)
    (d / CONFIG_NAME).write_text(json.dumps({**cfg, "arch": "nosucharch"}))
    with pytest.raises(PFError, match="unknown model architecture 'nosucharch'"):
        load_dir(d)


def test_sources_and_pretrained_names(saved, tmp_path, sc4) -> None:
    for bad, msg in (
        ("pretrained:7d", "unknown pretrained model '7d'"),
        ("pretrained:", "unknown pretrained model"),
        (str(tmp_path / "nope"), "model folder not found"),
        ("./nope", "model folder not found"),
        (str(saved / CONFIG_NAME), "is a folder"),
        (str(tmp_path), "not a model folder"),
        ("a/b/c", "model folder not found"),
    ):
        with pytest.raises(PFError, match=msg) as exc:
            pfmodels.load(bad)
        assert "\n" not in str(exc.value)
    for name, dof in (("2d", 2), ("4d", 4), ("6d", 6)):
        shipped = Path(pfmodels.__file__).parent / "pretrained" / name / CONFIG_NAME
        if shipped.is_file():
            m = pfmodels.load(f"pretrained:{name}")
            assert m.config["dof"] == dof and m.config["scenario"] == name
        else:
            with pytest.raises(PFError, match=f"no pretrained model {name} is shipped"):
                pfmodels.load(f"pretrained:{name}")


# ---------------------------------------------------------------------------- hub
def populate_hub_cache(hf_home: Path, repo_id: str, folder: Path, commit: str) -> None:
    """The huggingface_hub cache layout: blobs by sha256, snapshot symlinks, refs/main."""
    repo = hf_home / "hub" / ("models--" + repo_id.replace("/", "--"))
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text(commit)
    snap = repo / "snapshots" / commit
    snap.mkdir(parents=True)
    (repo / "blobs").mkdir()
    for name in FILES:
        data = (folder / name).read_bytes()
        blob = repo / "blobs" / hashlib.sha256(data).hexdigest()
        blob.write_bytes(data)
        (snap / name).symlink_to(os.path.relpath(blob, snap))


HUB_SCRIPT = r"""
import json, sys
assert "huggingface_hub" not in sys.modules
import numpy as np
import pfdata, pfmodels
from pfdata.errors import PFError
import huggingface_hub.constants as c
sc = pfdata.scenario("4d", seed=2)
a, g = sc.sample_uniform(np.random.default_rng(11), 2)
out = {"offline": c.HF_HUB_OFFLINE, "cache": c.HF_HUB_CACHE}
for src in sys.argv[2:4]:
    m = pfmodels.load(src)
    out[src] = m.sampler(sc, a, g, condition="all", seed=5).draw(400).tolist()
for src in sys.argv[4:]:
    try:
        pfmodels.load(src)
        out[src] = "loaded"
    except PFError as exc:
        out[src] = "PFError: " + str(exc)
json.dump(out, open(sys.argv[1], "w"))
"""


def test_offline_hub_load_from_prepopulated_cache(model4, saved, sc4, tmp_path) -> None:
    hf_home = tmp_path / "hf"
    commit = "0123456789abcdef0123456789abcdef01234567"
    populate_hub_cache(hf_home, "plannerflows/flow-4d", saved, commit)
    script = tmp_path / "hub.py"
    script.write_text(HUB_SCRIPT)
    env = {**os.environ, "HF_HOME": str(hf_home), "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    for k in ("HF_HUB_CACHE", "HUGGINGFACE_HUB_CACHE", "HF_TOKEN"):
        env.pop(k, None)
    srcs = ["plannerflows/flow-4d", f"plannerflows/flow-4d@{commit}", "plannerflows/missing", "bad repo!"]
    r = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "out.json"), *srcs], capture_output=True, text=True, env=env
    )
    assert r.returncode == 0, r.stderr
    out = json.loads((tmp_path / "out.json").read_text())
    assert out["offline"] is True and out["cache"] == str(hf_home / "hub")
    ref = draws(model4, sc4)
    assert np.array_equal(np.array(out[srcs[0]]), ref) and np.array_equal(np.array(out[srcs[1]]), ref)
    assert out[srcs[2]].startswith("PFError: model plannerflows/missing is not in the local hub cache")
    assert "HF_HUB_OFFLINE" in out[srcs[2]]
    assert out[srcs[3]].startswith("PFError: invalid hub repo id")


class FakeApi:
    """Records what :func:`pfdata.hub.upload` would send (the files ``upload_folder`` would pick)."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []
        self.sent: dict[str, bytes] = {}

    def create_repo(self, repo_id, repo_type=None, exist_ok=False, **kw):
        self.calls.append(("create_repo", repo_id, repo_type, exist_ok))

    def create_branch(self, repo_id, branch=None, repo_type=None, exist_ok=False, **kw):
        self.calls.append(("create_branch", repo_id, branch))

    def upload_folder(self, folder_path, repo_id, repo_type=None, revision=None, commit_message="", **kw):
        from huggingface_hub.utils import filter_repo_objects

        root = Path(folder_path)
        files = sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())
        kept = filter_repo_objects(
            files, allow_patterns=kw.get("allow_patterns"), ignore_patterns=kw.get("ignore_patterns")
        )
        self.sent = {f: (root / f).read_bytes() for f in kept}
        self.calls.append(("upload_folder", repo_id, repo_type, revision, commit_message))
        return SimpleNamespace(oid="c0ffee", commit_url="https://example/commit/c0ffee")

    def create_tag(self, repo_id, tag=None, revision=None, repo_type=None, exist_ok=False, **kw):
        self.calls.append(("create_tag", repo_id, tag, revision))


def test_push_sends_config_weights_and_card(saved, tmp_path) -> None:
    d = corrupt_copy(saved, tmp_path / "m")
    (d / "checkpoints").mkdir()
    (d / "checkpoints" / "checkpoint.safetensors").write_bytes(b"x" * 100)
    (d / ".tmp-model.safetensors.abc").write_bytes(b"partial")
    (d / "metrics.jsonl").write_text('{"epoch": 1}\n')
    api = FakeApi()
    assert push_model(d, "plannerflows/flow-4d", api=api, tag="v1") == "c0ffee"
    assert FILES <= set(api.sent) and not any(f.startswith(("checkpoints/", ".tmp-")) for f in api.sent)
    for f in FILES:
        assert api.sent[f] == (d / f).read_bytes()
    kinds = [c[0] for c in api.calls]
    assert kinds == ["create_repo", "upload_folder", "create_tag"]
    assert api.calls[0][2] == "model" and api.calls[1][2] == "model" and "4d" in api.calls[1][4]
    api = FakeApi()
    push_model(d, "plannerflows/flow-4d", revision="dev", api=api)
    assert [c[0] for c in api.calls] == ["create_repo", "create_branch", "upload_folder"]
    # nothing is sent for a folder that does not load, or to an invalid repo id
    (d / WEIGHTS_NAME).write_bytes(b"broken")
    api = FakeApi()
    with pytest.raises(PFError, match="corrupt"):
        push_model(d, "plannerflows/flow-4d", api=api)
    with pytest.raises(PFError, match="invalid hub repo id"):
        push_model(saved, "bad//id", api=api)
    assert api.calls == []


# ---------------------------------------------------------------------------- CLI
@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ds") / "tiny2d"
    gen = ["--scenario", "2d", "--maps", "3", "--pairs", "3", "--seed", "11", "--expert-iters", "200"]
    r = run("pfdata.cli", "generate", *gen, "--no-progress", "--executor", "serial", "--out", str(out))
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="module")
def trained(dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("model") / "flow2d"
    args = ["--data", str(dataset), "--out", str(out), "--epochs", "2", "--seed", "1", "--batch-size", "64"]
    r = run("pfmodels.cli", "train", *args, "--no-progress", "--hp", *HP[:2], "--hp", *HP[2:])  # --hp repeats
    assert r.returncode == 0, r.stderr
    assert "best val NLL" in r.stdout
    return out


def test_cli_train(trained, dataset) -> None:
    assert FILES | {"metrics.jsonl", "checkpoints"} <= {p.name for p in trained.iterdir()}
    rows = [json.loads(line) for line in (trained / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == [1, 2] and all(np.isfinite(r["val_nll"]) for r in rows)
    cfg = json.loads((trained / CONFIG_NAME).read_text())
    assert cfg["scenario"] == "2d" and cfg["hparams"]["blocks"] == 2 and cfg["hparams"]["encoder_widths"] == [16]
    assert cfg["hparams"]["hidden"] == 16 and cfg["hparams"]["encoder_features"] == 8  # both --hp flags count
    assert cfg["training"]["command"].startswith("pfmodels train --data") and "--epochs 2" in cfg["training"]["command"]
    info = json.loads((dataset / "meta" / "info.json").read_text())
    from pfmodels.data import fingerprint

    assert cfg["data"]["fingerprint"] == fingerprint(info)
    card = (trained / CARD_NAME).read_text()
    assert cfg["training"]["command"] in card and cfg["data"]["fingerprint"] in card and "val_nll_per_dim" in card


def test_cli_eval_and_card(trained, dataset, tmp_path) -> None:
    import shutil

    m = Path(shutil.copytree(trained, tmp_path / "m"))
    out = tmp_path / "eval.json"
    args = [str(m), "--data", str(dataset), "--split", "test", "-n", "64", "--problems", "2", "--out", str(out)]
    r = run("pfmodels.cli", "eval", *args, "--card")
    assert r.returncode == 0, r.stderr
    assert "free fraction" in r.stdout and "coverage" in r.stdout
    metrics = json.loads(out.read_text())
    assert metrics["split"] == "test" and metrics["problems"] == 2 and metrics["samples_per_problem"] == 64
    for k in ("nll_all", "nll_init", "nll_goal", "nll_none", "free_flow", "free_uniform", "coverage_flow"):
        assert np.isfinite(metrics[k]), k
    assert metrics["nll_uniform"] == pytest.approx(np.log(256.0))
    assert "test_free_ratio" in (m / CARD_NAME).read_text()
    assert json.loads((m / CONFIG_NAME).read_text())["card"]["eval"]["test_free_flow"] == metrics["free_flow"]
    load_dir(m)  # still loads after the card update


def test_cli_sample_png_and_npy(trained, dataset, tmp_path) -> None:
    ds = pfdata.load(str(dataset))
    p = ds.problems("test").to_pylist()[0]
    scene = ds.scene(p["scene_id"])
    png = tmp_path / "map.png"
    save_map_image(scene, png)
    start, goal = (" ".join(f"{v:.6f}" for v in p[k]) for k in ("start", "goal"))
    args = [str(trained), "--scenario", "2d", "--scene", str(png), "-n", "300", "--seed", "3"]
    fig, npy = tmp_path / "fig.png", tmp_path / "all.npy"
    r = run("pfmodels.cli", "sample", *args, "--start", start, "--goal", goal, "--png", str(fig), "--out", str(npy))
    assert r.returncode == 0, r.stderr
    assert "300 samples (all)" in r.stdout and "0 non-finite replaced" in r.stdout
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and fig.stat().st_size > 5000
    # the partial conditions in-process (same entry point, no process start-up)
    from pfmodels.cli import main

    for cond, extra in (("init", ["--start", start]), ("goal", ["--goal", goal]), ("none", [])):
        assert main(["sample", *args, *extra, "--condition", cond, "--out", str(tmp_path / f"{cond}.npy")]) == 0
    for cond in ("all", "init", "goal", "none"):
        Q = np.load(tmp_path / f"{cond}.npy")
        assert Q.shape == (300, 2) and np.isfinite(Q).all() and (Q >= 0).all() and (Q <= 256).all(), cond
    assert not np.array_equal(np.load(npy), np.load(tmp_path / "none.npy"))


def test_cli_bad_inputs(trained, dataset, tmp_path, capsys) -> None:
    png = tmp_path / "map.png"
    save_map_image(pfdata.load(str(dataset)).scene(0), png)
    # through a real process: one line on stderr, non-zero exit
    one_line_error(
        run("pfmodels.cli", "sample", str(trained), "--scenario", "4d", "--scene", str(png), "-n", "5"),
        "model for scenario 2d (2 dof) cannot sample scenario 4d",
    )
    one_line_error(
        run("pfmodels.cli", "train", "--data", str(tmp_path / "nodata"), "--out", str(tmp_path / "o")), "not found"
    )
    # the rest in-process (same entry point, run_cli)
    from pfmodels.cli import main

    sample = ["sample", str(trained), "--scenario", "2d", "--scene", str(png)]
    cases = [
        ([*sample, "--condition", "both"], "unknown condition"),
        ([*sample, "--condition", "all", "--start", "1", "1"], "needs --goal"),
        ([*sample, "--condition", "init", "--start", "1", "2", "3"], "must have 2 values"),
        ([*sample, "--condition", "none", "-n", "0"], "-n must be >= 1"),
        ([*sample, "--condition", "init", "--start", "x,y"], "not a list of numbers"),
        (["sample", str(trained), "--scenario", "2d", "--scene", str(tmp_path / "no.png")], "not found"),
        (["train", "--data", str(dataset), "--out", str(tmp_path / "o2"), "--epochs", "0"], "epochs >= 1"),
        (["train", "--data", str(dataset), "--out", str(tmp_path / "o3"), "--hp", "blokcs=2"], "unknown hyper"),
        (["eval", str(tmp_path / "nomodel"), "--data", str(dataset)], "model folder not found"),
        (["eval", "pretrained:7d", "--data", str(dataset)], "unknown pretrained model"),
        (["push", str(tmp_path), "plannerflows/x"], "not a model folder"),
    ]
    for argv, msg in cases:
        capsys.readouterr()
        assert main(argv) != 0, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: ") and msg in err[0], (argv, err)
