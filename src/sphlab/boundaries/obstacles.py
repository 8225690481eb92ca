"""Solid obstacles inside the box: discs and polygons (rectangles are polygons).

A particle that ends a step inside an obstacle is reflected across the obstacle's nearest
surface with the wall rule: the normal component of its position is mirrored (it ends as
far outside as it was inside), its normal velocity is multiplied by -beta, the tangential
velocity is kept. For a disc the surface normal is radial; for a polygon it is the outward
normal of the nearest edge. If a particle is still inside after that (a deep penetration,
or a concave corner), it is put on the nearest surface point, a hair (1e-9 x the box size)
outside, so that no particle is ever inside an obstacle at the end of a step.

Geometry is passed to the kernels as arrays: discs (n, 3) = (cx, cy, r); polygon vertices
(m, 2), counter-clockwise, with offsets (n_poly + 1,) into them, and a flag per edge for
edges lying on a box wall (not a reachable surface: an obstacle standing on the floor is
never left through its base).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_EPS = 1e-9  # relative offset off a surface after the fallback projection


def obstacle_arrays(obstacles, box=None):
    """(discs, vertices, offsets, exposed) from config ObstacleConfig objects.

    Outlines come counter-clockwise from ``ObstacleConfig.vertices`` (:mod:`sphlab.geometry`). exposed[i] is False for the edge ending at vertex
    i when that edge lies on a wall of ``box`` (xmin, xmax, ymin, ymax): such an edge is
    not a surface the fluid can reach, so no particle is reflected across it.
    """
    discs, verts, offsets = [], [], [0]
    for ob in obstacles:
        if ob.type == "disc":
            discs.append((ob.x, ob.y, ob.r))
            continue
        verts.extend(ob.vertices())  # rectangles and polygons, counter-clockwise
        offsets.append(len(verts))
    verts_a = np.array(verts, dtype=np.float64).reshape(-1, 2)
    exposed = np.ones(len(verts), dtype=np.bool_)
    if box is not None:
        for q in range(len(offsets) - 1):
            a, b = offsets[q], offsets[q + 1]
            for i in range(a, b):
                j = i - 1 if i > a else b - 1
                for axis, wall in ((0, box[0]), (0, box[1]), (1, box[2]), (1, box[3])):
                    if verts_a[i, axis] == wall and verts_a[j, axis] == wall:
                        exposed[i] = False
    return (np.array(discs, dtype=np.float64).reshape(-1, 3), verts_a,
            np.array(offsets, dtype=np.int64), exposed)


@njit(cache=True)
def _inside_polygon(px, py, verts, a, b):
    inside = False
    j = b - 1
    for i in range(a, b):
        xi, yi = verts[i, 0], verts[i, 1]
        xj, yj = verts[j, 0], verts[j, 1]
        if (yi > py) != (yj > py):
            xc = xi + (py - yi) * (xj - xi) / (yj - yi)
            if px < xc:
                inside = not inside
        j = i
    return inside


@njit(cache=True)
def _nearest_edge(px, py, verts, exposed, a, b):
    """(distance, outward normal nx, ny, foot point fx, fy, edge start ax, ay) of the
    exposed edge nearest to (px, py), for a counter-clockwise polygon."""
    best = math.inf
    out = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    j = b - 1
    for i in range(a, b):
        if not exposed[i]:
            j = i
            continue
        ax, ay = verts[j, 0], verts[j, 1]
        bx, by = verts[i, 0], verts[i, 1]
        ex, ey = bx - ax, by - ay
        length2 = ex * ex + ey * ey
        s = ((px - ax) * ex + (py - ay) * ey) / length2
        s = min(max(s, 0.0), 1.0)
        fx, fy = ax + s * ex, ay + s * ey
        dist = math.hypot(px - fx, py - fy)
        if dist < best:
            length = math.sqrt(length2)
            best = dist
            out = (dist, ey / length, -ex / length, fx, fy, ax, ay)
        j = i
    return out


@njit(cache=True)
def inside_any(px, py, discs, verts, offsets):
    for d in range(discs.shape[0]):
        if (px - discs[d, 0]) ** 2 + (py - discs[d, 1]) ** 2 < discs[d, 2] ** 2:
            return True
    for q in range(offsets.shape[0] - 1):
        if _inside_polygon(px, py, verts, offsets[q], offsets[q + 1]):
            return True
    return False


@njit(cache=True)
def _just_outside(fx, fy, nx, ny, verts, a, b, eps):
    """A point a hair off the surface point (fx, fy) that is outside the polygon: along the
    edge normal first, else (at a concave vertex) along one of 16 fixed directions."""
    px, py = fx + eps * nx, fy + eps * ny
    if not _inside_polygon(px, py, verts, a, b):
        return px, py
    for m in range(16):
        ang = 2.0 * math.pi * m / 16.0
        qx, qy = fx + 10.0 * eps * math.cos(ang), fy + 10.0 * eps * math.sin(ang)
        if not _inside_polygon(qx, qy, verts, a, b):
            return qx, qy
    return px, py


@njit(cache=True)
def _reflect_one(px, py, u, v, discs, verts, offsets, exposed, beta, scale):
    for d in range(discs.shape[0]):
        cx, cy, r = discs[d, 0], discs[d, 1], discs[d, 2]
        dx, dy = px - cx, py - cy
        dist = math.hypot(dx, dy)
        if dist < r:
            if dist > 0.0:
                nx, ny = dx / dist, dy / dist
            else:
                nx, ny = 0.0, 1.0
            px, py = cx + nx * (2.0 * r - dist), cy + ny * (2.0 * r - dist)
            vn = u * nx + v * ny
            u, v = u - (1.0 + beta) * vn * nx, v - (1.0 + beta) * vn * ny
    for q in range(offsets.shape[0] - 1):
        a, b = offsets[q], offsets[q + 1]
        if _inside_polygon(px, py, verts, a, b):
            dist, nx, ny, fx, fy, ax, ay = _nearest_edge(px, py, verts, exposed, a, b)
            depth = nx * (ax - px) + ny * (ay - py)  # distance to the edge's line, > 0 inside
            px, py = px + 2.0 * depth * nx, py + 2.0 * depth * ny
            vn = u * nx + v * ny
            u, v = u - (1.0 + beta) * vn * nx, v - (1.0 + beta) * vn * ny
            if _inside_polygon(px, py, verts, a, b):  # concave corner: onto the surface
                dist, nx, ny, fx, fy, ax, ay = _nearest_edge(px, py, verts, exposed, a, b)
                px, py = _just_outside(fx, fy, nx, ny, verts, a, b, _EPS * scale)
    return px, py, u, v


@njit(parallel=True, cache=True)
def reflect_obstacles(x, y, u, v, fixed, discs, verts, offsets, exposed, beta, scale):
    """Reflect every moving particle that ended the step inside an obstacle, in place.

    scale: a length of the problem (m), for the tiny offset of the fallback projection.
    """
    for k in prange(x.shape[0]):
        if fixed[k]:
            continue
        x[k], y[k], u[k], v[k] = _reflect_one(x[k], y[k], u[k], v[k], discs, verts, offsets,
                                              exposed, beta, scale)


@njit(parallel=True, cache=True)
def count_inside_moving(x, y, fixed, discs, verts, offsets):
    """Number of moving (not fixed) particles inside some obstacle."""
    n = 0
    for k in prange(x.shape[0]):
        if not fixed[k] and inside_any(x[k], y[k], discs, verts, offsets):
            n += 1
    return n


@njit(cache=True)
def inside_mask(x, y, discs, verts, offsets, out):
    for k in range(x.shape[0]):
        out[k] = inside_any(x[k], y[k], discs, verts, offsets)
