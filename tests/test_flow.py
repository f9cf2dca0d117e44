"""The conditional flow: exact bijection and log-det, bounds and angles, sampling, training.

Small random-weight flows for the maths (float64 where exactness is checked), tiny synthetic
straight-line data (``pfmodels.synthetic``) for training, determinism and resume.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file
from torch import nn
from zuko.transforms import CouplingTransform, MonotonicRQSTransform
from zuko.utils import unpack

import pfdata
from pfdata.errors import PFError
from pfmodels.data import scenario_meta
from pfmodels.evaluate import densify, evaluate, sample_stats, table
from pfmodels.flow import FastCouplingTransform, FastRQSTransform, FlowModel
from pfmodels.registry import build, make_config
from pfmodels.synthetic import straight_line_data
from pfmodels.train import mean_nll, train

# one intra-op thread: on a shared 2-core machine two OpenMP threads make small ops ~50x slower
torch.set_num_threads(1)

TINY = {"blocks": 4, "hidden": 32, "encoder_widths": [32], "encoder_features": 16}
LOCAL = {"local": True, "local_grid": 8, "local_bins": 6, "local_hidden": 16}
LOCAL_EXACT = {**LOCAL, "local_steps": 0}  # exact interpolation between columns
CASES = [
    ("2d", {}),
    ("2d", LOCAL),
    ("2d", LOCAL_EXACT),
    ("4d", {}),
    ("4d", {"coupling": "spline"}),
    ("6d", {"blocks": 4}),
]


@pytest.fixture(scope="module")
def scenarios() -> dict:
    return {name: pfdata.scenario(name, seed=1) for name in ("2d", "4d", "6d")}


def random_flow(sc, hp: dict | None = None, scale: float = 0.3, dtype=torch.float64, seed: int = 0) -> FlowModel:
    """A flow whose blocks are not the identity (the output layers start at zero)."""
    torch.manual_seed(seed)
    model = build(make_config("flow", scenario_meta(sc), hp))
    for b in model.blocks:
        nn.init.normal_(b.hyper.last.weight, 0.0, scale)
        nn.init.normal_(b.hyper.last.bias, 0.0, scale)
    return model.to(dtype).eval()


def inside(sc, n: int, seed: int, margin: float = 1e-3, dtype=torch.float64) -> torch.Tensor:
    low, high = (torch.as_tensor(b, dtype=dtype) for b in sc.bounds)
    u = torch.rand(n, sc.dof, generator=torch.Generator().manual_seed(seed), dtype=dtype)
    return low + (high - low) * (margin + (1 - 2 * margin) * u)


def pair(sc, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A start and a goal inside the bounds (the sampler does not need them collision-free)."""
    a, g = sc.sample_uniform(rng, 2)
    return a, g


def in_bounds(sc, Q: np.ndarray) -> bool:
    low, high = sc.bounds
    return bool(np.isfinite(Q).all() and (Q >= low).all() and (Q <= high).all())


# ------------------------------------------------------------------------------ maths
@pytest.mark.parametrize(("name", "hp"), CASES)
def test_invertible_and_log_det_is_change_of_variables(scenarios, name, hp) -> None:
    sc = scenarios[name]
    model = random_flow(sc, hp)
    ctx = torch.randn(model.context_features, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    flow = model.flow(ctx)
    x = inside(sc, 6, seed=2)
    with torch.no_grad():
        z = flow.transform(x)
        assert torch.allclose(flow.transform.inv(z), x, rtol=0, atol=1e-9)
        zb = flow.base.sample((64,))
        xb = flow.transform.inv(zb)
        # latent -> data -> latent, where the data is not within the eps clamp of a limit
        low, high = (torch.as_tensor(b) for b in sc.bounds)
        s = (xb - low) / (high - low)
        ok = ((s > 1e-5) & (s < 1 - 1e-5)).all(-1)
        assert ok.sum() >= 32
        assert torch.allclose(flow.transform(xb[ok]), zb[ok], rtol=0, atol=1e-7)
        lp = flow.log_prob(x)
        assert (z - x).abs().max() > 1e-2  # not the identity
    for i in range(x.shape[0]):
        jac = torch.autograd.functional.jacobian(lambda v: flow.transform(v), x[i])
        ref = flow.base.log_prob(z[i]) + torch.linalg.slogdet(jac)[1]
        assert float(lp[i]) == pytest.approx(float(ref), abs=1e-8)


@pytest.mark.parametrize(("name", "hp"), CASES)
def test_float32_round_trip_within_1e5(scenarios, name, hp) -> None:
    sc = scenarios[name]
    model = random_flow(sc, hp, scale=0.1, dtype=torch.float32)
    flow = model.flow(torch.randn(model.context_features, generator=torch.Generator().manual_seed(3)))
    low, high = (torch.as_tensor(b, dtype=torch.float32) for b in sc.bounds)
    x = inside(sc, 2000, seed=4, dtype=torch.float32)
    with torch.no_grad():
        back = flow.transform.inv(flow.transform(x))
        assert float(((back - x) / (high - low)).abs().max()) < 1e-5
        z = flow.base.sample((2000,))
        xz = flow.transform.inv(z)
        # float32 cannot resolve draws within ~1e-5 of a limit (a limit is one float32 step of q away)
        s = (xz - low) / (high - low)
        ok = ((s > 1e-5) & (s < 1 - 1e-5)).all(-1)
        assert ok.sum() >= 1900
        assert float((flow.transform(xz[ok]) - z[ok]).abs().max()) < 1e-4


@pytest.mark.parametrize(("name", "hp"), [("2d", {}), ("2d", LOCAL), ("4d", {})])
def test_density_integrates_to_one(scenarios, name, hp) -> None:
    """Monte Carlo ∫ Q(q) dq over the joint-limit box: the bounds' log-Jacobian is in the likelihood."""
    sc = scenarios[name]
    model = random_flow(sc, hp, scale=0.1)
    flow = model.flow(torch.zeros(model.context_features, dtype=torch.float64))
    x = inside(sc, 100_000, seed=5, margin=0.0)
    low, high = sc.bounds
    with torch.no_grad():
        mass = float(flow.log_prob(x).exp().mean()) * float(np.prod(high - low))
    assert mass == pytest.approx(1.0, abs=0.03)


def test_fast_rqs_is_zukos_spline() -> None:
    bins, g = 8, torch.Generator().manual_seed(6)
    packed = 2.0 * torch.randn(500, 2, 3 * bins - 1, generator=g, dtype=torch.float64)
    w, h, d = unpack(packed, [(bins,), (bins,), (bins - 1,)])
    for bound in (math.pi, 6.0):
        ref = MonotonicRQSTransform(w, h, d, bound=bound)
        fast = FastRQSTransform(packed, bins, bound=bound)
        for key in ("horizontal", "vertical", "derivatives"):
            assert torch.allclose(getattr(fast, key), getattr(ref, key), rtol=1e-12, atol=1e-12), key
        x = (2 * torch.rand(500, 2, generator=g, dtype=torch.float64) - 1) * 1.1 * bound  # also outside
        y, ladj = fast.call_and_ladj(x)
        y_ref, ladj_ref = ref.call_and_ladj(x)
        assert torch.allclose(y, y_ref, atol=1e-10) and torch.allclose(ladj, ladj_ref, atol=1e-9)
        assert torch.allclose(fast.inv(y), ref.inv(y_ref), atol=1e-10)
        assert torch.allclose(fast.inv(y), x, atol=1e-9)


def test_fast_coupling_is_zukos_coupling() -> None:
    mask = torch.tensor([True, False, True, False, True])

    def meta(x_a: torch.Tensor):
        from zuko.transforms import DependentTransform, MonotonicAffineTransform

        shift = x_a[..., :2].sin()
        return DependentTransform(MonotonicAffineTransform(shift, x_a[..., 1:].sum(-1, keepdim=True).cos()), 1)

    x = torch.randn(7, 5, dtype=torch.float64)
    fast, ref = FastCouplingTransform(meta, mask), CouplingTransform(meta, mask)
    assert torch.equal(fast(x), ref(x))
    assert torch.equal(fast.inv(x), ref.inv(x))
    y, ladj = fast.call_and_ladj(x)
    y_ref, ladj_ref = ref.call_and_ladj(x)
    assert torch.equal(y, y_ref) and torch.equal(ladj, ladj_ref)
    assert torch.equal(y[:, mask], x[:, mask])


def test_plus_minus_pi_is_one_place(scenarios) -> None:
    sc = scenarios["4d"]
    model = random_flow(sc)
    assert sc.continuous.tolist() == [False, False, True, True]
    flow = model.flow(
        torch.randn(model.context_features, generator=torch.Generator().manual_seed(7), dtype=torch.float64)
    )
    q = inside(sc, 50, seed=8)
    with torch.no_grad():
        lp = flow.log_prob(q)
        for k in (2, 3):
            for turns in (-1.0, 1.0, 3.0):
                shifted = q.clone()
                shifted[:, k] += turns * 2 * math.pi
                assert torch.allclose(flow.log_prob(shifted), lp, atol=1e-8)
            for delta in (0.0, 1e-7):
                a, b = q.clone(), q.clone()
                a[:, k], b[:, k] = math.pi - delta, -math.pi + delta
                assert torch.allclose(flow.log_prob(a), flow.log_prob(b), atol=1e-5)
    # samples: angles in [-π, π), everything in bounds
    Q = model.float().sampler(sc, None, None, condition="none", seed=1).draw(5000)
    assert in_bounds(sc, Q)
    assert (Q[:, 2:] < math.pi).all() and (Q[:, 2:] >= -math.pi).all()


# --------------------------------------------------------------------------- sampling
@pytest.mark.parametrize(("name", "hp"), [("2d", {}), ("2d", LOCAL), ("4d", {}), ("6d", {})])
def test_bounds_hold_on_samples_even_for_extreme_latents(scenarios, name, hp, monkeypatch) -> None:
    sc = scenarios[name]
    model = random_flow(sc, hp, scale=1.0, dtype=torch.float32)  # far from the identity
    a, g = pair(sc, np.random.default_rng(0))
    s = model.sampler(sc, a, g, condition="all", seed=0)
    assert in_bounds(sc, s.draw(4000))
    extremes = torch.tensor([-1e30, -1e6, -60.0, -8.0, 8.0, 60.0, 1e6, 1e30])

    def extreme_base(n: int, generator: torch.Generator) -> torch.Tensor:
        z = extremes[torch.randint(len(extremes), (n, sc.dof), generator=generator)]
        if model.n_circ:
            z[:, model.n_lin :] = torch.tensor([-math.pi, math.pi])[torch.randint(2, (n, model.n_circ))]
        return z

    monkeypatch.setattr(model, "base_sample", extreme_base)
    Q = s.draw(4000)
    assert Q.shape == (4000, sc.dof) and in_bounds(sc, Q)
    assert s.drawn == 8000


def test_nonfinite_samples_replaced_by_uniform_and_counted(scenarios) -> None:
    sc = scenarios["4d"]
    model = random_flow(sc, scale=0.1, dtype=torch.float32)
    a, g = pair(sc, np.random.default_rng(1))
    s = model.sampler(sc, a, g, seed=2)
    clean = model.sampler(sc, a, g, seed=2).draw(100)
    real = s._transform

    def broken(z: torch.Tensor) -> torch.Tensor:
        u = real(z).clone()
        u[:7, 0] = float("nan")
        u[7:10, 3] = float("inf")  # an angle: non-finite
        u[10:12, 1] = float("-nan")
        return u

    s._transform = broken
    Q = s.draw(100)
    assert in_bounds(sc, Q) and s.nonfinite == 12
    assert np.array_equal(Q[12:], clean[12:])
    assert not np.any(np.all(Q[:12] == clean[:12], axis=1))
    assert len(np.unique(Q[:12], axis=0)) == 12  # uniform draws, not one constant
    s.draw(50)
    assert s.nonfinite == 24 and s.drawn == 150


@pytest.mark.parametrize(("name", "hp"), [("2d", {}), ("2d", LOCAL), ("4d", {}), ("6d", {})])
def test_partial_condition_sampling(scenarios, name, hp) -> None:
    sc = scenarios[name]
    model = random_flow(sc, hp, scale=0.2, dtype=torch.float32)
    rng = np.random.default_rng(3)
    a, g = pair(sc, rng)
    a2, g2 = pair(sc, rng)
    draws = {}
    for cond, start, goal in (("all", a, g), ("init", a, None), ("goal", None, g), ("none", None, None)):
        Q = model.sampler(sc, start, goal, condition=cond, seed=4).draw(1000)
        assert Q.shape == (1000, sc.dof) and Q.dtype == np.float64 and in_bounds(sc, Q), cond
        draws[cond] = Q
    assert not np.array_equal(draws["all"], draws["none"])
    # a masked configuration is ignored; a used one matters
    assert np.array_equal(model.sampler(sc, a2, g2, condition="none", seed=4).draw(1000), draws["none"])
    assert np.array_equal(model.sampler(sc, a, g2, condition="init", seed=4).draw(1000), draws["init"])
    assert not np.array_equal(model.sampler(sc, a2, g, condition="init", seed=4).draw(1000), draws["init"])
    with pytest.raises(PFError, match="needs a goal"):
        model.sampler(sc, a, None, condition="all")
    with pytest.raises(PFError, match="unknown condition"):
        model.sampler(sc, a, g, condition="both")
    with pytest.raises(PFError, match="finite numbers"):
        model.sampler(sc, np.full(sc.dof, np.nan), g, condition="all")


def test_sampling_deterministic_for_a_seed(scenarios) -> None:
    sc = scenarios["2d"]
    model = random_flow(sc, scale=0.2, dtype=torch.float32)
    a, g = pair(sc, np.random.default_rng(5))
    s1, s2 = model.sampler(sc, a, g, seed=9), model.sampler(sc, a, g, seed=9)
    assert np.array_equal(s1.draw(300), s2.draw(300)) and np.array_equal(s1.draw(7), s2.draw(7))
    assert not np.array_equal(model.sampler(sc, a, g, seed=10).draw(300), model.sampler(sc, a, g, seed=9).draw(300))
    assert s1.draw(0).shape == (0, 2)
    with pytest.raises(PFError, match=">= 0"):
        s1.draw(-1)


def test_draws_use_their_own_thread_count(scenarios, monkeypatch) -> None:
    sc = scenarios["2d"]
    model = random_flow(sc, scale=0.2, dtype=torch.float32)
    seen: list[int] = []
    s = model.sampler(sc, None, None, condition="none", seed=1)
    real = s._draw_raw
    monkeypatch.setattr(s, "_draw_raw", lambda n: seen.append(torch.get_num_threads()) or real(n))
    torch.set_num_threads(2)
    try:
        Q = s.draw(500)
        assert seen == [1] and torch.get_num_threads() == 2  # one thread while drawing, then restored
        s.threads = None
        Q2 = s.draw(500)
        assert seen == [1, 2]
    finally:
        torch.set_num_threads(1)
    assert in_bounds(sc, Q) and in_bounds(sc, Q2)
    with pytest.raises(PFError, match="threads must be >= 1"):
        model.sampler(sc, None, None, condition="none", threads=0)


@pytest.mark.parametrize("steps", [0, 4])
def test_column_block_query_table_is_the_training_function(scenarios, steps) -> None:
    """Sampling uses a per-query table of column splines; training evaluates rows: same density."""
    sc = scenarios["2d"]
    hp = {**LOCAL, "local_grid": 16, "local_bins": 8, "local_steps": steps}
    model = random_flow(sc, hp, scale=0.1, dtype=torch.float32)
    a, g = pair(sc, np.random.default_rng(4))
    with torch.no_grad():
        ctx = model.query_context(sc, a, g, "all")
        assert ctx.shape == (model.context_features,)
        dens = ctx[model.encoder.features :].view(16, 16)
        assert float(dens.min()) >= 0 and float(dens.mean()) == pytest.approx(1.0, rel=0.1)  # smoothed histogram
        model = model.double()
        ctx = ctx.double()
        x = inside(sc, 3000, seed=8)
        one = model.flow(ctx).log_prob(x)
        rows = model.flow(ctx.expand(3000, -1)).log_prob(x)
        assert torch.allclose(one, rows, rtol=1e-10, atol=1e-9)
        # the column block depends on the density column at x: change the map there, and y's density moves
        col = model.column
        u = model.flow.transform.transforms[0](ctx)(x)
        _, before = col(ctx).call_and_ladj(u)
        ctx2 = ctx.clone()
        ctx2[model.encoder.features :].view(16, 16)[5] += 3.0  # column 5 of 16 gets obstacle density
        _, after = col(ctx2).call_and_ladj(u)
        t = (u[:, 0] + 1) * 8 - 0.5
        near = (t > 4) & (t < 6)
        far = (t < 3) | (t > 7)
        assert (after[near] - before[near]).abs().max() > 1e-3
        assert torch.equal(after[far], before[far])


def test_column_block_learns_to_avoid_obstacles(tmp_path) -> None:
    """Trained on free-space configurations of real maps, the column block moves samples off obstacles
    of an unseen map (the job it exists for); the same flow without it does not."""
    from pfmodels.io import load_dir
    from pfmodels.synthetic import free_space_data

    data = free_space_data(scenes=10, per_scene=1500, seed=20)
    free = {}
    for name, hp in (("global", {}), ("local", {"local": True, "local_hidden": 32})):
        torch.manual_seed(0)
        out = tmp_path / name
        hp = {**TINY, "blocks": 2, "p_drop_init": 1.0, "p_drop_goal": 1.0, **hp}
        train(data, out, hparams=hp, epochs=6, batch_size=512, lr=3e-3, seed=0, progress=False, log=lambda s: None)
        model = load_dir(out)
        sc = data.scenario(9)  # the test scene
        free[name] = float(np.mean(sc.is_valid(model.sampler(sc, None, None, condition="none").draw(4000))))
    uniform = float(np.mean(sc.is_valid(sc.sample_uniform(np.random.default_rng(0), 4000))))
    assert free["local"] > uniform + 0.04 and free["local"] > free["global"] + 0.04, (free, uniform)


def test_model_for_another_dof_is_one_line_error(scenarios) -> None:
    model = random_flow(scenarios["2d"], dtype=torch.float32)
    for other in ("4d", "6d"):
        with pytest.raises(PFError, match=r"model for scenario 2d \(2 dof\) cannot sample scenario") as exc:
            model.sampler(scenarios[other], None, None, condition="none")
        assert "\n" not in str(exc.value)


def test_config_errors() -> None:
    meta = scenario_meta(pfdata.scenario("4d", seed=0))
    with pytest.raises(PFError, match="unknown hyper-parameter 'blokcs'"):
        make_config("flow", meta, {"blokcs": 3})
    bad = make_config("flow", meta)
    bad["bounds"][1][2] = 2.0  # continuous joint not spanning 2π
    with pytest.raises(PFError, match="span exactly 2π"):
        build(bad)
    with pytest.raises(PFError, match="coupling must be affine or spline"):
        build(make_config("flow", meta, {"coupling": "cubic"}))
    with pytest.raises(PFError, match="unknown model architecture"):
        build({**make_config("flow", meta), "arch": "glow"})


# --------------------------------------------------------------------------- training
@pytest.fixture(scope="module")
def synth():
    return straight_line_data("2d", scenes=5, pairs=24, steps=8, seed=0, split_sizes=(3, 1))


def quiet_train(data, out: Path, **kw) -> dict:
    kw = {"hparams": TINY, "batch_size": 64, "lr": 1e-2, "seed": 3, "progress": False, "log": lambda s: None, **kw}
    return train(data, out, **kw)


def metrics(out: Path) -> list[dict]:
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    for r in rows:
        r.pop("time_s")
    return rows


def same_tensors(a: Path, b: Path) -> bool:
    ta, tb = load_file(str(a)), load_file(str(b))
    return ta.keys() == tb.keys() and all(torch.equal(ta[k], tb[k]) for k in ta)


@pytest.fixture(scope="module")
def straight(synth, tmp_path_factory) -> Path:
    """Straight to 10 epochs."""
    out = tmp_path_factory.mktemp("straight") / "m"
    quiet_train(synth, out, epochs=10)
    return out


def test_nll_decreases_on_tiny_data(synth, straight) -> None:
    torch.manual_seed(3)
    untrained = build(make_config("flow", synth.meta, TINY))
    before = mean_nll(untrained, synth.split("val"), synth.clouds)
    rows = metrics(straight)
    assert [r["epoch"] for r in rows] == list(range(1, 11))
    assert rows[-1]["train_nll"] < rows[0]["train_nll"] - 0.3
    assert rows[-1]["val_nll"] < before - 0.3  # unseen scene
    assert all(math.isfinite(r["val_nll"]) and r["skipped_batches"] == 0 for r in rows)
    best = min(rows, key=lambda r: r["val_nll"])
    cfg = json.loads((straight / "config.json").read_text())
    assert cfg["metrics"]["best_epoch"] == best["epoch"]
    assert cfg["metrics"]["val_nll_per_dim"] == pytest.approx(best["val_nll"])
    assert cfg["data"]["fingerprint"] == synth.fingerprint and cfg["training"]["seed"] == 3
    # the saved best model reproduces its recorded validation NLL
    from pfmodels.io import load_dir

    assert mean_nll(load_dir(straight), synth.split("val"), synth.clouds) == pytest.approx(best["val_nll"], abs=1e-5)


def test_training_deterministic_and_resumes(synth, straight, tmp_path) -> None:
    ckpt = "checkpoints/checkpoint.safetensors"
    # interrupted after epoch 4 (as by Ctrl-C), then resumed
    out = tmp_path / "interrupted"

    def stop(epoch: int, record: dict) -> None:
        if epoch == 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        quiet_train(synth, out, epochs=10, on_epoch_end=stop)
    assert len(metrics(out)) == 4
    logs: list[str] = []
    quiet_train(synth, out, epochs=10, log=logs.append)
    assert any("resuming" in line and "after epoch 4" in line for line in logs)
    assert metrics(out) == metrics(straight)
    assert same_tensors(out / ckpt, straight / ckpt)
    assert same_tensors(out / "model.safetensors", straight / "model.safetensors")
    # N epochs, then continued to M
    out2 = tmp_path / "continued"
    quiet_train(synth, out2, epochs=3)
    quiet_train(synth, out2, epochs=10)
    assert metrics(out2) == metrics(straight) and same_tensors(out2 / ckpt, straight / ckpt)
    # already done: nothing changes
    quiet_train(synth, out2, epochs=5)
    assert metrics(out2) == metrics(straight)
    # another seed trains differently; other settings refuse to resume
    out3 = tmp_path / "seed4"
    quiet_train(synth, out3, epochs=1, seed=4)
    assert metrics(out3)[0] != metrics(straight)[0]
    with pytest.raises(PFError, match="different training.*seed"):
        quiet_train(synth, out3, epochs=2, seed=5)
    with pytest.raises(PFError, match="hparams"):
        quiet_train(synth, out3, epochs=2, seed=4, hparams={**TINY, "hidden": 16})


def test_corrupt_checkpoint_is_one_line_error(synth, tmp_path) -> None:
    out = tmp_path / "m"
    (out / "checkpoints").mkdir(parents=True)
    (out / "checkpoints" / "checkpoint.safetensors").write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{garbage")
    with pytest.raises(PFError, match="corrupt training checkpoint") as exc:
        quiet_train(synth, out, epochs=1)
    assert "\n" not in str(exc.value)
    with pytest.raises(PFError, match="epochs >= 1"):
        quiet_train(synth, tmp_path / "x", epochs=0)


def test_map_loss_prior(synth) -> None:
    model = build(make_config("flow", synth.meta, {**TINY, "prior_sigma": 0.5}))
    sq = sum(float((p.detach().double() ** 2).sum()) for p in model.parameters())
    assert float(model.prior_penalty(1000).detach()) == pytest.approx(sq / (2 * 0.25 * 1000), rel=1e-5)


def test_evaluate_metrics(synth, straight) -> None:
    from pfmodels.io import load_dir

    model = load_dir(straight)
    m = evaluate(model, synth, "test", n=200, problems=3, seed=0)
    low, high = (np.asarray(b) for b in synth.meta["bounds"])
    assert m["nll_uniform"] == pytest.approx(float(np.mean(np.log(high - low))))
    assert m["problems"] == 3 and m["rows"] == synth.split("test")["q"].shape[0]
    for k in ("free", "path_dist", "coverage"):
        assert math.isfinite(m[f"{k}_flow"]) and math.isfinite(m[f"{k}_uniform"])
        assert math.isfinite(m[f"{k}_ratio"])
    assert m["path_dist_ratio"] == pytest.approx(m["path_dist_uniform"] / m["path_dist_flow"])
    # trained on straight lines: the flow's samples lie much closer to the path than uniform ones
    assert m["path_dist_ratio"] > 1.5 and m["nll_all"] < m["nll_uniform"]
    assert m["nonfinite"] == 0
    assert "ratio" in table(m)


def test_sample_stats_by_hand() -> None:
    sc = pfdata.scenario("2d", seed=0)
    path = np.array([[10.0, 10.0], [10.0, 30.0]])
    dense = densify(sc, path, 5.0)
    assert len(dense) == 5 and np.allclose(dense[:, 1], [10, 15, 20, 25, 30])
    Q = np.array([[10.0, 10.0], [13.0, 20.0]])
    st = sample_stats(sc, Q, dense, radius=4.0)
    assert st["path_dist"] == pytest.approx(1.5)
    assert st["coverage"] == pytest.approx(2 / 5)  # y = 10 and y = 20 have a draw within 4
    assert st["free"] == pytest.approx(float(np.mean(sc.is_valid(Q))))
