"""The paper's Fig. 5 for one scene: samples under every conditioning, and uniform, side by side.

:func:`draw_fig5` draws ``n`` samples from Q(q | ω, q_init, q_target), Q(q | ω, q_init),
Q(q | ω, q_target) and Q(q | ω) (each with the same seed) and ``n`` uniform ones;
:func:`pfmodels.plot.plot_fig5` plots them as five panels and :func:`write_fig5_rrd` writes them
as a rerun recording (``pfmodels sample ... --rrd FILE.rrd``):

- ``world/scene``: the map image, or the 3-D world's boxes and cylinders (``pfdata.view``);
- ``world/start``, ``world/goal`` (4-D: also ``world/start_arm``, ``world/goal_arm``);
- ``world/samples/<panel>`` for ``all, init, goal, none, uniform``: one point per sample where
  ``pfdata.view.workspace_points`` draws a configuration (the point, the 4-D arm's base, the 6-D
  end effector), in the panel's colour, faint when the sample is in collision;
- 4-D: ``world/arms/<panel>``: the first ``max_arms`` samples drawn as arms (line strips);
- ``fig5/info``: n, seed, the model and each panel's fraction of collision-free samples.

The default blueprint shows one view per panel, each with the scene, start and goal.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from pfdata.errors import PFError

CONDITIONS = ("all", "init", "goal", "none")
PANELS = (*CONDITIONS, "uniform")
LABELS = {
    "all": "Q(q | ω, q_init, q_target)",
    "init": "Q(q | ω, q_init)",
    "goal": "Q(q | ω, q_target)",
    "none": "Q(q | ω)",
    "uniform": "uniform",
}
#: RGB per panel (matplotlib's tab10 purple, cyan, orange, green and gray).
COLORS = {
    "all": (148, 103, 189),
    "init": (23, 190, 207),
    "goal": (255, 127, 14),
    "none": (44, 160, 44),
    "uniform": (127, 127, 127),
}


def draw_fig5(
    model: Any, scenario: Any, start: np.ndarray, goal: np.ndarray, n: int, seed: int = 0
) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """``n`` samples per panel (the four conditionings with ``seed``, then uniform ones from ``seed``)
    and the number of non-finite model draws replaced per conditioning."""
    if start is None or goal is None:
        raise PFError("the Fig. 5 view needs both --start and --goal")
    if int(n) < 1:
        raise PFError(f"-n must be >= 1, got {n}")
    samples: dict[str, np.ndarray] = {}
    nonfinite: dict[str, int] = {}
    for cond in CONDITIONS:
        s = model.sampler(scenario, start, goal, condition=cond, seed=seed)
        samples[cond] = s.draw(int(n))
        nonfinite[cond] = int(s.nonfinite)
    samples["uniform"] = scenario.sample_uniform(np.random.default_rng(seed), int(n))
    return samples, nonfinite


def free_fractions(scenario: Any, samples: dict[str, np.ndarray]) -> dict[str, float]:
    """Per panel, the fraction of samples that are collision-free."""
    return {k: float(np.mean(scenario.is_valid(Q))) if len(Q) else float("nan") for k, Q in samples.items()}


def _blueprint(scenario: Any, panels: list[str]) -> Any:
    import rerun.blueprint as rrb

    view = rrb.Spatial3DView if scenario.name == "6d" else rrb.Spatial2DView
    common = ["+ /world/scene/**", "+ /world/start/**", "+ /world/goal/**", "+ /world/start_arm", "+ /world/goal_arm"]
    views = [
        view(
            origin="/world",
            name=LABELS.get(p, p),
            contents=[*common, f"+ /world/samples/{p}", f"+ /world/arms/{p}"],
        )
        for p in panels
    ]
    return rrb.Blueprint(rrb.Grid(*views, grid_columns=min(len(views), 3 if scenario.name == "6d" else 5)))


def write_fig5_rrd(
    path: str | os.PathLike,
    scenario: Any,
    samples: dict[str, np.ndarray],
    start: np.ndarray | None,
    goal: np.ndarray | None,
    meta: dict[str, Any] | None = None,
    max_arms: int = 150,
) -> Path:
    """Write the Fig. 5 recording of ``samples`` (panel -> ``(n, dof)``) to ``path``, atomically."""
    import rerun as rr

    from pfdata.view import (
        GOAL_COLOR,
        START_COLOR,
        arm_strips,
        check_rrd_path,
        log_configurations,
        log_scene,
        point_radius,
        recording_file,
        workspace_points,
    )

    path = check_rrd_path(path)
    if not samples:
        raise PFError("the Fig. 5 recording needs at least one panel of samples")
    panels = [p for p in PANELS if p in samples] + [p for p in samples if p not in PANELS]
    free = free_fractions(scenario, samples)
    r = point_radius(scenario)
    arm = scenario.name == "4d"
    with recording_file(path, recording_id=path.stem, blueprint=_blueprint(scenario, panels)) as rec:
        log_scene(rec, "world/scene", scenario.scene)
        for q, entity, color in ((start, "start", START_COLOR), (goal, "goal", GOAL_COLOR)):
            if q is None:
                continue
            q = np.asarray(q, dtype=np.float64).reshape(1, scenario.dof)
            log_configurations(rec, f"world/{entity}", scenario, q, color, 2.5 * r)
            if arm:
                rec.log(
                    f"world/{entity}_arm",
                    rr.LineStrips2D(arm_strips(scenario, q), colors=color, radii=0.8),
                    static=True,
                )
        for p in panels:
            Q = np.asarray(samples[p], dtype=np.float64).reshape(-1, scenario.dof)
            P = workspace_points(scenario, Q)
            ok = scenario.is_valid(Q) if len(Q) else np.zeros(0, bool)
            rgb = np.asarray(COLORS.get(p, (31, 119, 180)), np.uint8)
            colors = np.empty((len(Q), 4), np.uint8)
            colors[:, :3] = rgb
            colors[:, 3] = np.where(ok, 220, 50)
            arch = rr.Points3D if P.shape[1] == 3 else rr.Points2D
            rec.log(f"world/samples/{p}", arch(P, colors=colors, radii=r), static=True)
            if arm and len(Q):
                k = min(len(Q), int(max_arms))
                rec.log(
                    f"world/arms/{p}",
                    rr.LineStrips2D(arm_strips(scenario, Q[:k]), colors=colors[:k], radii=0.3),
                    static=True,
                )
        values = {
            "scenario": scenario.name,
            "n": int(max(len(v) for v in samples.values())),
            **{f"free_{p}": free[p] for p in panels},
            **{k: v for k, v in (meta or {}).items() if isinstance(v, str | int | float | bool)},
        }
        rec.log("fig5/info", rr.AnyValues(**values), static=True)
        lines = ["# Fig. 5: samples per conditioning", "", "| panel | samples | collision-free |", "|---|---|---|"]
        lines += [f"| {LABELS.get(p, p)} | {len(samples[p])} | {free[p]:.1%} |" for p in panels]
        rec.log("fig5/table", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)
    return path
