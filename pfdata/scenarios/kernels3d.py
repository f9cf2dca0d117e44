"""Compiled (numba) kernels of the ``6d`` scenario: forward kinematics and sphere collision.

The robot is a tree of ``L`` links; ``tpar[i]`` (3×4) is link ``i``'s fixed transform from its
parent with any fixed joint already folded in, ``dof[i]`` the index in ``q`` of its joint (-1 if
fixed), ``axis[i]`` its joint axis. Each link is covered by conservative spheres
``sph[start[i]:start[i+1]]`` (x, y, z, r in the link frame) inside a bounding sphere ``bound[i]``.
Obstacles are axis-aligned boxes ``(xmin, ymin, zmin, xmax, ymax, zmax)`` and vertical cylinders
``(cx, cy, zmin, zmax, r)``; the floor is z = 0 (links with ``floor[i]`` false are exempt: the base
stands on it). ``pairs`` lists the link pairs checked for self-collision.

Every check runs cheapest-first with early exit: bounding sphere of a link, then its spheres.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True)
def forward(q, parents, tpar, dof, axis, out):
    """World transforms (L, 3, 4) of every link for joint values ``q`` into ``out``."""
    for i in range(parents.shape[0]):
        j = dof[i]
        p = parents[i]
        # local = tpar[i] · Rot(axis, q_j) (or tpar[i] for a fixed joint); world = world[p] · local
        if j >= 0:
            c, s = math.cos(q[j]), math.sin(q[j])
            x, y, z = axis[i, 0], axis[i, 1], axis[i, 2]
            C = 1.0 - c
            r00, r01, r02 = c + x * x * C, x * y * C - z * s, x * z * C + y * s
            r10, r11, r12 = y * x * C + z * s, c + y * y * C, y * z * C - x * s
            r20, r21, r22 = z * x * C - y * s, z * y * C + x * s, c + z * z * C
        else:
            r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
        for a in range(3):
            if p < 0:
                m0, m1, m2, m3 = tpar[i, a, 0], tpar[i, a, 1], tpar[i, a, 2], tpar[i, a, 3]
            else:
                # row a of world[p] · tpar[i]
                w0, w1, w2 = out[p, a, 0], out[p, a, 1], out[p, a, 2]
                m0 = w0 * tpar[i, 0, 0] + w1 * tpar[i, 1, 0] + w2 * tpar[i, 2, 0]
                m1 = w0 * tpar[i, 0, 1] + w1 * tpar[i, 1, 1] + w2 * tpar[i, 2, 1]
                m2 = w0 * tpar[i, 0, 2] + w1 * tpar[i, 1, 2] + w2 * tpar[i, 2, 2]
                m3 = w0 * tpar[i, 0, 3] + w1 * tpar[i, 1, 3] + w2 * tpar[i, 2, 3] + out[p, a, 3]
            out[i, a, 0] = m0 * r00 + m1 * r10 + m2 * r20
            out[i, a, 1] = m0 * r01 + m1 * r11 + m2 * r21
            out[i, a, 2] = m0 * r02 + m1 * r12 + m2 * r22
            out[i, a, 3] = m3


@nb.njit(cache=True, inline="always")
def _apply(T, i, x, y, z):
    return (
        T[i, 0, 0] * x + T[i, 0, 1] * y + T[i, 0, 2] * z + T[i, 0, 3],
        T[i, 1, 0] * x + T[i, 1, 1] * y + T[i, 1, 2] * z + T[i, 1, 3],
        T[i, 2, 0] * x + T[i, 2, 1] * y + T[i, 2, 2] * z + T[i, 2, 3],
    )


@nb.njit(cache=True, inline="always")
def _sphere_hits(x, y, z, r, boxes, cyls, check_floor):
    """The ball (x, y, z, r) touches an obstacle (or the floor when ``check_floor``)."""
    if check_floor and z - r <= 0.0:
        return True
    rr = r * r
    for k in range(boxes.shape[0]):
        dx = max(boxes[k, 0] - x, 0.0, x - boxes[k, 3])
        dy = max(boxes[k, 1] - y, 0.0, y - boxes[k, 4])
        dz = max(boxes[k, 2] - z, 0.0, z - boxes[k, 5])
        if dx * dx + dy * dy + dz * dz <= rr:
            return True
    for k in range(cyls.shape[0]):
        dr = max(math.hypot(x - cyls[k, 0], y - cyls[k, 1]) - cyls[k, 4], 0.0)
        dz = max(cyls[k, 2] - z, 0.0, z - cyls[k, 3])
        if dr * dr + dz * dz <= rr:
            return True
    return False


@nb.njit(cache=True)
def _link_world_spheres(T, i, sph, start, ws):
    for s in range(start[i], start[i + 1]):
        ws[s, 0], ws[s, 1], ws[s, 2] = _apply(T, i, sph[s, 0], sph[s, 1], sph[s, 2])


@nb.njit(cache=True)
def config_free(
    q, lo, hi, parents, tpar, dof, axis, sph, start, bound, floor, pairs, boxes, cyls, env_on, pair_on, scratch
):
    """``q`` is inside the joint limits and the sphere model touches nothing.

    Only links with ``env_on[i]`` are checked against the scene and the floor, only pairs with
    ``pair_on[p]`` against each other (an edge check switches off what cannot collide).
    ``scratch`` = (T (L, 3, 4), world sphere centres (S, 3), per-link done flags, box ids, cyl ids).
    """
    T, ws, done, bsel, csel = scratch
    for j in range(q.shape[0]):
        if not (q[j] >= lo[j] and q[j] <= hi[j]):
            return False
    forward(q, parents, tpar, dof, axis, T)
    nl = parents.shape[0]
    for i in range(nl):
        done[i] = False
    empty_b = boxes[:0]
    empty_c = cyls[:0]
    # environment: the obstacles touching the link's bounding sphere, then the link's spheres
    for i in range(nl):
        if start[i + 1] == start[i] or not env_on[i]:
            continue
        bx, by, bz = _apply(T, i, bound[i, 0], bound[i, 1], bound[i, 2])
        br = bound[i, 3]
        nb_ = 0
        for kb in range(boxes.shape[0]):
            if _sphere_hits(bx, by, bz, br, boxes[kb : kb + 1], empty_c, False):
                bsel[nb_] = kb
                nb_ += 1
        nc_ = 0
        for kc in range(cyls.shape[0]):
            if _sphere_hits(bx, by, bz, br, empty_b, cyls[kc : kc + 1], False):
                csel[nc_] = kc
                nc_ += 1
        fl = floor[i] and bz - br <= 0.0
        if nb_ == 0 and nc_ == 0 and not fl:
            continue
        _link_world_spheres(T, i, sph, start, ws)
        done[i] = True
        for s in range(start[i], start[i + 1]):
            x, y, z, r = ws[s, 0], ws[s, 1], ws[s, 2], sph[s, 3]
            if fl and z - r <= 0.0:
                return False
            for m in range(nb_):
                if _sphere_hits(x, y, z, r, boxes[bsel[m] : bsel[m] + 1], empty_c, False):
                    return False
            for m in range(nc_):
                if _sphere_hits(x, y, z, r, empty_b, cyls[csel[m] : csel[m] + 1], False):
                    return False
    # self-collision: bounding spheres, then each sphere of a against b's bound, then b's spheres
    for p in range(pairs.shape[0]):
        if not pair_on[p]:
            continue
        a, b = pairs[p, 0], pairs[p, 1]
        ax, ay, az = _apply(T, a, bound[a, 0], bound[a, 1], bound[a, 2])
        bx, by, bz = _apply(T, b, bound[b, 0], bound[b, 1], bound[b, 2])
        rr = bound[a, 3] + bound[b, 3]
        if (ax - bx) ** 2 + (ay - by) ** 2 + (az - bz) ** 2 > rr * rr:
            continue
        if not done[a]:
            _link_world_spheres(T, a, sph, start, ws)
            done[a] = True
        for s in range(start[a], start[a + 1]):
            rr = sph[s, 3] + bound[b, 3]
            if (ws[s, 0] - bx) ** 2 + (ws[s, 1] - by) ** 2 + (ws[s, 2] - bz) ** 2 > rr * rr:
                continue
            if not done[b]:
                _link_world_spheres(T, b, sph, start, ws)
                done[b] = True
            for t in range(start[b], start[b + 1]):
                rr = sph[s, 3] + sph[t, 3]
                d2 = (ws[s, 0] - ws[t, 0]) ** 2 + (ws[s, 1] - ws[t, 1]) ** 2 + (ws[s, 2] - ws[t, 2]) ** 2
                if d2 <= rr * rr:
                    return False
    return True


@nb.njit(cache=True)
def _scratch(nl, ns, nb_, nc_):
    return (
        np.empty((nl, 3, 4)),
        np.empty((ns, 3)),
        np.zeros(nl, dtype=np.bool_),
        np.empty(max(nb_, 1), dtype=np.int64),
        np.empty(max(nc_, 1), dtype=np.int64),
    )


@nb.njit(cache=True)
def configs_valid(Q, lo, hi, parents, tpar, dof, axis, sph, start, bound, floor, pairs, boxes, cyls):
    """``(N,)`` validity of a batch ``Q`` of shape ``(N, dof)``."""
    nl = parents.shape[0]
    scratch = _scratch(nl, sph.shape[0], boxes.shape[0], cyls.shape[0])
    env_on = np.ones(nl, dtype=np.bool_)
    pair_on = np.ones(pairs.shape[0], dtype=np.bool_)
    out = np.empty(Q.shape[0], dtype=np.bool_)
    for n in range(Q.shape[0]):
        out[n] = config_free(
            Q[n],
            lo,
            hi,
            parents,
            tpar,
            dof,
            axis,
            sph,
            start,
            bound,
            floor,
            pairs,
            boxes,
            cyls,
            env_on,
            pair_on,
            scratch,
        )
    return out


@nb.njit(cache=True)
def link_sweeps(a, b, reach):
    """``(L,)`` bound on the path length of any point of each link along a → b:
    Σ_j |Δq_j| · reach[j, i] (``reach[j, i]``: distance bound of link i's points from joint j)."""
    out = np.zeros(reach.shape[1])
    for j in range(a.shape[0]):
        d = abs(b[j] - a[j])
        for i in range(reach.shape[1]):
            out[i] += d * reach[j, i]
    return out


@nb.njit(cache=True)
def edge_steps(a, b, reach, resolution):
    """Segments such that no robot point moves more than ``resolution`` per segment."""
    if resolution <= 0.0:
        return 1
    return max(1, int(math.ceil(link_sweeps(a, b, reach).max() / resolution)))


@nb.njit(cache=True, inline="always")
def _obstacle_distance(x, y, z, k, boxes, cyls):
    """Distance from the point to obstacle ``k`` (boxes first, then cylinders); 0 inside."""
    if k < boxes.shape[0]:
        dx = max(boxes[k, 0] - x, 0.0, x - boxes[k, 3])
        dy = max(boxes[k, 1] - y, 0.0, y - boxes[k, 4])
        dz = max(boxes[k, 2] - z, 0.0, z - boxes[k, 5])
        return math.sqrt(dx * dx + dy * dy + dz * dz)
    k -= boxes.shape[0]
    dr = max(math.hypot(x - cyls[k, 0], y - cyls[k, 1]) - cyls[k, 4], 0.0)
    dz = max(cyls[k, 2] - z, 0.0, z - cyls[k, 3])
    return math.hypot(dr, dz)


@nb.njit(cache=True)
def safe_step(q, parents, tpar, dof, axis, sph, start, bound, floor, pairs, boxes, cyls, sweep, cap, scratch):
    """How far (a fraction of the edge, at most ``cap``) the robot can move from ``q`` along an
    edge whose link ``i`` points move at most ``sweep[i]`` in total, with no sphere touching
    anything: ``min(clearance_i / sweep_i)`` over links and pairs; ``-1`` if ``q`` itself collides.

    Branch and bound: a link's spheres are only looked at for the obstacles its bounding sphere is
    closer to than the current best step allows.
    """
    T, ws, done, _, _ = scratch
    forward(q, parents, tpar, dof, axis, T)
    nl = parents.shape[0]
    nobs = boxes.shape[0] + cyls.shape[0]
    best = cap
    for i in range(nl):
        done[i] = False
    for i in range(nl):
        if start[i + 1] == start[i]:
            continue
        sw = sweep[i]
        bx, by, bz = _apply(T, i, bound[i, 0], bound[i, 1], bound[i, 2])
        br = bound[i, 3]
        for k in range(-1, nobs):
            if k < 0:
                if not floor[i]:
                    continue
                db = bz - br
            else:
                db = _obstacle_distance(bx, by, bz, k, boxes, cyls) - br
            if db > 0.0 and db >= best * sw:
                continue
            if not done[i]:
                _link_world_spheres(T, i, sph, start, ws)
                done[i] = True
            for s in range(start[i], start[i + 1]):
                if k < 0:
                    ds = ws[s, 2] - sph[s, 3]
                else:
                    ds = _obstacle_distance(ws[s, 0], ws[s, 1], ws[s, 2], k, boxes, cyls) - sph[s, 3]
                if ds <= 0.0:
                    return -1.0
                if ds < best * sw:
                    best = ds / sw
    for p in range(pairs.shape[0]):
        a, b = pairs[p, 0], pairs[p, 1]
        sw = sweep[a] + sweep[b]
        ax, ay, az = _apply(T, a, bound[a, 0], bound[a, 1], bound[a, 2])
        bx, by, bz = _apply(T, b, bound[b, 0], bound[b, 1], bound[b, 2])
        db = math.sqrt((ax - bx) ** 2 + (ay - by) ** 2 + (az - bz) ** 2) - bound[a, 3] - bound[b, 3]
        if db > 0.0 and db >= best * sw:
            continue
        if not done[a]:
            _link_world_spheres(T, a, sph, start, ws)
            done[a] = True
        if not done[b]:
            _link_world_spheres(T, b, sph, start, ws)
            done[b] = True
        for s in range(start[a], start[a + 1]):
            dsb = (
                math.sqrt((ws[s, 0] - bx) ** 2 + (ws[s, 1] - by) ** 2 + (ws[s, 2] - bz) ** 2) - sph[s, 3] - bound[b, 3]
            )
            if dsb > 0.0 and dsb >= best * sw:
                continue
            for t in range(start[b], start[b + 1]):
                d2 = (ws[s, 0] - ws[t, 0]) ** 2 + (ws[s, 1] - ws[t, 1]) ** 2 + (ws[s, 2] - ws[t, 2]) ** 2
                ds = math.sqrt(d2) - sph[s, 3] - sph[t, 3]
                if ds <= 0.0:
                    return -1.0
                if ds < best * sw:
                    best = ds / sw
    return best


@nb.njit(cache=True)
def edge_free(a, b, resolution, reach, lo, hi, parents, tpar, dof, axis, sph, start, bound, floor, pairs, boxes, cyls):
    """The straight joint-space motion a → b is free (sphere model).

    Both ends are checked first. Then the edge is walked from both ends towards the middle by
    conservative advancement: from each checked configuration the walk jumps as far as the
    clearance proves free (no link point moves more than its sphere's clearance), but at least
    one ``resolution`` step (no robot point moves more than ``resolution`` metres between two
    checked configurations), which is the only place a collision could be missed.
    """
    nl = parents.shape[0]
    scratch = _scratch(nl, sph.shape[0], boxes.shape[0], cyls.shape[0])
    all_env = np.ones(nl, dtype=np.bool_)
    all_pair = np.ones(pairs.shape[0], dtype=np.bool_)
    geo = (lo, hi, parents, tpar, dof, axis, sph, start, bound, floor, pairs, boxes, cyls)
    if not config_free(b, *geo, all_env, all_pair, scratch):
        return False
    if not config_free(a, *geo, all_env, all_pair, scratch):
        return False
    sweep = link_sweeps(a, b, reach)
    total = sweep.max()
    if total <= 0.0:
        return True
    min_step = 1.0 if resolution <= 0.0 else resolution / total
    kin = (parents, tpar, dof, axis, sph, start, bound, floor, pairs, boxes, cyls)
    q = np.empty(a.shape[0])
    t_lo, t_hi = 0.0, 1.0
    from_lo = True
    while t_lo < t_hi:
        t = t_lo if from_lo else t_hi
        for j in range(a.shape[0]):
            q[j] = a[j] + (b[j] - a[j]) * t
        h = safe_step(q, *kin, sweep, t_hi - t_lo, scratch)
        if h < 0.0:
            return False
        h = max(h, min_step)
        if from_lo:
            t_lo += h
        else:
            t_hi -= h
        from_lo = not from_lo
    return True


@nb.njit(cache=True)
def transforms_batch(Q, parents, tpar, dof, axis):
    """``(N, L, 3, 4)`` link transforms for a batch of configurations."""
    out = np.empty((Q.shape[0], parents.shape[0], 3, 4))
    for n in range(Q.shape[0]):
        forward(Q[n], parents, tpar, dof, axis, out[n])
    return out
