"""Benchmark: expert-demonstration generation throughput and expert path quality, per scenario.

Throughput: a small ``pfdata generate`` run per scenario (process executor, ``--workers``
workers), timed end to end, and the per-pair planning CPU time the jobs record. The time for a
full dataset of 100 maps × 200 pairs is extrapolated from the per-pair CPU time (100 scene jobs
keep every worker busy, so the full run costs pairs × CPU-s per pair / workers) and compared with
the targets on 2 cores: 2-D ≤ 30 min, 4-D ≤ 60 min, 6-D ≤ 4 h.

Quality: on a sample of pairs of the same scenes, the default expert's path cost against a much
longer run of the same expert (``--long-factor`` × its iteration budget and time cap): mean and
max cost ratio (target: within 5 %), and how many runs stopped on the time cap instead of the
budget (such runs depend on the machine's speed).

    python benchmarks/bench_generate.py                 # 2 maps × 10 pairs (6-D: 1 × 4), 10× reference
    python benchmarks/bench_generate.py --quick         # 2 × 5 (6-D: 1 × 2), fewer quality pairs
    python benchmarks/bench_generate.py --scenarios 2d --maps 2 --pairs 20 --quality-pairs 10 --out r.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

#: Full-dataset size and the 2-core targets of the pfdata issue (seconds).
FULL_MAPS, FULL_PAIRS = 100, 200
TARGET_S = {"2d": 30 * 60, "4d": 60 * 60, "6d": 4 * 3600}
QUALITY_TARGET = 1.05
#: (maps, pairs, quality pairs) per scenario: default and --quick.
SIZES = {"2d": (2, 10, 10), "4d": (2, 10, 6), "6d": (1, 4, 2)}
QUICK = {"2d": (2, 5, 4), "4d": (2, 5, 3), "6d": (1, 2, 1)}


# ----------------------------------------------------------------------------- throughput
def setup_probe(spec: dict[str, Any]) -> float:
    """In a fresh process: the fixed part of a generation job (scene, scenario, expert, compiled
    kernels loaded by a first pair draw), timed as :func:`pfdata.generate.run_job` times it."""
    from pfdata.expert import Expert, ExpertConfig, seed_ompl
    from pfdata.generate import make_scene_scenario
    from pfdata.problems import sample_pair

    seed_ompl(1)
    t0 = time.perf_counter()
    _, sc = make_scene_scenario(spec["scenario"], spec["seed"], spec["scene"])
    Expert(sc, ExpertConfig.from_dict(spec["expert"]))
    sample_pair(sc, np.random.default_rng(0))
    return time.perf_counter() - t0


def _children_cpu() -> float:
    """CPU seconds (user + system) of this process's finished child processes so far."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def throughput(name: str, maps: int, pairs: int, seed: int, workers: int, expert: Any, root: Path) -> dict[str, Any]:
    """Generate ``maps`` × ``pairs`` into a temporary directory; timings and counts."""
    import pyarrow.parquet as pq

    from pfdata.executor import make_executor
    from pfdata.generate import generate, generation_params

    # at least ``workers`` jobs, so that every worker plans (one scene would use one worker)
    per = pairs if maps >= workers else max(1, math.ceil(maps * pairs / workers))
    params = generation_params(name, maps, pairs, seed, expert, per)
    out = root / f"gen-{name}"
    c0, m0, t0 = _children_cpu(), time.process_time(), time.perf_counter()
    generate(out, params, make_executor("process", workers), progress=False)
    wall, gen_cpu, main_cpu = time.perf_counter() - t0, _children_cpu() - c0, time.process_time() - m0
    info = json.loads((out / "meta" / "info.json").read_text())
    probs = pq.read_table(out / "meta" / "problems.parquet").to_pydict()
    n = maps * pairs
    cpu = float(info["generation_cpu_s"])
    jobs = maps * math.ceil(pairs / per)
    specs = [{"scenario": name, "seed": seed, "scene": s % maps, "expert": params["expert"]} for s in range(workers)]
    c0 = _children_cpu()
    overhead = float(np.median([r for _, r in make_executor("process", workers).run(setup_probe, specs)]))
    # a job process's whole CPU cost without pairs: interpreter, imports, kernels, scene, planner
    proc_cpu = (_children_cpu() - c0) / len(specs)
    cpu_pair = max(0.0, (gen_cpu - jobs * proc_cpu) / n)
    # the final assembly (in this process, serial) rebuilds every scene and its ω: per scene
    assembly = main_cpu / maps
    plan = np.asarray(probs["planning_time_s"], float)
    cap = float(params["expert"]["time_limit"])
    return {
        "maps": maps,
        "pairs": pairs,
        "pairs_per_job": per,
        "wall_s": wall,
        "pairs_per_s": n / wall,
        "jobs": jobs,
        "job_time_s": cpu,
        "job_setup_s": overhead,
        "job_time_s_per_pair": cpu / n,
        "replaced_pairs": int(info["replaced_pairs"]),
        "mean_planning_s": float(plan.mean()),
        "capped_pairs": int(np.sum(plan >= 0.98 * cap)),
        "configs_per_path": float(np.mean(probs["num_configs"])),
        "full_estimate_rate_s": FULL_MAPS * FULL_PAIRS / (n / wall),
        "worker_cpu_s": gen_cpu,
        "main_cpu_s": main_cpu,
        "job_process_cpu_s": proc_cpu,
        "assembly_cpu_s_per_scene": assembly,
        "cpu_s_per_pair": cpu_pair,
        "full_estimate_s": (FULL_MAPS * proc_cpu + FULL_MAPS * FULL_PAIRS * cpu_pair) / workers + FULL_MAPS * assembly,
    }


# ----------------------------------------------------------------------------- quality
def quality_job(spec: dict[str, Any]) -> dict[str, Any]:
    """In a fresh process: plan pairs of one scene with the default and the long expert."""
    from pfdata.expert import Expert, ExpertConfig, seed_ompl
    from pfdata.generate import make_scene_scenario
    from pfdata.problems import sample_pair

    seed_ompl(spec["ompl_seed"])
    _, sc = make_scene_scenario(spec["scenario"], spec["seed"], spec["scene"])
    base, long = ExpertConfig.from_dict(spec["expert"]), ExpertConfig.from_dict(spec["long"])
    e1, e2 = Expert(sc, base), Expert(sc, long)
    rng = np.random.default_rng(spec["pair_seed"])
    rows, unsolved, tries = [], 0, 0
    while len(rows) < spec["pairs"] and tries < 5 * spec["pairs"] + 5:
        tries += 1
        a, b = sample_pair(sc, rng)
        d1 = e1.solve(a, b)
        if d1 is None:
            unsolved += 1
            continue
        d2 = e2.solve(a, b)
        rows.append(
            {
                "scene": spec["scene"],
                "cost": d1.cost,
                "long_cost": d2.cost if d2 is not None else float("nan"),
                "time_s": d1.planning_time_s,
                "long_time_s": d2.planning_time_s if d2 is not None else float("nan"),
                "capped": d1.planning_time_s >= 0.98 * base.time_limit,
                "long_capped": d2 is not None and d2.planning_time_s >= 0.98 * long.time_limit,
            }
        )
    return {"rows": rows, "unsolved": unsolved}


def quality(name: str, maps: int, n_pairs: int, seed: int, workers: int, expert: Any, factor: float) -> dict[str, Any]:
    """Cost of the default expert vs ``factor`` × its budget on ``n_pairs`` pairs."""
    from pfdata.executor import make_executor

    long = replace(expert, iterations=int(round(expert.iterations * factor)), time_limit=expert.time_limit * factor)
    n_jobs = max(1, min(workers, n_pairs))
    specs = []
    for j in range(n_jobs):
        k = n_pairs // n_jobs + (1 if j < n_pairs % n_jobs else 0)
        specs.append(
            {
                "scenario": name,
                "seed": seed,
                "scene": j % maps,
                "pairs": k,
                "pair_seed": [seed, j, 991],
                "ompl_seed": seed * 1000 + j + 17,
                "expert": expert.to_dict(),
                "long": long.to_dict(),
            }
        )
    t0 = time.perf_counter()
    results = [r for _, r in make_executor("process", workers).run(quality_job, specs)]
    rows = [row for r in results for row in r["rows"]]
    ratio = np.array([r["cost"] / r["long_cost"] for r in rows if np.isfinite(r["long_cost"])])
    return {
        "pairs": len(rows),
        "long_expert": long.to_dict(),
        "wall_s": time.perf_counter() - t0,
        "unsolved_by_default": int(sum(r["unsolved"] for r in results)),
        "unsolved_by_long": int(sum(not np.isfinite(r["long_cost"]) for r in rows)),
        "ratio_mean": float(ratio.mean()) if len(ratio) else float("nan"),
        "ratio_max": float(ratio.max()) if len(ratio) else float("nan"),
        "ratio_min": float(ratio.min()) if len(ratio) else float("nan"),
        "within_5pct": int(np.sum(ratio <= QUALITY_TARGET)),
        "default_capped": int(sum(r["capped"] for r in rows)),
        "long_capped": int(sum(r["long_capped"] for r in rows)),
        "mean_time_s": float(np.mean([r["time_s"] for r in rows])) if rows else float("nan"),
        "mean_long_time_s": float(np.nanmean([r["long_time_s"] for r in rows])) if rows else float("nan"),
    }


# ----------------------------------------------------------------------------- report
def _hms(s: float) -> str:
    if not np.isfinite(s):
        return "n/a"
    s = int(round(s))
    return f"{s // 3600}h{(s % 3600) // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def report(res: dict[str, Any], workers: int) -> str:
    lines = [
        f"{'scen':<5}{'expert':<34}{'run':>7}{'wall':>8}{'pairs/s':>9}{'cpu/pair':>9}{'cpu/job':>8}{'repl':>5}"
        f"{'capped':>7}{'est(rate)':>11}{'est(cpu)':>10}{'target':>8}  ok",
    ]
    for name, r in res.items():
        t, e = r["throughput"], r["expert"]
        exp = f"{e['planner']} {e['iterations']} it, cap {e['time_limit']:g}s"
        ok = "yes" if t["full_estimate_s"] <= TARGET_S[name] else "NO"
        lines.append(
            f"{name:<5}{exp:<34}{t['maps']:>3}x{t['pairs']:<3}{t['wall_s']:>7.1f}s{t['pairs_per_s']:>9.2f}"
            f"{t['cpu_s_per_pair']:>8.2f}s{t['job_process_cpu_s']:>7.2f}s{t['replaced_pairs']:>5}{t['capped_pairs']:>7}"
            f"{_hms(t['full_estimate_rate_s']):>11}{_hms(t['full_estimate_s']):>10}{_hms(TARGET_S[name]):>8}  {ok}"
        )
    lines += [
        "",
        f"est(cpu)  = ({FULL_MAPS} job processes × cpu/job + {FULL_MAPS * FULL_PAIRS} pairs × cpu/pair) / {workers}"
        f" workers + {FULL_MAPS} × assembly CPU per scene: the full run on an idle {workers}-core machine",
        "  cpu/job = CPU of a job process without pairs (interpreter, imports, kernels, scene, planner; measured"
        " apart); cpu/pair = (worker CPU - jobs × cpu/job) / pairs, unsolved pairs' planning included",
        "est(rate) = 20000 pairs / the small run's pairs/s (its small jobs pay a process start each few pairs,"
        " and other processes share the cores: pessimistic)",
        "repl = unsolved pairs replaced by new draws; capped = pairs that stopped on the time cap",
    ]
    if not any(r.get("quality") for r in res.values()):
        return "\n".join(lines)
    lines += [
        "",
        f"{'scen':<5}{'pairs':>6}{'ref':>22}{'mean ratio':>12}{'max ratio':>11}{'min':>8}{'≤5%':>6}"
        f"{'capped':>8}{'t def':>8}{'t ref':>8}  ok (mean/max)",
    ]
    for name, r in res.items():
        q = r.get("quality")
        if not q:
            continue
        L = q["long_expert"]
        ok = "/".join("yes" if q["pairs"] and q[k] <= QUALITY_TARGET else "NO" for k in ("ratio_mean", "ratio_max"))
        lines.append(
            f"{name:<5}{q['pairs']:>6}{L['iterations']:>11} it, {L['time_limit']:>4g}s"
            f"{q['ratio_mean']:>12.4f}{q['ratio_max']:>11.4f}{q['ratio_min']:>8.4f}"
            f"{q['within_5pct']:>4}/{q['pairs']:<1}{q['default_capped']:>4}/{q['long_capped']:<3}"
            f"{q['mean_time_s']:>7.2f}s{q['mean_long_time_s']:>7.2f}s  {ok}"
        )
    lines.append(
        "ratio = default cost / reference cost (the same expert, longer budget and cap); capped = default/ref;"
        " t = mean planning wall time per pair"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["2d", "4d", "6d"])
    ap.add_argument("--maps", type=int, default=None, help="maps per scenario (default: per scenario, see SIZES)")
    ap.add_argument("--pairs", type=int, default=None, help="pairs per map")
    ap.add_argument("--quality-pairs", type=int, default=None, help="pairs compared against the long expert (0: skip)")
    ap.add_argument("--long-factor", type=float, default=10.0, help="reference budget = factor × default (and cap)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="smaller runs (a few minutes on 2 cores)")
    ap.add_argument("--expert-iters", type=int, default=None, help="override the default expert's budget")
    ap.add_argument("--expert-planner", default=None, help="override the default expert's planner")
    ap.add_argument("--out", default=None, help="write the results as JSON")
    args = ap.parse_args(argv)

    from pfdata.expert import default_expert

    sizes = QUICK if args.quick else SIZES
    print(
        f"python {platform.python_version()}, {os.cpu_count()} CPUs ({platform.processor() or platform.machine()}), "
        f"{args.workers} workers, load average {os.getloadavg()[0]:.2f}",
        flush=True,
    )
    results: dict[str, Any] = {}
    root = Path(tempfile.mkdtemp(prefix="bench-generate-"))
    try:
        for name in args.scenarios:
            maps, pairs, qp = sizes[name]
            maps, pairs = args.maps or maps, args.pairs or pairs
            qp = qp if args.quality_pairs is None else args.quality_pairs
            expert = default_expert(name, iterations=args.expert_iters, planner=args.expert_planner)
            r: dict[str, Any] = {"expert": expert.to_dict()}
            r["throughput"] = throughput(name, maps, pairs, args.seed, args.workers, expert, root)
            t = r["throughput"]
            print(
                f"{name}: {maps}x{pairs} pairs in {t['wall_s']:.1f} s ({t['pairs_per_s']:.2f} pairs/s, "
                f"{t['cpu_s_per_pair']:.2f} CPU-s/pair + {t['job_process_cpu_s']:.2f} CPU-s per job process, "
                f"{t['replaced_pairs']} replaced), 100x200 ≈ {_hms(t['full_estimate_s'])} on idle cores",
                flush=True,
            )
            if qp > 0:
                r["quality"] = quality(name, maps, qp, args.seed, args.workers, expert, args.long_factor)
                q = r["quality"]
                print(
                    f"{name}: quality on {q['pairs']} pairs: cost ratio mean {q['ratio_mean']:.4f}, "
                    f"max {q['ratio_max']:.4f} ({q['wall_s']:.1f} s)",
                    flush=True,
                )
            results[name] = r
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print()
    print(report(results, args.workers))
    if args.out:
        from pfdata.cliutil import write_text_atomic

        machine = {"cpus": os.cpu_count(), "cpu": platform.processor() or platform.machine(), "python": sys.version}
        write_text_atomic(args.out, json.dumps({"machine": machine, "workers": args.workers, **results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
