"""``pfbench report DIR``: the paper's Table 1 and Fig. 4 from ``DIR/results.parquet`` and ``curves.parquet``.

Writes ``DIR/table.md`` and ``DIR/fig_<scenario>.png``:

- Table 1: samples drawn to reach the node budget, μ ± σ per planner and scenario.
- Per scenario: success rate, invalid obstacles / connections, median first-solution time,
  samples and cost, final cost, median wall time.
- Learned vs uniform: each learned planner (``<base>-flow``, ``<base>-cvae``) against its uniform
  base on the same (scene, pair, repeat) runs: ratio of mean samples, ratio of median
  first-solution times, ratio of median first-solution costs (runs both solved).
- Fig. 4 panels: best cost, invalid connections, invalid obstacles and time against tree nodes;
  mean and 95 % confidence band (Student t) over runs; uniform solid, learned dotted, one colour
  per base planner.

Runs without a solution have infinite costs: they are left out of every cost statistic (the
table says how many), and count as never solved (infinite time) in first-solution time medians.
"""

from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from pfbench.planners import CONTRACT_COLUMNS
from pfdata.cliutil import atomic_path, write_text_atomic
from pfdata.errors import PFError

#: Base planners in table order, with the paper's labels.
BASE_ORDER = ("rrtstar", "birrtstar", "informedrrtstar")
BASE_LABELS = {"rrtstar": "RRT*", "birrtstar": "Bi.RRT*", "informedrrtstar": "In.RRT*"}
SAMPLER_ORDER = ("uniform", "flow", "cvae")
#: One colour per base planner (matplotlib's default cycle), others get the rest.
BASE_COLOURS = {"rrtstar": "C0", "birrtstar": "C1", "informedrrtstar": "C2"}
EXTRA_COLOURS = ("C3", "C4", "C5", "C6", "C7", "C8", "C9")
#: Line style per sampler: uniform solid, learned dotted (the paper), CVAE dash-dotted.
SAMPLER_STYLES = {"uniform": "-", "flow": ":", "cvae": "-."}
#: The Fig. 4 panels: curves column -> axis label.
PANELS = (
    ("best_cost", "best cost"),
    ("invalid_connections", "invalid connections"),
    ("invalid_obstacles", "invalid obstacles"),
    ("time_s", "time (s)"),
)
#: A curve point is drawn where at least this share of a planner's runs contribute to it.
MIN_SHARE = 0.5

RESULT_COLUMNS = CONTRACT_COLUMNS
CURVE_COLUMNS = ("run_id", "nodes", "time_s", "samples", "invalid_obstacles", "invalid_connections", "best_cost")


# ------------------------------------------------------------------ names
def split_planner(name: str) -> tuple[str, str]:
    """``"rrtstar-flow"`` -> ``("rrtstar", "flow")``; unknown names (e.g. ``mpnet``) -> ``(name, "own")``."""
    base, _, suffix = name.partition("-")
    if base in BASE_LABELS:
        return base, suffix or "uniform"
    return name, "own"


def planner_label(name: str) -> str:
    """The paper's label: ``RRT*``, ``RRT* flow``, ...; other planners keep their name."""
    base, sampler = split_planner(name)
    if base not in BASE_LABELS:
        return name
    return BASE_LABELS[base] + ("" if sampler == "uniform" else f" {sampler}")


def planner_order(names) -> list[str]:
    """Planners in table order: by base (RRT*, Bi.RRT*, In.RRT*, others), uniform before learned."""

    def key(n: str):
        base, sampler = split_planner(n)
        b = BASE_ORDER.index(base) if base in BASE_ORDER else len(BASE_ORDER)
        s = SAMPLER_ORDER.index(sampler) if sampler in SAMPLER_ORDER else len(SAMPLER_ORDER)
        return (b, base, s, n)

    return sorted(set(names), key=key)


def planner_colour(name: str, extras: dict[str, str]) -> str:
    base, _ = split_planner(name)
    if base in BASE_COLOURS:
        return BASE_COLOURS[base]
    if base not in extras:
        extras[base] = EXTRA_COLOURS[len(extras) % len(EXTRA_COLOURS)]
    return extras[base]


# ------------------------------------------------------------------ reading
def read_results(out: str | Path) -> tuple[list[dict[str, Any]], dict[str, np.ndarray]]:
    """Rows of ``results.parquet`` (dicts) and the columns of ``curves.parquet`` (numpy arrays)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    out = Path(out)
    if not out.is_dir():
        raise PFError(f"no such benchmark directory: {out}")
    res_p, cur_p = out / "results.parquet", out / "curves.parquet"
    for p in (res_p, cur_p):
        if not p.is_file():
            raise PFError(f"{out} has no {p.name} (run `pfbench run ... --out {out}` first)")
    try:
        table = pq.read_table(res_p)
        curves = pq.read_table(cur_p)
    except (pa.ArrowException, OSError) as exc:
        raise PFError(f"cannot read the results in {out}: {str(exc).splitlines()[0]}") from exc
    missing = [c for c in RESULT_COLUMNS if c not in table.column_names]
    if missing:
        raise PFError(f"{res_p} lacks the columns {', '.join(missing)}")
    missing = [c for c in CURVE_COLUMNS if c not in curves.column_names]
    if missing:
        raise PFError(f"{cur_p} lacks the columns {', '.join(missing)}")
    if table.num_rows == 0:
        raise PFError(f"{res_p} holds no runs")
    rows = table.to_pylist()
    cols = {c: curves.column(c).to_numpy(zero_copy_only=False) for c in CURVE_COLUMNS}
    return rows, cols


def read_settings(out: Path) -> dict[str, Any]:
    """``DIR/benchmark.json`` (written by ``pfbench run``), or ``{}``."""
    p = out / "benchmark.json"
    if not p.is_file():
        return {}
    try:
        data = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        return {}
    return data if isinstance(data, dict) else {}


# ------------------------------------------------------------------ statistics
def _arr(rows: list[dict], key: str) -> np.ndarray:
    return np.array([float(r[key]) if r[key] is not None else math.inf for r in rows], dtype=np.float64)


def mean_std(x: np.ndarray) -> tuple[float, float]:
    """Mean and sample standard deviation (ddof 1; NaN for fewer than 2 values)."""
    if len(x) == 0:
        return math.nan, math.nan
    return float(np.mean(x)), float(np.std(x, ddof=1)) if len(x) > 1 else math.nan


def ci95(x: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, half-width of the 95 % Student-t interval and count over finite values along ``axis``."""
    from scipy.special import stdtrit  # inverse Student-t CDF (scipy.stats takes seconds to import)

    finite = np.isfinite(x)
    n = finite.sum(axis=axis)
    xs = np.where(finite, x, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = xs.sum(axis=axis) / n
        dev = np.where(finite, x - np.expand_dims(mean, axis), 0.0)
        var = (dev**2).sum(axis=axis) / (n - 1)
        t = stdtrit(np.maximum(n - 1, 1).astype(np.float64), 0.975)
        half = np.where(n > 1, t * np.sqrt(var / n), 0.0)
    return mean, half, n


def _median(x: np.ndarray) -> float:
    return float(np.median(x)) if len(x) else math.nan


def _ratio(a: float, b: float) -> float:
    if not (math.isfinite(a) and math.isfinite(b)) or b <= 0:
        return math.nan
    return a / b


# ------------------------------------------------------------------ formatting
def _count(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{x:,.0f}"


def _pm(m: float, s: float, fmt=_count) -> str:
    if not math.isfinite(m):
        return "—"
    return fmt(m) if not math.isfinite(s) else f"{fmt(m)} ± {fmt(s)}"


def _num(x: float, digits: int = 2) -> str:
    if math.isnan(x):
        return "—"
    if math.isinf(x):
        return "∞"
    return f"{x:,.{digits}f}"


def _secs(x: float) -> str:
    if math.isnan(x):
        return "—"
    if math.isinf(x):
        return "∞"
    return f"{x * 1000:.1f} ms" if x < 1.0 else f"{x:.2f} s"


def _ratio_s(x: float) -> str:
    return "—" if not math.isfinite(x) else f"{x:.3f}"


def _table(header: list[str], body: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in body]
    return out


def _name(p: str) -> str:
    label = planner_label(p)
    return f"{label} (`{p}`)" if label != p else f"`{p}`"


# ------------------------------------------------------------------ the table
def group(rows: list[dict]) -> dict[str, dict[str, list[dict]]]:
    """``{scenario: {planner: [rows]}}``."""
    g: dict[str, dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        g[r["scenario"]][r["planner"]].append(r)
    return g


def comparisons(rows: list[dict]) -> list[dict[str, Any]]:
    """Each learned planner against its uniform base on the same (scene, pair, repeat) runs."""
    out = []
    for scenario, by_planner in sorted(group(rows).items()):
        for p in planner_order(by_planner):
            base, sampler = split_planner(p)
            if sampler in ("uniform", "own") or base not in by_planner:
                continue
            learned = {(r["scene"], r["pair"], r["repeat"]): r for r in by_planner[p]}
            uniform = {(r["scene"], r["pair"], r["repeat"]): r for r in by_planner[base]}
            keys = sorted(set(learned) & set(uniform))
            if not keys:
                continue
            L = [learned[k] for k in keys]
            U = [uniform[k] for k in keys]
            both = [i for i in range(len(keys)) if L[i]["success"] and U[i]["success"]]
            fl, fu = _arr(L, "first_solution_cost"), _arr(U, "first_solution_cost")
            both_first = [i for i in range(len(keys)) if math.isfinite(fl[i]) and math.isfinite(fu[i])]
            out.append(
                {
                    "scenario": scenario,
                    "planner": p,
                    "base": base,
                    "matched": len(keys),
                    "samples_ratio": _ratio(float(_arr(L, "samples").mean()), float(_arr(U, "samples").mean())),
                    "samples_median_ratio": _ratio(_median(_arr(L, "samples")), _median(_arr(U, "samples"))),
                    "first_time_ratio": _ratio(
                        _median(_arr(L, "first_solution_time_s")), _median(_arr(U, "first_solution_time_s"))
                    ),
                    "first_cost_ratio": _ratio(_median(fl[both_first]), _median(fu[both_first]))
                    if both_first
                    else math.nan,
                    "first_cost_pairs": len(both_first),
                    "final_cost_ratio": _ratio(
                        _median(_arr(L, "final_cost")[both]), _median(_arr(U, "final_cost")[both])
                    )
                    if both
                    else math.nan,
                    "final_cost_pairs": len(both),
                }
            )
    return out


#: How the notes under a table explain runs that stopped before the node budget.
STOP_WHY = {
    "time_limit": "hit the time limit",
    "planner": "ended on their own, e.g. MPNet once its neural planner has a path",
    "unrecorded": "ended for a reason the run did not record",
}


def planner_stats(rs: list[dict]) -> dict[str, Any]:
    """The per-planner statistics of one scenario's table."""
    samples = _arr(rs, "samples")
    nodes = _arr(rs, "nodes")
    budget = np.array([float(r.get("budget") or r["nodes"]) for r in rs])
    fcost = _arr(rs, "final_cost")
    first_cost = _arr(rs, "first_solution_cost")
    solved = np.isfinite(fcost)
    return {
        "runs": len(rs),
        "solved": int(solved.sum()),
        "short": int((nodes < budget).sum()),
        "stops": Counter(
            str(r.get("stop_reason") or "unrecorded") for r, n, b in zip(rs, nodes, budget, strict=True) if n < b
        ),
        "samples": mean_std(samples),
        "invalid_obstacles": float(_arr(rs, "invalid_obstacles").mean()),
        "invalid_connections": float(_arr(rs, "invalid_connections").mean()),
        "other": float(np.mean([float(r.get("other_samples") or 0) for r in rs])),
        "informed_rejections": float(np.mean([float(r.get("informed_rejections") or 0) for r in rs])),
        "first_time": _median(_arr(rs, "first_solution_time_s")),
        "first_samples": _median(_arr(rs, "first_solution_samples")[np.isfinite(first_cost)]),
        "first_cost": _median(first_cost[np.isfinite(first_cost)]),
        "final_cost": mean_std(fcost[solved]),
        "wall": _median(_arr(rs, "wall_time_s")),
        "sampling_share": float(np.sum(_arr(rs, "sampling_time_s")) / max(np.sum(_arr(rs, "wall_time_s")), 1e-12)),
    }


def render_table(rows: list[dict], settings: dict[str, Any] | None = None) -> str:
    """The Markdown of ``table.md``."""
    settings = settings or {}
    g = group(rows)
    scenarios = sorted(g)
    planners = planner_order(r["planner"] for r in rows)
    budgets = sorted({int(r.get("budget") or r["nodes"]) for r in rows})
    lines = ["# pfbench results", ""]
    lines.append(
        f"{len(rows)} runs; scenarios {', '.join(scenarios)}; node budget {', '.join(f'{b:,}' for b in budgets)}."
    )
    for s in scenarios:
        rs = [r for r in rows if r["scenario"] == s]
        n_sc = len({r["scene"] for r in rs})
        n_pair = len({(r["scene"], r["pair"]) for r in rs})
        n_rep = len({r["repeat"] for r in rs})
        lines.append(
            f"- `{s}`: {n_sc} scene(s), {n_pair} start/goal pair(s) in all, {n_rep} repeat(s), "
            f"{len({r['planner'] for r in rs})} planner(s)."
        )
    if settings.get("model"):
        lines.append(f"- learned sampler model: `{settings['model']}`")
    if settings.get("command"):
        lines.append(f"- command: `{settings['command']}`")
    lines += [
        "",
        "## Table 1: samples drawn to reach the node budget (μ ± σ)",
        "",
        "`samples` counts every configuration the planner drew: those that added a node, those in "
        "collision (invalid obstacles), free ones whose connection collided (invalid connections) and "
        "free ones that added no node for another reason (`other`: a repeated configuration). Each "
        "went to the collision checker (the paper's count). Informed RRT*'s proposals outside the "
        "informed set are rejected inside the sampler before any check and reported apart "
        "(`informed rejections`).",
        "",
    ]
    body = []
    for p in planners:
        cells = [_name(p)]
        for s in scenarios:
            rs = g[s].get(p, [])
            cells.append(_pm(*mean_std(_arr(rs, "samples"))) + f" (n={len(rs)})" if rs else "—")
        body.append(cells)
    lines += _table(["planner", *scenarios], body)
    notes = []
    for s in scenarios:
        lines += ["", f"## Scenario `{s}`", ""]
        body = []
        for p in planner_order(g[s]):
            st = planner_stats(g[s][p])
            body.append(
                [
                    _name(p),
                    str(st["runs"]),
                    f"{st['solved'] / st['runs']:.0%} ({st['solved']}/{st['runs']})",
                    _pm(*st["samples"]),
                    _count(st["invalid_obstacles"]),
                    _count(st["invalid_connections"]),
                    _count(st["other"]),
                    _count(st["informed_rejections"]),
                    _secs(st["first_time"]),
                    _count(st["first_samples"]),
                    _num(st["first_cost"]),
                    _pm(*st["final_cost"], fmt=_num) + ("" if st["solved"] == st["runs"] else f" (n={st['solved']})"),
                    _secs(st["wall"]),
                    f"{st['sampling_share']:.1%}",
                ]
            )
            if st["short"]:
                why = ", ".join(
                    f"{n} {STOP_WHY.get(r, STOP_WHY['unrecorded'])}" for r, n in sorted(st["stops"].items())
                )
                notes.append(
                    f"`{s}` {p}: {st['short']} of {st['runs']} runs stopped before the node budget "
                    f"({why}); their samples count only up to there."
                )
        lines += _table(
            [
                "planner",
                "runs",
                "success",
                "samples μ ± σ",
                "invalid obstacles μ",
                "invalid connections μ",
                "other μ",
                "informed rejections μ",
                "median first-solution time",
                "median first-solution samples",
                "median first-solution cost",
                "final cost μ ± σ",
                "median wall time",
                "sampling share",
            ],
            body,
        )
    comps = comparisons(rows)
    if comps:
        lines += [
            "",
            "## Learned vs uniform sampling (same scene, pair and repeat)",
            "",
            "Ratios learned ÷ uniform of the same base planner over the runs both did: samples = ratio of "
            "means (the paper's), and of medians (less swayed by a few long unsolved runs); "
            "first-solution time = ratio of medians (an unsolved run counts as never solved); "
            "costs = ratio of medians over the runs both solved (n).",
            "",
        ]
        body = [
            [
                f"`{c['scenario']}`",
                _name(c["planner"]),
                f"`{c['base']}`",
                str(c["matched"]),
                _ratio_s(c["samples_ratio"]),
                _ratio_s(c["samples_median_ratio"]),
                _ratio_s(c["first_time_ratio"]),
                f"{_ratio_s(c['first_cost_ratio'])} (n={c['first_cost_pairs']})",
                f"{_ratio_s(c['final_cost_ratio'])} (n={c['final_cost_pairs']})",
            ]
            for c in comps
        ]
        lines += _table(
            [
                "scenario",
                "planner",
                "vs",
                "runs",
                "samples ratio",
                "median samples ratio",
                "median first-solution time ratio",
                "median first-solution cost ratio",
                "median final cost ratio",
            ],
            body,
        )
    unsolved = sum(1 for r in rows if not r["success"])
    lines += ["", "## Notes", ""]
    lines.append(
        f"- {unsolved} of {len(rows)} runs found no solution (cost ∞). They are left out of every cost "
        "column (final cost shows n when some are missing) and count as never solved (∞) in the "
        "first-solution time medians; success = a solution at the end of the run."
    )
    lines.append(
        "- Times are wall-clock seconds on the machine that ran the benchmark; `sampling share` = time "
        "inside the sampler (draws, condition encoding) ÷ run wall time, over all runs."
    )
    lines += [f"- {n}" for n in notes]
    figs = [f"`fig_{s}.png`" for s in scenarios]
    lines.append(
        f"- Figures ({', '.join(figs)}): mean over runs with a 95 % t-interval band, against tree nodes; "
        f"a point is drawn where at least {MIN_SHARE:.0%} of a planner's runs contribute (best cost: runs "
        "with a solution by then)."
    )
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ figures
def curve_matrix(curves: dict[str, np.ndarray], run_ids: list[str], column: str) -> tuple[np.ndarray, np.ndarray]:
    """``(grid, M)``: node counts and a (runs × grid) matrix of ``column`` (NaN where a run has no row)."""
    ids = curves["run_id"]
    sel = np.isin(ids, run_ids)
    nodes = curves["nodes"][sel].astype(np.int64)
    grid = np.unique(nodes)
    M = np.full((len(run_ids), len(grid)), np.nan)
    index = {r: i for i, r in enumerate(run_ids)}
    rows = np.array([index[r] for r in ids[sel]], dtype=np.int64)
    cols = np.searchsorted(grid, nodes)
    M[rows, cols] = curves[column][sel].astype(np.float64)  # later rows of a run win (final totals)
    return grid, M


def plot_scenario(scenario: str, by_planner: dict[str, list[dict]], curves: dict[str, np.ndarray], path: Path) -> Path:
    """The four Fig. 4 panels of one scenario, as one PNG."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 3.6), constrained_layout=True)
    extras: dict[str, str] = {}
    for p in planner_order(by_planner):
        run_ids = [r["run_id"] for r in by_planner[p]]
        _, sampler = split_planner(p)
        colour = planner_colour(p, extras)
        style = SAMPLER_STYLES.get(sampler, "--")
        for ax, (col, _) in zip(axes, PANELS, strict=True):
            grid, M = curve_matrix(curves, run_ids, col)
            mean, half, n = ci95(M, axis=0)
            keep = n >= max(1, math.ceil(MIN_SHARE * len(run_ids)))
            if not keep.any():
                continue
            x, m, h = grid[keep], mean[keep], half[keep]
            ax.plot(x, m, style, color=colour, lw=1.8, label=planner_label(p))
            ax.fill_between(x, m - h, m + h, color=colour, alpha=0.18, lw=0)
    for ax, (_, label) in zip(axes, PANELS, strict=True):
        ax.set_xlabel("nodes")
        ax.set_title(label)
        ax.grid(alpha=0.3)
    handles, labels = axes[-1].get_legend_handles_labels()
    if not handles:
        handles, labels = axes[1].get_legend_handles_labels()
    if handles:
        axes[0].legend(handles, labels, fontsize=8)
    fig.suptitle(f"scenario {scenario}: mean and 95 % CI over runs")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


# ------------------------------------------------------------------ entry points
def write_report(out: str | Path) -> tuple[Path, list[Path]]:
    """(Re)write ``DIR/table.md`` and ``DIR/fig_<scenario>.png``; returns their paths."""
    out = Path(out)
    rows, curves = read_results(out)
    table = out / "table.md"
    write_text_atomic(table, render_table(rows, read_settings(out)))
    figs = []
    for scenario, by_planner in sorted(group(rows).items()):
        figs.append(plot_scenario(scenario, by_planner, curves, out / f"fig_{scenario}.png"))
    return table, figs


def main(args: Any) -> int:
    """Entry point of ``pfbench report DIR`` (``args.dir``)."""
    table, figs = write_report(args.dir)
    print(table.read_text(), end="")
    print(f"wrote {table} and {', '.join(str(f) for f in figs)}")
    return 0
