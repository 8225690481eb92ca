"""Polygon geometry, in one place: signed area, orientation, bounds and the simplicity test.

Used by the config (an obstacle polygon must be simple) and by
:mod:`sphlab.boundaries.obstacles` (vertices counter-clockwise for the kernels).
Plain Python on lists of (x, y) pairs; nothing here is in a time loop.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence

Point = Sequence[float]

#: most vertices a polygon obstacle may have (the simplicity test stays well under 1 s)
MAX_VERTICES = 100_000


def signed_area(pts: Sequence[Point]) -> float:
    """Shoelace area (m2): > 0 for counter-clockwise vertices, < 0 for clockwise."""
    n = len(pts)
    return 0.5 * math.fsum(pts[i - 1][0] * pts[i][1] - pts[i][0] * pts[i - 1][1]
                           for i in range(n))


def counter_clockwise(pts: Sequence[Point]) -> list[tuple[float, float]]:
    """The vertices as tuples, reversed if they run clockwise."""
    out = [(float(p[0]), float(p[1])) for p in pts]
    return out[::-1] if signed_area(out) < 0 else out


def bounds(pts: Sequence[Point]) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) of the vertices."""
    xs = [p[0] for p in pts]
    ys = [p[1] for p in pts]
    return (min(xs), max(xs), min(ys), max(ys))


def _orient(p, q, r) -> int:
    v = (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
    return (v > 0) - (v < 0)


def _on_segment(p, q, r) -> bool:
    """r lies within the bounding box of segment pq (given the three are collinear)."""
    return (min(p[0], q[0]) <= r[0] <= max(p[0], q[0])
            and min(p[1], q[1]) <= r[1] <= max(p[1], q[1]))


def _touch(a, b, c, d) -> bool:
    """Segments ab and cd cross or touch (share at least one point)."""
    o1, o2, o3, o4 = _orient(a, b, c), _orient(a, b, d), _orient(c, d, a), _orient(c, d, b)
    if o1 != o2 and o3 != o4 and 0 not in (o1, o2, o3, o4):
        return True
    return ((o1 == 0 and _on_segment(a, b, c)) or (o2 == 0 and _on_segment(a, b, d))
            or (o3 == 0 and _on_segment(c, d, a)) or (o4 == 0 and _on_segment(c, d, b)))


def _edge_pair_defect(edges, n: int, i: int, j: int) -> str:
    """Why edges i < j of the closed polygon meet where they must not ('' if they don't)."""
    a, b = edges[i]
    c, d = edges[j]
    if j == i + 1 or (i == 0 and j == n - 1):  # neighbours share one vertex
        shared = b if j == i + 1 else a
        far = d if j == i + 1 else c
        near_end = a if j == i + 1 else b
        # they may only meet at the shared vertex: the far end of one must not lie on the
        # other, and they must not fold back onto each other
        if _orient(near_end, shared, far) == 0 and (
                _on_segment(near_end, shared, far) or _on_segment(shared, far, near_end)):
            return f"edges {i} and {j} overlap"
        return ""
    if _touch(a, b, c, d):
        return f"edges {i} and {j} cross or touch"
    return ""


def polygon_defect(pts: Sequence[Point]) -> str:
    """Why the closed polygon ``pts`` is not simple ('' if it is): a zero-length edge (a
    repeated vertex), or two edges that touch or cross (adjacent edges may only share
    their common vertex).

    Only pairs of edges whose bounding boxes share a cell of a uniform grid (cells about
    the mean edge length, at most 4 n of them) are tested, so a polygon whose edges are
    spread out costs O(n) tests instead of the n^2 / 2 of all pairs.
    """
    n = len(pts)
    edges = [(pts[i], pts[(i + 1) % n]) for i in range(n)]
    for i, (a, b) in enumerate(edges):
        if a[0] == b[0] and a[1] == b[1]:
            return f"vertices {i} and {(i + 1) % n} coincide"
    x0, x1, y0, y1 = bounds(pts)
    span = max(x1 - x0, y1 - y0)
    mean_edge = math.fsum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in edges) / n
    cell = max(mean_edge, span / (2.0 * math.sqrt(n)))
    cells: dict[tuple[int, int], list[int]] = defaultdict(list)
    for i, (a, b) in enumerate(edges):
        ix0, ix1 = sorted((int((a[0] - x0) // cell), int((b[0] - x0) // cell)))
        iy0, iy1 = sorted((int((a[1] - y0) // cell), int((b[1] - y0) // cell)))
        for ix in range(ix0, ix1 + 1):
            for iy in range(iy0, iy1 + 1):
                cells[(ix, iy)].append(i)
    tested: set[tuple[int, int]] = set()
    found: list[tuple[int, int, str]] = []
    for members in cells.values():
        for p, i in enumerate(members):
            for j in members[p + 1:]:
                pair = (i, j) if i < j else (j, i)
                if pair in tested:
                    continue
                tested.add(pair)
                why = _edge_pair_defect(edges, n, *pair)
                if why:
                    found.append((*pair, why))
    # report the first defect in (i, j) order, as an all-pairs scan would
    return min(found)[2] if found else ""
