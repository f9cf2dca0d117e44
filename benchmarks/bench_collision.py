"""Collision-checking speed of the three scenarios against the issue's targets (a script, not a test).

    python benchmarks/bench_collision.py [--scenes 3] [--batch 100000] [--edges 2000]

For each scenario, on generated scenes: batched ``is_valid`` throughput (configurations/s, one
batch of ``--batch`` uniform configurations) and the median time of one ``edge_valid`` call at the
default resolution over planner-like edges (a valid configuration and one ``--range`` away in a
random direction: 10 units for 2d/4d, 0.5 rad for 6d). The 6-D part also reports how
conservative the sphere model is against exact meshes (python-fcl) when that is installed.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

import pfdata

TARGET_RATE = {"2d": 5e6, "4d": 1e6, "6d": 2e5}
TARGET_EDGE_US = {"2d": 5.0, "4d": 15.0, "6d": 50.0}
EDGE_RANGE = {"2d": 10.0, "4d": 10.0, "6d": 0.5}


def planner_edges(sc, rng, n: int, length: float) -> tuple[np.ndarray, np.ndarray]:
    """``n`` edges from a valid configuration to one ``length`` away in a random direction."""
    Q = sc.sample_uniform(rng, 20 * n)
    A = Q[sc.is_valid(Q)][:n]
    D = rng.normal(size=A.shape)
    B = A + length * D / np.linalg.norm(D, axis=1, keepdims=True)
    B = np.clip(sc.wrap(B), sc.low, sc.high)
    return A, B


def bench(name: str, seeds: range, batch: int, n_edges: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    rates, edge_t, xy_t, edge_ok = [], [], [], []
    for seed in seeds:
        sc = pfdata.scenario(name, seed=seed)
        Q = sc.sample_uniform(rng, batch)
        sc.is_valid(Q[:10])  # compile / load the cache
        t0 = time.perf_counter()
        sc.is_valid(Q)
        rates.append(batch / (time.perf_counter() - t0))
        A, B = planner_edges(sc, rng, n_edges, EDGE_RANGE[name])
        sc.edge_valid(A[0], B[0])
        sc.edge_valid_xy(*A[0], *B[0])
        for a, b in zip(A, B, strict=True):
            t0 = time.perf_counter_ns()
            ok = sc.edge_valid(a, b)
            edge_t.append(time.perf_counter_ns() - t0)
            edge_ok.append(ok)
        for a, b in zip(A.tolist(), B.tolist(), strict=True):
            t0 = time.perf_counter_ns()
            sc.edge_valid_xy(*a, *b)
            xy_t.append(time.perf_counter_ns() - t0)
    return {
        "rate": float(np.median(rates)),
        "edge_us": float(np.median(edge_t)) / 1e3,
        "edge_xy_us": float(np.median(xy_t)) / 1e3,
        "edge_valid_frac": float(np.mean(edge_ok)),
    }


def sphere_model_tightness(seeds: range, n: int = 3000) -> tuple[float, float] | None:
    """(fraction of configurations the spheres reject that exact meshes accept, of all configs)."""
    try:
        import fcl  # noqa: F401
    except ImportError:
        return None
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_tx90 import ExactChecker

    rng = np.random.default_rng(5)
    false_pos = total_bad = total = 0
    for seed in seeds:
        sc = pfdata.scenario("6d", seed=seed)
        exact = ExactChecker(sc.scene)
        Q = sc.sample_uniform(rng, n)
        bad = Q[~sc.is_valid(Q)]
        T = sc.link_transforms(bad)
        false_pos += sum(exact.collides(T[k]) is None for k in range(len(T)))
        total_bad += len(bad)
        total += n
    return false_pos / max(total_bad, 1), false_pos / total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=3)
    ap.add_argument("--batch", type=int, default=100_000)
    ap.add_argument("--edges", type=int, default=2000)
    ap.add_argument("--scenarios", default="2d,4d,6d")
    args = ap.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; single-threaded kernels")
    print(f"{'scenario':8s} {'is_valid/s':>12s} {'target':>8s}  {'edge µs':>8s} {'target':>7s}  {'xy µs':>6s}  valid")
    for name in args.scenarios.split(","):
        r = bench(name, range(args.scenes), args.batch, args.edges)
        ok_rate = "ok" if r["rate"] >= TARGET_RATE[name] else "MISS"
        ok_edge = "ok" if r["edge_us"] <= TARGET_EDGE_US[name] else "MISS"
        print(
            f"{name:8s} {r['rate']:12.3g} {TARGET_RATE[name]:8.0e} {ok_rate:4s} {r['edge_us']:6.1f} "
            f"{TARGET_EDGE_US[name]:6.0f} {ok_edge:4s} {r['edge_xy_us']:6.1f}  {r['edge_valid_frac']:.2f}"
        )
    if "6d" in args.scenarios:
        t = sphere_model_tightness(range(args.scenes))
        if t is not None:
            print(
                f"6d sphere model: {100 * t[0]:.1f} % of rejected configurations are free for the exact meshes "
                f"({100 * t[1]:.1f} % of all uniform configurations)"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
