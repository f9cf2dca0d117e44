"""Benchmark: time to draw 10,000 flow samples for one query (condition encoded once).

Targets on the 2-core CPU: 2-D ≤ 10 ms, 4-D ≤ 15 ms, 6-D ≤ 25 ms. Prints the median and best
wall time of ``--repeats`` draws per scenario, and the median CPU time of the process (which other
jobs on a shared machine inflate less), for untrained weights of the default size or ``--model``.

One intra-op thread by default, as in ``pfbench run`` workers, ``pfbench perf`` and the sampler's
own default (``model.sampler(..., threads=1)``): with a second busy core, two OpenMP threads make
these small ops 20-70x slower (``--threads 2`` to see it).

    python benchmarks/bench_flow.py [--scenarios 2d 4d 6d] [--threads 1] [--hp blocks=8 hidden=64]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

import pfdata
import pfdata.problems
import pfmodels
from pfmodels.registry import build, make_config


def _hp(items: list[str]) -> dict:
    out = {}
    for it in items:
        k, _, v = it.partition("=")
        out[k] = json.loads(v) if v[:1] in "[{0123456789-" else v
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["2d", "4d", "6d"])
    ap.add_argument("--n", type=int, default=10_000)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (0 = torch's default)")
    ap.add_argument("--hp", nargs="*", default=[], help="flow hyper-parameters key=value")
    ap.add_argument("--model", default=None, help="a trained model instead of default-size random weights")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, n = {args.n}")
    results = {}
    for name in args.scenarios:
        try:
            sc = pfdata.scenario(name, seed=3)
        except Exception as exc:  # the 6-D scenario may be missing in a partial checkout
            print(f"{name}: skipped ({exc})")
            continue
        if args.model:
            model = pfmodels.load(args.model)
        else:
            meta = dict(
                scenario=name, dof=sc.dof, bounds=sc.bounds, continuous=sc.continuous, workspace_dim=sc.workspace_dim
            )
            model = build(make_config("flow", meta, _hp(args.hp)))
            torch.manual_seed(0)
            for b in model.blocks:  # untrained blocks are the identity: give them realistic weights
                torch.nn.init.normal_(b.hyper.last.weight, 0.0, 0.1)
        model.eval()
        a, g = pfdata.problems.sample_pair(sc, np.random.default_rng(0))
        t0 = time.perf_counter()
        s = model.sampler(sc, a, g, condition="all", seed=0, threads=args.threads or None)
        t_cond = time.perf_counter() - t0
        s.draw(args.n)
        times, cpu = [], []
        for _ in range(args.repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            s.draw(args.n)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        ms = np.array(times) * 1e3
        results[name] = float(np.median(ms))
        print(
            f"{name}: draw({args.n}) median {np.median(ms):.2f} ms, best {ms.min():.2f} ms, "
            f"CPU median {np.median(cpu) * 1e3:.2f} ms; condition encoding {t_cond * 1e3:.2f} ms; "
            f"params {sum(p.numel() for p in model.parameters())}"
        )
    print(json.dumps({"flow_sample_10k_ms": results}))


if __name__ == "__main__":
    main()
