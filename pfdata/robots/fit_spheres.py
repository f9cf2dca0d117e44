"""Fit the conservative collision spheres of the TX90L + PR2 gripper and write ``spheres.npz``.

Run ``python -m pfdata.robots.fit_spheres`` after changing a mesh (the result is shipped).

Every link mesh is covered by spheres so that the union of the balls contains every triangle:
triangles are split until no edge is longer than ``max_edge``, their centroids are clustered
(k-means), and each cluster gets the (approximately) smallest ball around all the vertices of its
triangles. A ball is convex, so it contains each of its triangles entirely: whenever the exact mesh
touches an obstacle (or another link), some sphere does too. The model is conservative, never
optimistic; it only over-approximates by up to a sphere's bulge beyond the surface.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

#: Spheres per link (links without geometry get none). Chosen so that radii stay ≲ 3–5 cm on the
#: arm and ≲ 1.5 cm on the fingers while keeping the whole model near 150 spheres.
DEFAULT_COUNTS = {0: 24, 1: 24, 2: 28, 3: 18, 4: 18, 5: 8, 7: 6, 8: 5, 9: 2, 10: 5, 11: 2}
OUT = Path(__file__).resolve().parent / "spheres.npz"


def subdivide(v: np.ndarray, f: np.ndarray, max_edge: float) -> tuple[np.ndarray, np.ndarray]:
    """Split triangles along their longest edge until every edge is ≤ ``max_edge``.

    Returns per-triangle vertex positions ``(T, 3, 3)`` (the split triangles tile the originals).
    """
    tri = v[f]
    done = []
    while tri.shape[0]:
        e = np.linalg.norm(tri[:, [1, 2, 0]] - tri, axis=2)  # edge k: vertex k -> k+1
        long = e.max(axis=1) > max_edge
        done.append(tri[~long])
        tri, e = tri[long], e[long]
        k = e.argmax(axis=1)
        a = tri[np.arange(len(tri)), k]
        b = tri[np.arange(len(tri)), (k + 1) % 3]
        c = tri[np.arange(len(tri)), (k + 2) % 3]
        m = 0.5 * (a + b)
        tri = np.concatenate([np.stack([a, m, c], 1), np.stack([m, b, c], 1)])
    return np.concatenate(done)


def enclosing_ball(points: np.ndarray, iters: int = 200) -> tuple[np.ndarray, float]:
    """A near-minimal ball containing all ``points`` (Bădoiu–Clarkson); the radius is exact."""
    c = points.mean(axis=0)
    for i in range(iters):
        far = points[np.argmax(((points - c) ** 2).sum(1))]
        c = c + (far - c) / (i + 2)
    return c, float(np.sqrt(((points - c) ** 2).sum(1).max()))


def fit_link(v: np.ndarray, f: np.ndarray, count: int, max_edge: float = 0.01, seed: int = 0) -> np.ndarray:
    """``(count, 4)`` spheres (x, y, z, r) in the link frame covering every triangle of the mesh."""
    from scipy.cluster.vq import kmeans2

    tri = subdivide(v, f, max_edge)
    cent = tri.mean(axis=1)
    _, label = kmeans2(cent, count, minit="++", seed=np.random.default_rng(seed))
    out = []
    for k in np.unique(label):
        pts = tri[label == k].reshape(-1, 3)
        c, r = enclosing_ball(pts)
        out.append([*c, r * (1 + 1e-9) + 1e-9])
    return np.asarray(out)


def fit_all(counts: dict[int, int] | None = None, max_edge: float = 0.01) -> dict[str, np.ndarray]:
    """Spheres for every link of the packaged robot: ``{"spheres": (S, 4), "link": (S,) int}``."""
    from pfdata.kinematics import link_meshes

    counts = DEFAULT_COUNTS if counts is None else counts
    spheres, link = [], []
    for i, mesh in enumerate(link_meshes()):
        if mesh is None:
            continue
        s = fit_link(*mesh, counts[i], max_edge=max_edge, seed=i)
        spheres.append(s)
        link.append(np.full(len(s), i))
    return {"spheres": np.concatenate(spheres), "link": np.concatenate(link).astype(np.int32)}


def check_cover(spheres: np.ndarray, link: np.ndarray, max_edge: float = 0.01) -> float:
    """Largest distance of any (subdivided) triangle vertex outside every sphere of its link (≤ 0)."""
    from pfdata.kinematics import link_meshes

    worst = -np.inf
    for i, mesh in enumerate(link_meshes()):
        if mesh is None:
            continue
        pts = subdivide(*mesh, max_edge).reshape(-1, 3)
        s = spheres[link == i]
        d = np.sqrt(((pts[:, None, :] - s[None, :, :3]) ** 2).sum(-1)) - s[None, :, 3]
        worst = max(worst, float(d.min(axis=1).max()))
    return worst


def main(argv: list[str] | None = None) -> int:
    from pfdata.cliutil import atomic_path

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    res = fit_all()
    with atomic_path(args.out) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **res)
    s, lk = res["spheres"], res["link"]
    for i in np.unique(lk):
        r = s[lk == i, 3]
        print(f"link {i:2d}: {r.size:3d} spheres, radius {r.min():.3f}..{r.max():.3f} m")
    print(f"{len(s)} spheres -> {args.out}; worst uncovered vertex {check_cover(s, lk):.2e} m (must be <= 0)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
