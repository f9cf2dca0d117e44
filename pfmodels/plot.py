"""The paper's Fig. 5 for one scene: where the learned distribution puts its samples."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pfdata.cliutil import atomic_path
from pfdata.errors import PFError


def plot_samples(
    scenario: Any,
    Q: np.ndarray,
    start: np.ndarray | None,
    goal: np.ndarray | None,
    path: str | Path,
    title: str = "",
    max_arms: int = 150,
) -> Path:
    """Write a PNG: 2-D points on the map, 4-D arms drawn in the workspace, 6-D end effectors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name = scenario.name
    if name in ("2d", "4d"):
        fig, ax = plt.subplots(figsize=(6, 6))
        occ = scenario.scene.occupancy.astype(bool)
        h, w = occ.shape
        ax.imshow(np.where(occ, 0.25, 1.0), cmap="gray", vmin=0, vmax=1, extent=(0, w, h, 0), interpolation="nearest")
        if name == "2d":
            ax.scatter(Q[:, 0], Q[:, 1], s=3, c="tab:blue", alpha=0.4, label="samples")
            for q, c, lab in ((start, "tab:green", "start"), (goal, "tab:red", "goal")):
                if q is not None:
                    ax.scatter([q[0]], [q[1]], s=120, c=c, marker="*", edgecolors="k", label=lab, zorder=5)
        else:
            pts = scenario.link_points(Q[:max_arms])
            for p in pts:
                ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", alpha=0.15, lw=1)
            ax.scatter(Q[:, 0], Q[:, 1], s=2, c="tab:blue", alpha=0.3, label="samples (base)")
            for q, c, lab in ((start, "tab:green", "start"), (goal, "tab:red", "goal")):
                if q is not None:
                    p = scenario.link_points(q[None])[0]
                    ax.plot(p[:, 0], p[:, 1], "-o", color=c, lw=2.5, ms=3, label=lab, zorder=5)
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.set_aspect("equal")
    else:
        fig = plt.figure(figsize=(7, 6))
        ax = fig.add_subplot(projection="3d")
        cloud = scenario.point_cloud()
        ax.scatter(cloud[:, 0], cloud[:, 1], cloud[:, 2], s=1, c="0.5", alpha=0.3, label="obstacles")
        ee = getattr(scenario, "end_effector", None)
        if ee is not None:
            P = np.asarray(ee(Q))
            ax.scatter(P[:, 0], P[:, 1], P[:, 2], s=2, c="tab:blue", alpha=0.4, label="samples (end effector)")
            for q, c, lab in ((start, "tab:green", "start"), (goal, "tab:red", "goal")):
                if q is not None:
                    p = np.asarray(ee(q[None]))[0]
                    ax.scatter([p[0]], [p[1]], [p[2]], s=120, c=c, marker="*", label=lab)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or f"{name}: {len(Q)} samples")
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path


def _topdown_world(ax: Any, scene: Any) -> None:
    """A 3-D world seen from above: box footprints, cylinder discs and the robot base."""
    from matplotlib.patches import Circle, Rectangle

    for b in np.asarray(scene.boxes).reshape(-1, 6):
        ax.add_patch(Rectangle((b[0] - b[3] / 2, b[1] - b[4] / 2), b[3], b[4], color="0.6", alpha=0.6, lw=0))
    for c in np.asarray(scene.cylinders).reshape(-1, 5):
        ax.add_patch(Circle((c[0], c[1]), c[3], color="0.5", alpha=0.6, lw=0))
    ax.scatter([0.0], [0.0], s=60, c="k", marker="s", zorder=4)


def plot_fig5(
    scenario: Any,
    samples_by_cond: dict[str, np.ndarray],
    start: np.ndarray | None,
    goal: np.ndarray | None,
    path: str | Path,
    title: str = "",
    max_arms: int = 100,
) -> Path:
    """The paper's Fig. 5: one panel per entry of ``samples_by_cond`` (conditioning -> ``(n, dof)``),
    side by side, over the same scene. 2-D: the samples on the map; 4-D: the first ``max_arms``
    samples drawn as arms in the workspace and every sample's base; 6-D: the end effectors (FK)
    seen from above, over the obstacles' footprints. Each panel's title gives its fraction of
    collision-free samples."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pfdata.view import workspace_points
    from pfmodels.views import COLORS, LABELS

    if not samples_by_cond:
        raise PFError("plot_fig5 needs at least one panel")
    name = scenario.name
    k = len(samples_by_cond)
    fig, axes = plt.subplots(1, k, figsize=(4.2 * k, 4.9), squeeze=False, sharex=True, sharey=True)
    ends = [(q, c, lab) for q, c, lab in ((start, "tab:blue", "start"), (goal, "tab:red", "goal")) if q is not None]
    for ax, (cond, Q) in zip(axes[0], samples_by_cond.items(), strict=True):
        Q = np.asarray(Q, dtype=np.float64).reshape(-1, scenario.dof)
        color = np.asarray(COLORS.get(cond, (31, 119, 180))) / 255.0
        free = float(np.mean(scenario.is_valid(Q))) if len(Q) else float("nan")
        if name in ("2d", "4d"):
            occ = scenario.scene.occupancy.astype(bool)
            h, w = occ.shape
            ax.imshow(
                np.where(occ, 0.25, 1.0), cmap="gray", vmin=0, vmax=1, extent=(0, w, h, 0), interpolation="nearest"
            )
            if name == "4d":
                for p in scenario.link_points(Q[:max_arms]):
                    ax.plot(p[:, 0], p[:, 1], "-", color=color, alpha=0.25, lw=0.8)
            ax.scatter(Q[:, 0], Q[:, 1], s=2, color=color, alpha=0.5)
            for q, c, lab in ends:
                if name == "4d":
                    p = scenario.link_points(np.asarray(q, float)[None])[0]
                    ax.plot(p[:, 0], p[:, 1], "-o", color=c, lw=2.5, ms=3, label=lab, zorder=5)
                else:
                    ax.scatter([q[0]], [q[1]], s=120, c=c, marker="*", edgecolors="k", label=lab, zorder=5)
            ax.set_xlim(0, w)
            ax.set_ylim(h, 0)
        else:
            _topdown_world(ax, scenario.scene)
            P = workspace_points(scenario, Q)
            ax.scatter(P[:, 0], P[:, 1], s=2, color=color, alpha=0.5)
            for q, c, lab in ends:
                p = workspace_points(scenario, np.asarray(q, float)[None])[0]
                ax.scatter([p[0]], [p[1]], s=120, c=c, marker="*", edgecolors="k", label=lab, zorder=5)
            ax.set_xlabel("x (m)")
            ax.set_ylabel("y (m)")
        ax.set_aspect("equal")
        ax.set_title(f"{LABELS.get(cond, cond)}\n{free:.0%} collision-free", fontsize=9)
        ax.tick_params(labelsize=7)
    if ends:
        axes[0][0].legend(loc="upper right", fontsize=7)
    fig.suptitle(title or f"{name}: {max(len(v) for v in samples_by_cond.values())} samples per panel", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)
    return path
