"""Compiled (numba) collision kernels for occupancy maps, shared by ``2d`` and ``4d``.

Segments are traced exactly through the grid cells they cross (Amanatides & Woo's voxel
traversal), so no obstacle cell can be jumped whatever the segment length.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True, inline="always")
def point_free(occ, x, y):
    h, w = occ.shape
    if not (x >= 0.0 and y >= 0.0 and x < w and y < h):
        return False
    return occ[int(y), int(x)] == 0


@nb.njit(cache=True)
def segment_free(occ, x0, y0, x1, y1):
    """Every cell the segment (x0, y0)-(x1, y1) passes through is free and inside the map."""
    if not point_free(occ, x0, y0) or not point_free(occ, x1, y1):
        return False
    ix, iy = int(x0), int(y0)
    jx, jy = int(x1), int(y1)
    dx, dy = x1 - x0, y1 - y0
    if dx > 0:
        sx, tmx, tdx = 1, (ix + 1 - x0) / dx, 1.0 / dx
    elif dx < 0:
        sx, tmx, tdx = -1, (x0 - ix) / -dx, -1.0 / dx
    else:
        sx, tmx, tdx = 0, math.inf, math.inf
    if dy > 0:
        sy, tmy, tdy = 1, (iy + 1 - y0) / dy, 1.0 / dy
    elif dy < 0:
        sy, tmy, tdy = -1, (y0 - iy) / -dy, -1.0 / dy
    else:
        sy, tmy, tdy = 0, math.inf, math.inf
    steps = abs(jx - ix) + abs(jy - iy)
    h, w = occ.shape
    for _ in range(steps):
        if tmx < tmy:
            ix += sx
            tmx += tdx
        else:
            iy += sy
            tmy += tdy
        if ix < 0 or iy < 0 or ix >= w or iy >= h:
            return False
        if occ[iy, ix] != 0:
            return False
    return True


@nb.njit(cache=True)
def points_valid(occ, Q):
    out = np.empty(Q.shape[0], dtype=np.bool_)
    for i in range(Q.shape[0]):
        out[i] = point_free(occ, Q[i, 0], Q[i, 1])
    return out


@nb.njit(cache=True)
def point_edge(occ, ax, ay, bx, by, resolution):
    """Point-robot motion. ``resolution <= 0`` = exact cell traversal, else sampled."""
    if resolution <= 0.0:
        return segment_free(occ, ax, ay, bx, by)
    d = math.hypot(bx - ax, by - ay)
    n = max(1, int(math.ceil(d / resolution)))
    if not point_free(occ, bx, by):
        return False
    for i in range(n):
        t = i / n
        if not point_free(occ, ax + (bx - ax) * t, ay + (by - ay) * t):
            return False
    return True


@nb.njit(cache=True, inline="always")
def arm_free(occ, x, y, t1, t2, l1, l2):
    ex = x + l1 * math.cos(t1)
    ey = y + l1 * math.sin(t1)
    if not segment_free(occ, x, y, ex, ey):
        return False
    a = t1 + t2
    return segment_free(occ, ex, ey, ex + l2 * math.cos(a), ey + l2 * math.sin(a))


@nb.njit(cache=True)
def arms_valid(occ, Q, l1, l2):
    out = np.empty(Q.shape[0], dtype=np.bool_)
    for i in range(Q.shape[0]):
        out[i] = arm_free(occ, Q[i, 0], Q[i, 1], Q[i, 2], Q[i, 3], l1, l2)
    return out


@nb.njit(cache=True, inline="always")
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@nb.njit(cache=True)
def arm_edge(occ, ax, ay, a1, a2, bx, by, b1, b2, l1, l2, resolution):
    """Arm motion, checked at configurations where no arm point moves more than ``resolution``.

    Angles are interpolated the shortest way round. The displacement bound of any point of the
    arm is |Δbase| + (l1 + l2)|Δθ1| + l2|Δθ2|.
    """
    d1 = _wrap(b1 - a1)
    d2 = _wrap(b2 - a2)
    dx, dy = bx - ax, by - ay
    sweep = math.hypot(dx, dy) + (l1 + l2) * abs(d1) + l2 * abs(d2)
    n = max(1, int(math.ceil(sweep / resolution)))
    if not arm_free(occ, bx, by, b1, b2, l1, l2):
        return False
    if not arm_free(occ, ax, ay, a1, a2, l1, l2):
        return False
    for i in range(1, n):
        t = i / n
        if not arm_free(occ, ax + dx * t, ay + dy * t, a1 + d1 * t, a2 + d2 * t, l1, l2):
            return False
    return True
