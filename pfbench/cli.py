"""``pfbench``: run the node-budget benchmark, report it, replay runs, the demo and the perf figures.

pfbench run --scenario X [--scenes FILE ...] [--envs E] --pairs P --repeats R --budget NODES
            --planners LIST [--model MODEL] --out DIR [--seed S] [--workers W] [--rrd]
pfbench report DIR
pfbench replay FILE.rrd
pfbench demo [--out DIR]
pfbench perf [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path
from typing import Any

from pfdata.cliutil import run_cli, write_text_atomic
from pfdata.errors import PFError

SCENARIOS = ("2d", "4d", "6d")
#: Settings that must not change between a benchmark directory's runs (else resuming would mix them).
FIXED_SETTINGS = ("scenario", "budget", "seed", "time_limit")
DEMO_PLANNERS = "rrtstar,rrtstar-flow,birrtstar,birrtstar-flow,informedrrtstar,informedrrtstar-flow"
DEMO_MODEL = "pretrained:2d"


def _say(line: str) -> None:
    print(line, flush=True)


# ------------------------------------------------------------------ run: inputs
def planner_list(text: str) -> list[str]:
    """``"rrtstar, rrtstar-flow"`` -> ``["rrtstar", "rrtstar-flow"]`` (checked, no duplicates)."""
    from pfbench.planners import parse_planner

    names = [p.strip() for p in text.split(",") if p.strip()]
    if not names:
        raise PFError("--planners is empty: give a comma-separated list, e.g. rrtstar,rrtstar-flow")
    seen = set()
    for p in names:
        parse_planner(p)
        if p in seen:
            raise PFError(f"planner {p} is listed twice in --planners")
        seen.add(p)
    return names


def read_problems(path: str, dof: int) -> list[tuple[list[float], list[float]]]:
    """Start/goal pairs of a ``--problems`` JSON file: ``[{"start": [...], "goal": [...]}, ...]``
    (or ``{"pairs": [...]}``); sizes and numbers are checked here, collisions per scene later."""
    p = Path(path)
    if not p.is_file():
        raise PFError(f"problems file not found: {path}")
    try:
        data = json.loads(p.read_text())
    except UnicodeDecodeError as exc:
        raise PFError(f"{path}: not a text file") from exc
    except json.JSONDecodeError as exc:
        raise PFError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc
    if isinstance(data, dict):
        data = data.get("pairs")
    if not isinstance(data, list) or not data:
        raise PFError(f'{path}: expected a non-empty list of {{"start": [...], "goal": [...]}} objects')
    out = []
    for i, item in enumerate(data):
        if not isinstance(item, dict) or "start" not in item or "goal" not in item:
            raise PFError(f'{path}: pair {i} must be an object with "start" and "goal"')
        qs = []
        for what in ("start", "goal"):
            q = item[what]
            if not isinstance(q, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in q):
                raise PFError(f"{path}: pair {i} {what} must be a list of numbers")
            if len(q) != dof:
                raise PFError(f"{path}: pair {i} {what} has {len(q)} values, the scenario has {dof} dof")
            if not all(math.isfinite(float(v)) for v in q):
                raise PFError(f"{path}: pair {i} {what} has non-finite values")
            qs.append([float(v) for v in q])
        out.append((qs[0], qs[1]))
    return out


def _check_model(source: str, planners: list[str], scenario) -> None:
    """Load a model once here so that a wrong model is a one-line error before any run."""
    import pfmodels

    model = pfmodels.load(source)
    arch = str(model.config.get("arch"))
    for p in planners:
        want = planner_arch(p)
        if want != arch:
            raise PFError(f"planner {p} needs a {want} model, --model {source} is a {arch} model")
    model.check_scenario(scenario)


def planner_arch(planner: str) -> str:
    """The model architecture a learned planner draws from (``rrtstar-flow`` -> ``flow``, ``mpnet``)."""
    from pfbench.planners import LEARNED_SUFFIXES, parse_planner

    base, sampler = parse_planner(planner)
    return LEARNED_SUFFIXES.get(sampler, base)


def model_sources(values: list[str] | str | None, planners: list[str], scenario: str) -> dict[str, str]:
    """Planner -> model source, from ``--model [ARCH=]SOURCE`` (repeatable).

    A source without ``ARCH=`` serves the planners of its own architecture (read from its
    config); a learned planner without a model of its architecture gets the shipped default
    ``pretrained:<scenario>`` (flow) or ``pretrained:<scenario>-<arch>``.
    """
    import pfmodels
    from pfbench.planners import needs_model

    if isinstance(values, str):
        values = [values]
    by_arch: dict[str, str] = {}
    for v in values or []:
        arch, sep, src = v.partition("=")
        if sep and arch and "/" not in arch and ":" not in arch:
            by_arch[arch] = src
        else:
            by_arch.setdefault(str(pfmodels.load(v).config.get("arch")), v)
    out = {}
    for p in planners:
        if needs_model(p):
            arch = planner_arch(p)
            out[p] = by_arch.get(arch, f"pretrained:{scenario}" if arch == "flow" else f"pretrained:{scenario}-{arch}")
    return out


def _check_models(models: dict[str, str], scenario) -> None:
    by_source: dict[str, list[str]] = {}
    for p, src in models.items():
        by_source.setdefault(src, []).append(p)
    for src, ps in by_source.items():
        _check_model(src, ps, scenario)


def build_tasks(args: argparse.Namespace, planners: list[str]) -> list:
    """The runs of ``pfbench run``: :func:`pfbench.runner.make_tasks`, or the ``--problems`` pairs."""
    from pfbench.problems import scene_specs
    from pfbench.runner import _scenario, expand_tasks, make_tasks

    if args.scenes and args.envs is not None:
        raise PFError("give either --scenes FILE ... or --envs E, not both")
    if args.repeats < 1:
        raise PFError(f"--repeats must be >= 1, got {args.repeats}")
    if args.budget < 2:
        raise PFError(f"--budget must be >= 2 nodes, got {args.budget}")
    if not args.time_limit > 0:
        raise PFError(f"--time-limit must be > 0 seconds, got {args.time_limit}")
    if args.workers < 1:
        raise PFError(f"--workers must be >= 1, got {args.workers}")
    models = model_sources(args.model, planners, args.scenario)
    if args.problems is None:
        if args.pairs is None:
            raise PFError("give --pairs P (or --problems FILE)")
        if args.pairs < 1:
            raise PFError(f"--pairs must be >= 1, got {args.pairs}")
        specs = scene_specs(args.scenario, args.envs, args.seed, args.scenes)
        _check_models(models, _scenario(specs[0]))
        return make_tasks(
            args.scenario,
            planners,
            args.pairs,
            args.repeats,
            args.budget,
            seed=args.seed,
            envs=args.envs,
            scenes=args.scenes,
            model=models,
            rrd=args.rrd,
            time_limit=args.time_limit,
        )
    specs = scene_specs(args.scenario, args.envs if args.envs is not None else 1, args.seed, args.scenes)
    pairs = read_problems(args.problems, _scenario(specs[0]).dof)
    if args.pairs is not None:
        if not 1 <= args.pairs <= len(pairs):
            raise PFError(f"--pairs must be between 1 and the {len(pairs)} pairs of {args.problems}, got {args.pairs}")
        pairs = pairs[: args.pairs]
    _check_models(models, _scenario(specs[0]))

    def checked_pairs(spec, sc):
        out = []
        for i, (s, g) in enumerate(pairs):
            where = f"{args.problems} pair {i} on scene {spec.source}"
            out.append((sc.check_configuration(s, f"{where}: start"), sc.check_configuration(g, f"{where}: goal")))
        return out

    return expand_tasks(
        specs, checked_pairs, planners, args.repeats, args.budget, args.seed, models, args.rrd, args.time_limit
    )


# ------------------------------------------------------------------ run: resuming safely
def _same_q(a: Any, b: Any) -> bool:
    try:
        return all(math.isclose(float(x), float(y), rel_tol=1e-9, abs_tol=1e-12) for x, y in zip(a, b, strict=True))
    except (TypeError, ValueError):
        return False


def check_resume(tasks: list, out: Path, settings: dict[str, Any]) -> dict[str, Any]:
    """Refuse to resume into ``out`` with other settings; returns the settings to record."""
    from pfbench.planners import needs_model
    from pfbench.runner import model_digest_of

    done = [t for t in tasks if (out / "rows" / f"{t.run_id}.json").is_file()]
    old = {}
    p = out / "benchmark.json"
    if p.is_file():
        try:
            old = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise PFError(f"corrupt {p}: {exc}") from exc
    has_rows = (out / "rows").is_dir() and any((out / "rows").glob("*.json"))
    if has_rows and old:
        for k in FIXED_SETTINGS:
            if k in old and old[k] != settings[k]:
                raise PFError(
                    f"{out} holds runs made with {k} = {old[k]}, not {settings[k]}: use another --out or the same {k}"
                )
    for t in done:
        f = out / "rows" / f"{t.run_id}.json"
        try:
            row = json.loads(f.read_text())["row"]
        except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError) as exc:
            raise PFError(f"corrupt run record {f}: delete it to rerun that run") from exc
        same = (
            int(row.get("seed", -1)) == t.seed
            and int(row.get("budget", -1)) == t.budget
            and row.get("scene_source") == t.spec.source
            and _same_q(row.get("start"), t.start)
            and _same_q(row.get("goal"), t.goal)
        )
        if not same:
            raise PFError(
                f"{out} already holds run {t.run_id} for another problem (scene, pair, seed or budget): "
                "use another --out"
            )
        if needs_model(t.planner) and "model" in row and row["model"] != t.model:
            raise PFError(
                f"{out} holds run {t.run_id} made with the model {row['model']}, not {t.model}: use another --out"
            )
        if needs_model(t.planner) and row.get("model_digest") not in (None, model_digest_of(t.model)):
            raise PFError(
                f"{out} holds run {t.run_id} made with other weights for {t.model} ({row['model_digest']}, now "
                f"{model_digest_of(t.model)}): use another --out, or delete those rows to rerun them"
            )
    merged = dict(old)
    merged.update({k: v for k, v in settings.items() if v is not None or k not in merged})
    models = dict(m.split("=", 1) for m in (old.get("model") or "").split(",") if "=" in m)
    models.update(dict(m.split("=", 1) for m in (settings["model"] or "").split(",") if "=" in m))
    merged["model"] = ",".join(f"{a}={m}" for a, m in sorted(models.items())) or None
    return merged


def run(args: argparse.Namespace) -> Path:
    """``pfbench run``: plan every task not done yet, then collect and report. Returns DIR."""
    from pfbench import report
    from pfbench.runner import clear_cache, collect, run_benchmark

    clear_cache()  # one benchmark command = one load of each model (what its rows' digests describe)
    planners = planner_list(args.planners)
    tasks = build_tasks(args, planners)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise PFError(f"--out {out} exists and is not a directory")
    settings = {
        "scenario": args.scenario,
        "budget": int(args.budget),
        "seed": int(args.seed),
        "time_limit": float(args.time_limit),
        "model": _models_setting(tasks),
        "command": getattr(args, "command_line", None),
    }
    settings = check_resume(tasks, out, settings)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "benchmark.json", json.dumps(settings, indent=1) + "\n")
    n_scenes = len({t.spec.index for t in tasks})
    n_pairs = len({t.pair for t in tasks})
    _say(
        f"pfbench run: {len(tasks)} runs ({n_scenes} scene(s) × {n_pairs} pair(s) × {args.repeats} repeat(s) × "
        f"{len(planners)} planner(s)), budget {args.budget:,} nodes, {args.workers} worker(s) -> {out}"
    )
    if args.rrd:
        missing = [t for t in tasks if (out / "rows" / f"{t.run_id}.json").is_file()]
        missing = [t for t in missing if not (out / "runs" / f"{t.run_id}.rrd").is_file()]
        if missing:
            _say(f"note: {len(missing)} run(s) done earlier without --rrd keep no recording (e.g. {missing[0].run_id})")
    ran = run_benchmark(tasks, out, workers=args.workers, progress=_say)
    res, cur = collect(out, {t.run_id for t in tasks})
    table, figs = report.write_report(out)
    _say(f"{ran} run(s) done; wrote {res}, {cur}, {table}, {', '.join(str(f) for f in figs)}")
    if args.rrd:
        _say(f"recordings: {out / 'runs'}/<run_id>.rrd (open one with `pfbench replay FILE.rrd`)")
    print()
    print(table.read_text(), end="", flush=True)
    return out


def _models_setting(tasks: list) -> str | None:
    """The models of a benchmark as one string (``ARCH=SOURCE`` joined by commas), for resume checks."""
    pairs = sorted({(planner_arch(t.planner), t.model) for t in tasks if t.model})
    return ",".join(f"{a}={m}" for a, m in pairs) or None


# ------------------------------------------------------------------ other commands
def cmd_run(args: argparse.Namespace) -> int:
    run(args)
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from pfbench import report

    return report.main(args)


def cmd_replay(args: argparse.Namespace) -> int:
    from pfbench import replay

    return replay.main(args)


def cmd_demo(args: argparse.Namespace) -> int:
    """A small 2-D benchmark on the shipped model, with recordings; prints the table."""
    from pfmodels.io import resolve

    try:
        resolve(args.model)
    except PFError as exc:
        hint = " (it is trained with `pfmodels train` and shipped in pfmodels/pretrained/2d/)"
        raise PFError(f"pfbench demo needs the model {args.model}: {exc}" + hint) from exc
    ns = argparse.Namespace(
        scenario="2d",
        scenes=None,
        envs=args.envs,
        pairs=args.pairs,
        problems=None,
        repeats=1,
        budget=args.budget,
        planners=DEMO_PLANNERS,
        model=args.model,
        out=args.out,
        seed=args.seed,
        workers=args.workers,
        rrd=True,
        time_limit=120.0,
        command_line=args.command_line,
    )
    run(ns)
    return 0


def cmd_perf(args: argparse.Namespace) -> int:
    from pfbench import perf

    return perf.main(args)


class _Parser(argparse.ArgumentParser):
    """argparse whose usage errors are one-line ``error: ...`` messages (exit 2, via ``run_cli``)."""

    def error(self, message: str):  # type: ignore[override]
        raise PFError(f"{self.prog}: {message}")


def parser() -> argparse.ArgumentParser:
    from pfbench.runner import default_workers

    ap = _Parser(
        prog="pfbench",
        description="RRT*-family planners with uniform and learned samplers: benchmark, report, replay.",
    )
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run planners on the same problems (resumable), then write the report")
    p.add_argument("--scenario", required=True, choices=SCENARIOS)
    p.add_argument("--scenes", nargs="+", metavar="FILE", help="scene files (PNG maps for 2d/4d, JSON for 6d)")
    p.add_argument("--envs", type=int, help="without --scenes: generate E unseen scenes from --seed")
    p.add_argument("--pairs", type=int, help="start/goal pairs per scene")
    p.add_argument(
        "--problems",
        metavar="FILE",
        help='JSON start/goal pairs [{"start": [...], "goal": [...]}, ...] used on every scene instead of drawn ones',
    )
    p.add_argument("--repeats", type=int, default=1, help="runs per pair and planner (different seeds)")
    p.add_argument("--budget", type=int, default=10_000, help="tree nodes per run (default 10000)")
    p.add_argument("--planners", required=True, help="comma list, e.g. rrtstar,rrtstar-flow,birrtstar")
    p.add_argument(
        "--model",
        action="append",
        metavar="[ARCH=]MODEL",
        help="model for the -flow/-cvae/mpnet planners (repeatable): directory, hub repo id or pretrained:NAME; "
        "default pretrained:<scenario> (flow) and pretrained:<scenario>-<arch>",
    )
    p.add_argument("--out", required=True, help="benchmark directory (resumes the runs already there)")
    p.add_argument("--seed", type=int, default=0, help="scenes, pairs and run seeds (default 0)")
    p.add_argument("--workers", type=int, default=default_workers(), help="worker processes")
    p.add_argument("--rrd", action="store_true", help="write DIR/runs/<run_id>.rrd per run")
    p.add_argument("--time-limit", type=float, default=300.0, help="seconds per run before it stops (default 300)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("report", help="(re)write DIR/table.md and DIR/fig_*.png from DIR/*.parquet")
    p.add_argument("dir")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("replay", help="open a run recording in the rerun viewer")
    p.add_argument("file", metavar="FILE.rrd")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("demo", help="a small 2-D run on the shipped model: table, figures, .rrd recordings")
    p.add_argument("--out", default="pfbench-demo", help="output directory (default ./pfbench-demo)")
    p.add_argument("--model", default=DEMO_MODEL, help=f"model (default {DEMO_MODEL})")
    p.add_argument("--envs", type=int, default=3, help="scenes (default 3)")
    p.add_argument("--pairs", type=int, default=2, help="pairs per scene (default 2)")
    p.add_argument("--budget", type=int, default=2500, help="tree nodes per run (default 2500)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=default_workers())
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("perf", help="the performance figures of the issues, measured side by side, as JSON")
    p.add_argument("--out", metavar="FILE.json", help="also write the JSON here")
    for s in SCENARIOS:
        p.add_argument(f"--model{s}", metavar="MODEL", help=f"flow model for {s} (default pretrained:{s} if shipped)")
    p.add_argument("--repeats", type=int, default=3, help="repeats of each timed planner run (median)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--quick", action="store_true", help="tiny sizes (checks that everything runs; figures not meaningful)"
    )
    p.set_defaults(func=cmd_perf)
    return ap


def _main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser().parse_args(argv)
    args.command_line = "pfbench " + shlex.join(argv)
    return args.func(args)


def main(argv: list[str] | None = None) -> int:
    """Console entry point (``pfbench``)."""
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
