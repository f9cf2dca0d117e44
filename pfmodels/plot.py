"""The paper's Fig. 5 for one scene: where the learned distribution puts its samples."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pfdata.cliutil import atomic_path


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
