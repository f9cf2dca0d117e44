"""Fig. 5 views: samples under every conditioning and uniform, as a PNG and a rerun recording."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

import pfdata
import pfmodels
from pfdata.errors import PFError
from pfdata.problems import sample_pair
from pfdata.view import read_rrd
from pfmodels.data import scenario_meta
from pfmodels.plot import plot_fig5
from pfmodels.views import CONDITIONS, PANELS, draw_fig5, free_fractions, write_fig5_rrd

RERUN = Path(sys.executable).with_name("rerun")
SMALL = {"blocks": 2, "hidden": 16, "encoder_widths": [16, 32], "encoder_features": 16}


def small_model(sc):
    """An untrained flow of the scenario whose blocks are not the identity (so conditions matter)."""
    model = pfmodels.build(pfmodels.make_config("flow", scenario_meta(sc), SMALL))
    torch.manual_seed(0)
    for b in model.blocks:
        torch.nn.init.normal_(b.hyper.last.weight, 0.0, 0.3)
    return model.eval()


def verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)


def sample_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pfmodels.cli", "sample", *args],
        capture_output=True,
        text=True,
        env=dict(os.environ),
        timeout=300,
    )


def fmt(q: np.ndarray) -> str:
    return ",".join(repr(float(v)) for v in q)


@pytest.fixture(scope="module", params=["2d", "4d"])
def setup(request, tmp_path_factory):
    """A map scenario, its PNG scene file, a valid pair and a saved small model."""
    name = request.param
    d = tmp_path_factory.mktemp(f"views{name}")
    sc0 = pfdata.scenario(name, seed=4)
    png = d / "map.png"
    Image.fromarray(np.where(sc0.scene.occupancy.astype(bool), 0, 255).astype(np.uint8), mode="L").save(png)
    sc = pfdata.scenario(name, scene=str(png))
    assert np.array_equal(sc.scene.occupancy, sc0.scene.occupancy)
    start, goal = sample_pair(sc, np.random.default_rng(1))
    model = small_model(sc)
    model.save(d / "model")
    return name, d, png, sc, start, goal, pfmodels.load(str(d / "model"))


def test_draw_fig5_panels(setup) -> None:
    name, _, _, sc, start, goal, model = setup
    n = 300
    samples, nonfinite = draw_fig5(model, sc, start, goal, n, seed=3)
    assert list(samples) == list(PANELS) and set(nonfinite) == set(CONDITIONS)
    low, high = sc.bounds
    for Q in samples.values():
        assert Q.shape == (n, sc.dof) and np.all(np.isfinite(Q)) and sc.in_bounds(Q).all()
    for cond in CONDITIONS:  # each panel is exactly what a planner's sampler draws for that condition
        assert np.array_equal(samples[cond], model.sampler(sc, start, goal, condition=cond, seed=3).draw(n))
    assert not np.array_equal(samples["all"], samples["none"])
    assert not np.array_equal(samples["init"], samples["goal"])
    assert np.array_equal(samples["uniform"], sc.sample_uniform(np.random.default_rng(3), n))
    free = free_fractions(sc, samples)
    assert all(0.0 <= f <= 1.0 for f in free.values())
    with pytest.raises(PFError, match="--start and --goal"):
        draw_fig5(model, sc, start, None, n)


def test_cli_fig5_png_and_rrd(setup, tmp_path: Path) -> None:
    name, d, png, sc, start, goal, model = setup
    n = 200
    fig, rrd, one = tmp_path / "fig5.png", tmp_path / "fig5.rrd", tmp_path / "one.png"
    common = [str(d / "model"), "--scenario", name, "--scene", str(png), "--start", fmt(start), "--goal", fmt(goal)]
    r = sample_cli(*common, "-n", str(n), "--seed", "5", "--fig5", "--png", str(fig), "--rrd", str(rrd))
    assert r.returncode == 0, r.stderr
    assert "Q(q | ω, q_init, q_target)" in r.stdout and "uniform" in r.stdout
    r = sample_cli(*common, "-n", str(n), "--seed", "5", "--condition", "init", "--png", str(one))
    assert r.returncode == 0, r.stderr

    w5, h5 = Image.open(fig).size
    w1, h1 = Image.open(one).size
    assert w5 > 3 * h5 and w1 < 1.5 * h1  # five panels side by side vs one panel

    samples, _ = draw_fig5(model, sc, start, goal, n, seed=5)
    e = read_rrd(rrd)
    assert e["/world/scene"]["static"] and e["/world/scene"]["columns"]["Image:format"]
    assert np.allclose(e["/world/start"]["columns"]["Points2D:positions"][0][0], start[:2])
    assert np.allclose(e["/world/goal"]["columns"]["Points2D:positions"][0][0], goal[:2])
    for p in PANELS:
        ent = e[f"/world/samples/{p}"]
        pos = np.asarray(ent["columns"]["Points2D:positions"][0])
        assert pos.shape == (n, 2)
        assert np.array_equal(pos, samples[p][:, :2].astype(np.float32))
        alpha = np.asarray(ent["columns"]["Points2D:colors"][0], np.uint32) & 0xFF
        assert np.array_equal(alpha == 220, sc.is_valid(samples[p]))  # faint = in collision
        if name == "4d":
            strips = e[f"/world/arms/{p}"]["columns"]["LineStrips2D:strips"][0]
            assert len(strips) == 150 and np.allclose(strips[0], sc.link_points(samples[p][:1])[0])
        else:
            assert f"/world/arms/{p}" not in e
    assert ("/world/start_arm" in e) == (name == "4d")
    info = e["/fig5/info"]["columns"]
    free = free_fractions(sc, samples)
    assert info["n"] == [[n]] and info["free_all"][0][0] == pytest.approx(free["all"])
    assert "/fig5/table" in e
    v = verify(rrd)
    assert v.returncode == 0, v.stdout + v.stderr


def test_cli_errors(setup, tmp_path: Path) -> None:
    name, d, png, sc, start, goal, _ = setup
    base = [str(d / "model"), "--scenario", name, "--scene", str(png), "-n", "10"]
    cases = [
        (
            [*base, "--start", fmt(start), "--condition", "init", "--fig5", "--png", str(tmp_path / "a.png")],
            "give both --start and --goal",
        ),
        ([*base, "--goal", fmt(goal), "--condition", "goal", "--rrd", str(tmp_path / "a.rrd")], "--start and --goal"),
        ([*base, "--start", fmt(start), "--goal", fmt(goal), "--rrd", str(tmp_path / "a.txt")], "must name a .rrd"),
    ]
    for args, message in cases:
        r = sample_cli(*args)
        assert r.returncode != 0 and r.stderr.startswith("error:"), r.stderr
        assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert list(tmp_path.iterdir()) == []


def test_6d_fig5(tmp_path: Path) -> None:
    sc = pfdata.scenario("6d", seed=2)
    start, goal = sample_pair(sc, np.random.default_rng(0))
    model = small_model(sc)
    n = 120
    samples, _ = draw_fig5(model, sc, start, goal, n, seed=0)
    fig = plot_fig5(sc, samples, start, goal, tmp_path / "fig5.png")
    w, h = Image.open(fig).size
    assert w > 3 * h
    rrd = write_fig5_rrd(tmp_path / "fig5.rrd", sc, samples, start, goal, meta={"model": "small"})
    e = read_rrd(rrd)
    assert "/world/scene/boxes" in e and "/world/scene/floor" in e
    for p in PANELS:
        pos = np.asarray(e[f"/world/samples/{p}"]["columns"]["Points3D:positions"][0])
        assert pos.shape == (n, 3)
        assert np.allclose(pos, sc.end_effector(samples[p]), atol=1e-5)
    assert np.allclose(
        e["/world/goal"]["columns"]["Points3D:positions"][0][0], sc.end_effector(goal[None])[0], atol=1e-5
    )
    assert e["/fig5/info"]["columns"]["model"] == [["small"]]
    v = verify(rrd)
    assert v.returncode == 0, v.stdout + v.stderr
    with pytest.raises(PFError, match="must name a .rrd"):
        write_fig5_rrd(tmp_path / "x.png", sc, samples, start, goal)
    with pytest.raises(PFError, match="at least one panel"):
        plot_fig5(sc, {}, start, goal, tmp_path / "empty.png")
    with pytest.raises(PFError, match="at least one panel"):
        write_fig5_rrd(tmp_path / "empty.rrd", sc, {}, start, goal)
    assert not (tmp_path / "empty.png").exists() and not (tmp_path / "empty.rrd").exists()
