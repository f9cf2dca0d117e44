"""Held-out evaluation: NLL and sample quality against uniform sampling on unseen scenes.

- ``nll_<condition>``: mean negative log-likelihood of the split's expert configurations in
  nats per dimension (units of the joint limits), for each conditioning mode; the uniform
  distribution's value is ``mean(log(high - low))``.
- per test problem (up to ``problems``), ``n`` draws from the model (condition ``all``) and
  ``n`` uniform draws: ``free`` (fraction collision-free), ``path_dist`` (mean scenario distance
  of a draw to the expert path, densified to ``radius / 2`` spacing), ``coverage`` (fraction of
  the densified path's configurations with a draw within ``radius``; default 5 % of the
  bounds' diagonal).
- ratios flow vs uniform (what the model card reports): ``free_ratio`` = free_flow / free_uniform,
  ``path_dist_ratio`` = path_dist_uniform / path_dist_flow (how many times closer to the expert
  path), ``coverage_ratio`` = coverage_flow / coverage_uniform; > 1 means better than uniform
  (``inf`` when the uniform value is 0 and the flow's is not).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from pfmodels.condition import CONDITIONS
from pfmodels.data import TrainingData
from pfmodels.train import mean_nll


def densify(scenario: Any, path: np.ndarray, spacing: float) -> np.ndarray:
    """The path with configurations inserted so that consecutive ones are ≤ ``spacing`` apart."""
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        k = max(1, int(np.ceil(float(scenario.distance(a, b)) / spacing)))
        t = np.linspace(0.0, 1.0, k + 1)[1:]
        out.append(scenario.interpolate(a, b, t))
    return np.concatenate(out)


def sample_stats(scenario: Any, Q: np.ndarray, path: np.ndarray, radius: float) -> dict[str, float]:
    """Free fraction, mean distance to ``path`` and path coverage of the draws ``Q``."""
    d = np.asarray(scenario.distance(Q[:, None, :], path[None, :, :]))  # (n, L)
    return {
        "free": float(np.mean(scenario.is_valid(Q))),
        "path_dist": float(d.min(axis=1).mean()),
        "coverage": float(np.mean(d.min(axis=0) <= radius)),
    }


def evaluate(
    model: Any,
    data: TrainingData,
    split: str = "test",
    n: int = 500,
    problems: int = 50,
    radius: float | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """All metrics of ``model`` on ``data``'s ``split`` (see the module docstring)."""
    rows = data.split(split)
    dof = int(model.config["dof"])
    low, high = (np.asarray(b, dtype=np.float64) for b in model.config["bounds"])
    out: dict[str, Any] = {"split": split, "rows": int(rows["q"].shape[0])}
    base = {k: rows[k] for k in ("q", "start", "goal", "scene")}
    for cond in CONDITIONS:
        out[f"nll_{cond}"] = mean_nll(model, base, data.clouds, cond)
    out["nll_uniform"] = float(np.mean(np.log(high - low)))
    if radius is None:
        radius = 0.05 * float(np.linalg.norm(high - low))
    out["radius"] = radius
    pid = rows["problem"].numpy()
    cut = np.nonzero(np.diff(pid))[0] + 1
    groups = np.split(np.arange(len(pid)), cut)
    pick = np.random.default_rng(seed).permutation(len(groups))[:problems]
    scen_cache: dict[int, Any] = {}
    acc: dict[str, list[float]] = {}
    rng = np.random.default_rng(seed)
    with torch.inference_mode():
        for j in sorted(pick):
            g = groups[j]
            scene = int(rows["scene"][g[0]])
            if scene not in scen_cache:
                scen_cache[scene] = data.scenario(scene)
            sc = scen_cache[scene]
            start = rows["start"][g[0]].double().numpy()
            goal = rows["goal"][g[0]].double().numpy()
            path = rows["q"][g].double().numpy()
            dense = densify(sc, path, radius / 2.0)
            s = model.sampler(sc, start, goal, condition="all", seed=seed + j)
            for name, Q in (("flow", s.draw(n)), ("uniform", sc.sample_uniform(rng, n))):
                for k, v in sample_stats(sc, Q, dense, radius).items():
                    acc.setdefault(f"{k}_{name}", []).append(v)
            acc.setdefault("nonfinite", []).append(float(s.nonfinite))
    out["problems"] = len(pick)
    out["samples_per_problem"] = n
    for k, v in acc.items():
        out[k] = float(np.sum(v)) if k == "nonfinite" else float(np.mean(v))
    if "free_flow" in out:
        out["free_ratio"] = _ratio(out["free_flow"], out["free_uniform"])
        out["path_dist_ratio"] = _ratio(out["path_dist_uniform"], out["path_dist_flow"])
        out["coverage_ratio"] = _ratio(out["coverage_flow"], out["coverage_uniform"])
    out["dof"] = dof
    return out


def _ratio(a: float, b: float) -> float:
    if b > 0:
        return float(a / b)
    return float("nan") if a == 0 else float("inf")


def table(metrics: dict[str, Any]) -> str:
    """A plain-text table of the metrics (model vs uniform)."""
    lines = [f"split {metrics['split']}: {metrics['rows']} configurations, {metrics['problems']} problems"]
    lines.append(f"{'NLL (nats/dim)':<22}{'value':>10}")
    for c in (*CONDITIONS, "uniform"):
        lines.append(f"  {c:<20}{metrics[f'nll_{c}']:>10.4f}")
    lines.append(f"{'samples':<22}{'flow':>10}{'uniform':>10}{'ratio':>10}")
    for k, label in (("free", "free fraction"), ("path_dist", "dist to path"), ("coverage", "coverage")):
        if f"{k}_flow" in metrics:
            ratio = metrics.get(f"{k}_ratio", float("nan"))
            lines.append(f"  {label:<20}{metrics[f'{k}_flow']:>10.4f}{metrics[f'{k}_uniform']:>10.4f}{ratio:>10.3g}")
    lines.append(
        f"coverage radius {metrics['radius']:.4g}; non-finite draws replaced: {int(metrics.get('nonfinite', 0))}"
    )
    return "\n".join(lines)
