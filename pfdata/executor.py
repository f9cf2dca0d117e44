"""Executors: run independent generation jobs and yield their results as they finish.

A job is a small picklable spec and ``fn(job)`` returns a small picklable result (here: the
path of the shard file it wrote). Any engine that can map a function over picklable inputs can
run them (see ``docs/datasets.md`` for Ray / Dask sketches).

:class:`ProcessExecutor` runs every job in a fresh ``spawn``-ed process (``maxtasksperchild=1``):
OMPL's random generator is process-wide and can be seeded only once per process, so a fresh
process per job is what makes each job deterministic in its own seed.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator
from typing import Any, Protocol

from pfdata.errors import PFError


class Executor(Protocol):
    """Runs ``fn`` over ``jobs``; yields ``(job, result)`` in completion order."""

    def run(self, fn: Callable[[Any], Any], jobs: Iterable[Any]) -> Iterator[tuple[Any, Any]]: ...


class SerialExecutor:
    """Runs jobs one after another in this process (debugging; OMPL is seeded only once here,
    so only the first job of a process gets its own seed — use :class:`ProcessExecutor` for
    reproducible datasets)."""

    def run(self, fn: Callable[[Any], Any], jobs: Iterable[Any]) -> Iterator[tuple[Any, Any]]:
        for job in jobs:
            yield job, fn(job)


class ProcessExecutor:
    """Runs each job in a fresh spawned process, ``workers`` at a time."""

    def __init__(self, workers: int = 2) -> None:
        if workers < 1:
            raise PFError(f"--workers must be >= 1, got {workers}")
        self.workers = int(workers)

    def run(self, fn: Callable[[Any], Any], jobs: Iterable[Any]) -> Iterator[tuple[Any, Any]]:
        jobs = list(jobs)
        if not jobs:
            return
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool

        ctx = mp.get_context("spawn")
        # a fresh process per job (max_tasks_per_child=1); a worker that dies (e.g. a crash in a
        # native library) is an error here, not a job silently lost and a pool waiting forever
        with ProcessPoolExecutor(min(self.workers, len(jobs)), mp_context=ctx, max_tasks_per_child=1) as pool:
            futures = {pool.submit(fn, j): j for j in jobs}
            try:
                for f in as_completed(futures):
                    yield futures[f], f.result()
            except BrokenProcessPool as exc:
                for f in futures:
                    f.cancel()
                raise PFError(
                    "a worker process died (a crash in native code?); finished jobs are kept: re-run to resume"
                ) from exc


def make_executor(kind: str = "process", workers: int = 2) -> Executor:
    """``"process"`` (default) or ``"serial"``."""
    if kind == "process":
        return ProcessExecutor(workers)
    if kind == "serial":
        return SerialExecutor()
    raise PFError(f"unknown executor {kind!r}: choose process or serial")
