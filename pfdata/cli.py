"""``pfdata``: generate, inspect, validate, export and share expert-demonstration datasets."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from pfdata.errors import PFError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="pfdata", description=__doc__)
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

    g = sub.add_parser("generate", help="plan expert demonstrations into a dataset directory")
    g.add_argument("--scenario", required=True, help="2d, 4d or 6d")
    g.add_argument("--maps", type=int, required=True, help="number of scenes")
    g.add_argument("--pairs", type=int, required=True, help="(q_init, q_target) pairs per scene")
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--out", required=True, help="dataset directory (resumes an interrupted run)")
    g.add_argument("--workers", type=int, default=2, help="parallel processes (default 2)")
    g.add_argument("--executor", choices=("process", "serial"), default="process")
    g.add_argument("--pairs-per-job", type=int, default=None, help="pairs per job (default: a whole scene)")
    g.add_argument("--expert-planner", default=None, help="rrtstar, informedrrtstar, sorrtstar, bitstar, aorrtc")
    g.add_argument("--expert-iters", type=int, default=None, help="planner iterations per pair (the budget)")
    g.add_argument("--expert-time", type=float, default=None, help="safety cap in seconds per pair")
    g.add_argument("--spacing", type=float, default=None, help="max distance between stored configurations")
    g.add_argument("--no-progress", action="store_true")

    i = sub.add_parser("info", help="counts, splits, version, checksums")
    i.add_argument("dir")
    v = sub.add_parser("validate", help="exit != 0 when anything is corrupt or inconsistent")
    v.add_argument("dir")
    v.add_argument("--paths", action="store_true", help="also re-check every path for collisions")

    m = sub.add_parser("export-mcap", help="write the demonstrations as one MCAP file (JSON schema)")
    m.add_argument("dir")
    m.add_argument("--out", required=True)

    pu = sub.add_parser("push", help="validate, then upload to the Hugging Face hub")
    pu.add_argument("dir")
    pu.add_argument("repo_id")
    pu.add_argument("--revision", default=None)
    pl = sub.add_parser("pull", help="fetch a dataset from the hub (cache first)")
    pl.add_argument("repo_id")
    pl.add_argument("--revision", default=None)
    pl.add_argument("--out", default=None, help="copy the dataset into this directory")

    w = sub.add_parser("view", help="write a rerun recording of one scene's demonstrations")
    w.add_argument("dir")
    w.add_argument("--map", type=int, required=True, help="scene id")
    w.add_argument("--rrd", required=True, help="output .rrd file")
    return p


def _generate(a: argparse.Namespace) -> int:
    from pfdata.executor import make_executor
    from pfdata.expert import default_expert
    from pfdata.generate import generate, generation_params
    from pfdata.scenarios import check_name

    check_name(a.scenario)
    expert = default_expert(
        a.scenario, planner=a.expert_planner, iterations=a.expert_iters, time_limit=a.expert_time, spacing=a.spacing
    )
    params = generation_params(a.scenario, a.maps, a.pairs, a.seed, expert, a.pairs_per_job)
    out = generate(a.out, params, make_executor(a.executor, a.workers), progress=not a.no_progress)
    print(out)
    return 0


def _push(a: argparse.Namespace) -> int:
    from pfdata.dataset import push_dataset

    print(push_dataset(a.dir, a.repo_id, a.revision))
    return 0


def _pull(a: argparse.Namespace) -> int:
    from pfdata.dataset import validate
    from pfdata.hub import download, parse_source

    repo, rev = parse_source(a.repo_id)
    path = download(repo, "dataset", revision=a.revision or rev)
    validate(path)
    if a.out:
        out = Path(a.out)
        if out.exists() and any(out.iterdir()):
            raise PFError(f"--out {out} exists and is not empty")
        tmp = out.with_name(f".tmp-{out.name}")
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.copytree(path, tmp)
        if out.exists():
            out.rmdir()
        tmp.rename(out)
        path = out
    print(path)
    return 0


def _view(a: argparse.Namespace) -> int:
    try:
        from pfdata.view import run_view
    except ImportError as exc:
        raise PFError(f"the viewer is not available ({exc})") from exc
    return int(run_view(a) or 0)


def _main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    if a.cmd == "generate":
        return _generate(a)
    if a.cmd == "info":
        from pfdata.dataset import info_text

        print(info_text(a.dir))
        return 0
    if a.cmd == "validate":
        from pfdata.dataset import validate

        info = validate(a.dir, check_paths=a.paths)
        print(f"ok: {a.dir} ({info['codebase_version']}, {info['num_problems']} paths, {info['num_configs']} configs)")
        return 0
    if a.cmd == "export-mcap":
        from pfdata.mcap_export import export_mcap

        n = export_mcap(a.dir, a.out)
        print(f"{a.out}: {n} messages")
        return 0
    if a.cmd == "push":
        return _push(a)
    if a.cmd == "pull":
        return _pull(a)
    if a.cmd == "view":
        return _view(a)
    raise PFError(f"unknown command {a.cmd}")  # pragma: no cover - argparse stops it


def main(argv: list[str] | None = None) -> int:
    """Console entry point."""
    from pfdata.cliutil import run_cli

    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
