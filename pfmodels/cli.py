"""``pfmodels``: train, evaluate, sample from and publish learned sampling distributions."""

from __future__ import annotations

import argparse
import json
import re
import shlex
import sys
from pathlib import Path

import numpy as np

from pfdata.cliutil import atomic_path, run_cli, write_text_atomic
from pfdata.errors import PFError


def _numbers(tokens: list[str], what: str) -> np.ndarray:
    parts = [p for t in tokens for p in re.split(r"[,\s]+", t.strip()) if p]
    try:
        return np.array([float(p) for p in parts], dtype=np.float64)
    except ValueError as exc:
        raise PFError(f"{what}: not a list of numbers: {' '.join(tokens)}") from exc


def _hparams(items: list[str]) -> dict:
    out = {}
    for it in items:
        key, sep, val = it.partition("=")
        if not sep or not key:
            raise PFError(f"--hp takes key=value, got {it!r}")
        try:
            out[key] = json.loads(val)
        except json.JSONDecodeError:
            out[key] = val
    return out


def _set_threads(n: int | None) -> None:
    if n is None:
        return
    if n < 1:
        raise PFError(f"--threads must be >= 1, got {n}")
    import torch

    torch.set_num_threads(n)


def cmd_train(args: argparse.Namespace) -> int:
    _set_threads(args.threads)
    from pfmodels.data import load_data
    from pfmodels.train import train

    data = load_data(args.data)
    command = "pfmodels " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["train"] else None
    summary = train(
        data,
        args.out,
        arch=args.arch,
        hparams=_hparams(args.hp),
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        progress=not args.no_progress,
        command=command,
    )
    print(f"best val NLL {summary['best_val_nll']:.4f} nats/dim at epoch {summary['best_epoch']}: {args.out}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    import pfmodels
    from pfmodels.data import load_data
    from pfmodels.evaluate import evaluate, table

    model = pfmodels.load(args.model)
    data = load_data(args.data, (args.split,))
    if data.meta["scenario"] != model.config["scenario"] or data.meta["dof"] != model.config["dof"]:
        raise PFError(f"model is for scenario {model.config['scenario']}, data is {data.meta['scenario']}")
    metrics = evaluate(model, data, args.split, n=args.n, problems=args.problems, radius=args.radius, seed=args.seed)
    metrics["model"] = str(args.model)
    metrics["data"] = str(args.data)
    print(table(metrics))
    if args.out:
        write_text_atomic(args.out, json.dumps(metrics, indent=1) + "\n")
    if args.card:
        src = Path(args.model)
        if not src.is_dir():
            raise PFError("--card needs MODEL to be a local model folder")
        model.save(src, card={"eval": {f"{args.split}_{k}": v for k, v in metrics.items() if isinstance(v, float)}})
    return 0


def cmd_sample(args: argparse.Namespace) -> int:
    import pfdata
    import pfmodels
    from pfmodels.condition import check_condition

    use_i, use_g = check_condition(args.condition)
    if args.n < 1:
        raise PFError(f"-n must be >= 1, got {args.n}")
    model = pfmodels.load(args.model)
    scenario = pfdata.scenario(args.scenario, scene=args.scene, flip_y=args.flip_y)
    model.check_scenario(scenario)
    start = goal = None
    if args.start is not None:
        start = scenario.check_configuration(_numbers(args.start, "--start"), "start")
    if args.goal is not None:
        goal = scenario.check_configuration(_numbers(args.goal, "--goal"), "goal")
    if use_i and start is None:
        raise PFError(f"--condition {args.condition} needs --start")
    if use_g and goal is None:
        raise PFError(f"--condition {args.condition} needs --goal")
    fig5 = bool(args.fig5 or args.rrd)
    if fig5 and (start is None or goal is None):
        raise PFError("--fig5 and --rrd draw every conditioning: give both --start and --goal")
    if args.rrd:
        from pfdata.view import check_rrd_path

        check_rrd_path(args.rrd)
    s = model.sampler(scenario, start, goal, condition=args.condition, seed=args.seed)
    Q = s.draw(args.n)
    free = float(np.mean(scenario.is_valid(Q)))
    print(f"{args.n} samples ({args.condition}), {free:.1%} collision-free, {s.nonfinite} non-finite replaced")
    if fig5:
        from pfmodels.views import LABELS, draw_fig5, free_fractions

        panels, _ = draw_fig5(model, scenario, start, goal, args.n, seed=args.seed)
        for p, f in free_fractions(scenario, panels).items():
            print(f"  {LABELS[p]:<28} {f:6.1%} collision-free")
    if args.out:
        with atomic_path(args.out) as tmp:
            with open(tmp, "wb") as f:
                np.save(f, Q)
    if args.png and args.fig5:
        from pfmodels.plot import plot_fig5

        plot_fig5(scenario, panels, start, goal, args.png, title=f"{args.scenario}: {args.n} samples per panel")
    elif args.png:
        from pfmodels.plot import plot_samples

        plot_samples(scenario, Q, start, goal, args.png, title=f"{args.scenario}: Q(q | {args.condition}), n={args.n}")
    if args.rrd:
        from pfmodels.views import write_fig5_rrd

        meta = {"model": str(args.model), "seed": int(args.seed), "scene": str(args.scene)}
        write_fig5_rrd(args.rrd, scenario, panels, start, goal, meta=meta)
    if not args.out and not args.png and not args.rrd:
        np.savetxt(sys.stdout, Q[: min(args.n, 10)], fmt="%.6g")
    return 0


def cmd_push(args: argparse.Namespace) -> int:
    from pfmodels.io import push_model

    ref = push_model(args.model_dir, args.repo_id, revision=args.revision, tag=args.tag)
    print(f"pushed {args.model_dir} to {args.repo_id}: {ref}")
    return 0


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pfmodels", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("train", help="train a model on a dataset (resumes an interrupted run in --out)")
    p.add_argument("--data", required=True, help="dataset directory or hub repo id")
    p.add_argument("--out", required=True, help="model folder (best model, metrics.jsonl, checkpoints/)")
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--batch-size", type=int, default=512)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument(
        "--arch", default="flow", help="architecture: flow (default), cvae (CVAE sampler) or mpnet (MPNet networks)"
    )
    p.add_argument(
        "--hp",
        action="extend",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="hyper-parameters (repeatable), e.g. blocks=8",
    )
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--threads", type=int, default=None, help="torch intra-op threads (default: torch's; 1 on a busy machine)"
    )
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("eval", help="held-out NLL and sample statistics against uniform")
    p.add_argument("model", help="model folder, hub repo id or pretrained:2d|4d|6d")
    p.add_argument("--data", required=True)
    p.add_argument("--split", default="test")
    p.add_argument("-n", type=int, default=500, help="samples per problem")
    p.add_argument("--problems", type=int, default=50, help="problems used for sample statistics")
    p.add_argument("--radius", type=float, default=None, help="coverage radius (default 5%% of the bounds' diagonal)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="write the metrics as JSON")
    p.add_argument("--card", action="store_true", help="record the metrics in the model folder's card")
    p.set_defaults(func=cmd_eval)

    p = sub.add_parser("sample", help="draw samples for one scene (and plot them)")
    p.add_argument("model")
    p.add_argument("--scenario", required=True)
    p.add_argument("--scene", required=True, help="PNG map (2d/4d) or JSON world (6d)")
    p.add_argument("--flip-y", action="store_true")
    p.add_argument("--start", nargs="+", help="start configuration (numbers, spaces or commas)")
    p.add_argument("--goal", nargs="+", help="goal configuration")
    p.add_argument("-n", type=int, default=1000)
    p.add_argument("--condition", default="all", help="all, init, goal or none")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="write the samples as .npy")
    p.add_argument("--png", help="write a plot of the samples (one panel; five with --fig5)")
    p.add_argument(
        "--fig5",
        action="store_true",
        help="the paper's Fig. 5: samples under all four conditionings and uniform (needs --start and --goal)",
    )
    p.add_argument("--rrd", help="write the Fig. 5 samples (every conditioning and uniform) as a rerun recording")
    p.set_defaults(func=cmd_sample)

    p = sub.add_parser("push", help="upload a model folder to the hub")
    p.add_argument("model_dir")
    p.add_argument("repo_id")
    p.add_argument("--revision")
    p.add_argument("--tag")
    p.set_defaults(func=cmd_push)
    return ap


def _main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    return args.func(args)


def main(argv: list[str] | None = None) -> int:
    """Console entry point."""
    return run_cli(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
