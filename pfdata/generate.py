"""Expert demonstration generation: independent per-scene (or per-chunk) jobs, resumable.

Each :class:`Job` plans ``num_pairs`` pairs of one scene in a fresh process seeded from
``(seed, scene_id, chunk)`` and writes one shard atomically to ``DIR/.work/``. A re-run of the
same command skips the shards that exist; when all exist, :func:`pfdata.dataset.write_dataset`
assembles the final files and writes ``meta/info.json`` last (the completion mark).
"""

from __future__ import annotations

import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pfdata.errors import PFError
from pfdata.executor import Executor, make_executor
from pfdata.expert import DEFAULT_EXPERT, Demonstration, Expert, ExpertConfig, default_expert, seed_ompl
from pfdata.scenarios import check_name, generate_scene, make_scenario

WORK = ".work"
PARAMS = "params.json"


def scene_seed(seed: int, scene_id: int) -> int:
    """The seed of scene ``scene_id`` of a dataset generated with ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(scene_id)]).generate_state(1, np.uint32)[0])


def job_seed(seed: int, scene_id: int, chunk: int) -> int:
    """The seed of OMPL (and of the pair generator) for one job."""
    return int(np.random.SeedSequence([int(seed), int(scene_id), int(chunk), 7]).generate_state(1, np.uint32)[0])


@dataclass(frozen=True)
class Job:
    """One unit of work (and of resume): ``num_pairs`` pairs of scene ``scene_id``."""

    work_dir: str
    scenario: str
    seed: int
    scene_id: int
    chunk: int
    first_pair: int
    num_pairs: int
    expert: dict[str, Any]
    max_replacements: int = 0

    @property
    def name(self) -> str:
        return f"scene-{self.scene_id:05d}-chunk-{self.chunk:03d}"

    @property
    def shard(self) -> Path:
        return Path(self.work_dir) / f"{self.name}.parquet"


def make_scene_scenario(name: str, seed: int, scene_id: int):
    """The scene and scenario of ``scene_id`` (deterministic in ``seed``)."""
    scene = generate_scene(name, scene_seed(seed, scene_id))
    return scene, make_scenario(name, scene)


def plan_pairs(job: Job) -> tuple[list[tuple[np.ndarray, np.ndarray, Demonstration]], int]:
    """Plan the job's pairs; a pair the expert cannot solve is replaced by the next one drawn."""
    from pfdata.problems import sample_pair

    _, sc = make_scene_scenario(job.scenario, job.seed, job.scene_id)
    expert = Expert(sc, ExpertConfig.from_dict(job.expert))
    rng = np.random.default_rng(job_seed(job.seed, job.scene_id, job.chunk))
    out, replaced = [], 0
    limit = job.max_replacements or 10 * job.num_pairs + 10
    while len(out) < job.num_pairs:
        a, b = sample_pair(sc, rng)
        demo = expert.solve(a, b)
        if demo is None:
            replaced += 1
            if replaced > limit:
                raise PFError(f"{job.name}: the expert failed on {replaced} pairs; raise its budget (--expert-iters)")
            continue
        out.append((a, b, demo))
    return out, replaced


def run_job(job: Job) -> str:
    """Run one job (in a fresh process): seed OMPL, plan, write the shard atomically."""
    from pfdata.dataset import write_shard

    seed_ompl(job_seed(job.seed, job.scene_id, job.chunk))
    t0 = time.perf_counter()
    demos, replaced = plan_pairs(job)
    write_shard(job, demos, replaced, time.perf_counter() - t0)
    return str(job.shard)


def _jobs(params: dict[str, Any], work: Path) -> list[Job]:
    per = params["pairs_per_job"]
    jobs = []
    for s in range(params["maps"]):
        for c, first in enumerate(range(0, params["pairs"], per)):
            n = min(per, params["pairs"] - first)
            jobs.append(Job(str(work), params["scenario"], params["seed"], s, c, first, n, params["expert"]))
    return jobs


def _check_out(out: Path, params: dict[str, Any]) -> bool:
    """Prepare ``out``; True when it already holds this very dataset, complete."""
    if out.exists() and not out.is_dir():
        raise PFError(f"--out {out} exists and is not a directory")
    info_file = out / "meta" / "info.json"
    work = out / WORK
    if info_file.exists():
        try:
            gen = json.loads(info_file.read_text()).get("generator")
        except (OSError, ValueError) as exc:
            raise PFError(f"{info_file} is unreadable ({exc}); remove {out} or choose another --out") from exc
        if gen != params:
            raise PFError(f"{out} already holds a dataset generated with other parameters: choose another --out")
        return True
    pfile = work / PARAMS
    if pfile.exists():
        try:
            old = json.loads(pfile.read_text())
        except ValueError:
            old = None
        if old != params:
            raise PFError(
                f"{out} holds an unfinished generation with other parameters: re-run it with the same ones, "
                "or choose another --out"
            )
        return False
    if out.exists() and any(p.name != WORK for p in out.iterdir()):
        raise PFError(f"--out {out} exists and is not empty (and is no pfdata generation): choose another --out")
    try:
        work.mkdir(parents=True, exist_ok=True)
        from pfdata.cliutil import write_text_atomic

        write_text_atomic(pfile, json.dumps(params, indent=1, sort_keys=True))
    except OSError as exc:
        raise PFError(f"cannot write to --out {out}: {exc.strerror or exc}") from exc
    return False


def generation_params(
    scenario: str,
    maps: int,
    pairs: int,
    seed: int,
    expert: ExpertConfig | None = None,
    pairs_per_job: int | None = None,
) -> dict[str, Any]:
    """The parameters that define a dataset (a re-run must give the same ones)."""
    check_name(scenario)
    if maps < 1:
        raise PFError(f"--maps must be >= 1, got {maps}")
    if pairs < 1:
        raise PFError(f"--pairs must be >= 1, got {pairs}")
    if pairs_per_job is not None and pairs_per_job < 1:
        raise PFError(f"--pairs-per-job must be >= 1, got {pairs_per_job}")
    if seed < 0:
        raise PFError(f"--seed must be >= 0, got {seed}")
    expert = (expert or DEFAULT_EXPERT.get(scenario) or default_expert(scenario)).check()
    return {
        "scenario": scenario,
        "maps": int(maps),
        "pairs": int(pairs),
        "seed": int(seed),
        "pairs_per_job": int(pairs_per_job or pairs),
        "expert": expert.to_dict(),
    }


def generate(
    out: str | Path,
    params: dict[str, Any],
    executor: Executor | None = None,
    progress: bool = True,
) -> Path:
    """Generate (or finish generating) the dataset of ``params`` into ``out``."""
    from tqdm import tqdm

    from pfdata.dataset import write_dataset

    out = Path(out)
    if _check_out(out, params):
        shutil.rmtree(out / WORK, ignore_errors=True)
        print(f"{out}: already complete", file=sys.stderr)
        return out
    work = out / WORK
    jobs = _jobs(params, work)
    todo = [j for j in jobs if not j.shard.exists()]
    executor = executor or make_executor("process", 2)
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), unit="job", disable=not progress, desc="generate")
    with bar:
        for _job, _res in executor.run(run_job, todo):
            bar.update(1)
    missing = [j.name for j in jobs if not j.shard.exists()]
    if missing:
        raise PFError(f"{len(missing)} job(s) produced no shard (first: {missing[0]})")
    write_dataset(out, params, jobs)
    shutil.rmtree(work, ignore_errors=True)
    return out


def job_as_dict(job: Job) -> dict[str, Any]:
    """A JSON-friendly view of a job (for logs and external executors)."""
    return asdict(job)
