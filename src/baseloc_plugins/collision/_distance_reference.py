"""Plain scalar reference versions of the distance kernels of ``_distance``.

Every function here takes one shape pair as Python floats and loops; nothing is
vectorised and nothing is clever, so that each is obviously correct. The tests assert that
the fast kernels of ``_distance`` agree with these on random inputs.

The method is the same for every segment query: the distance from a point to a convex
solid has a closed form (``point_*_distance``), and the distance from the moving point
``p(s) = a + s (b - a)``, ``s`` in [0, 1], to a convex solid is a convex function of ``s``
(the distance to a convex set is a convex function of the point, composed with an affine
map), so a ternary search finds its minimum. Two hundred ternary steps shrink the bracket
by (2/3)**200 < 1e-35, far below floating-point resolution; the returned value is then
exact up to rounding.

Frames: every solid is in its own frame. A box ``[-h, h]`` (half extents ``h``) is centred at
the origin with its edges along the axes; a cylinder of radius ``r`` and half-length ``h``
has its axis on z from ``-h`` to ``h``. Lengths are metres.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

Vec = Sequence[float]

_TERNARY_STEPS = 200


def _lerp(a: Vec, b: Vec, s: float) -> tuple[float, float, float]:
    return (a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1]), a[2] + s * (b[2] - a[2]))


def _minimize_convex(f: Callable[[float], float]) -> float:
    """Minimum of a convex function ``f`` on [0, 1] by ternary search."""
    lo, hi = 0.0, 1.0
    for _ in range(_TERNARY_STEPS):
        m1 = lo + (hi - lo) / 3.0
        m2 = hi - (hi - lo) / 3.0
        if f(m1) <= f(m2):
            hi = m2
        else:
            lo = m1
    return min(f(0.0), f(1.0), f(0.5 * (lo + hi)))


def point_point_distance(p: Vec, q: Vec) -> float:
    """Distance between two points, metres."""
    return math.sqrt(sum((p[i] - q[i]) ** 2 for i in range(3)))


def point_segment_distance(p: Vec, a: Vec, b: Vec) -> float:
    """Distance from point ``p`` to segment ``a -> b``, metres."""
    d = [b[i] - a[i] for i in range(3)]
    dd = sum(x * x for x in d)
    s = 0.0
    if dd > 0.0:
        s = sum((p[i] - a[i]) * d[i] for i in range(3)) / dd
        s = min(max(s, 0.0), 1.0)
    return point_point_distance(p, _lerp(a, b, s))


def segment_segment_distance(p0: Vec, p1: Vec, q0: Vec, q1: Vec) -> float:
    """Distance between segments ``p0 -> p1`` and ``q0 -> q1``, metres."""
    return _minimize_convex(lambda s: point_segment_distance(_lerp(p0, p1, s), q0, q1))


def point_box_distance(p: Vec, half: Vec) -> float:
    """Distance from ``p`` (box frame) to the solid box ``[-half, half]``, metres."""
    total = 0.0
    for i in range(3):
        excess = max(abs(p[i]) - half[i], 0.0)
        total += excess * excess
    return math.sqrt(total)


def segment_box_distance(a: Vec, b: Vec, half: Vec) -> float:
    """Distance from segment ``a -> b`` (box frame) to the solid box ``[-half, half]``."""
    return _minimize_convex(lambda s: point_box_distance(_lerp(a, b, s), half))


def point_cylinder_distance(p: Vec, radius: float, half_length: float) -> float:
    """Distance from ``p`` (cylinder frame) to the solid cylinder, metres."""
    radial = max(math.hypot(p[0], p[1]) - radius, 0.0)
    axial = max(abs(p[2]) - half_length, 0.0)
    return math.hypot(radial, axial)


def segment_cylinder_distance(a: Vec, b: Vec, radius: float, half_length: float) -> float:
    """Distance from segment ``a -> b`` (cylinder frame) to the solid cylinder, metres."""
    return _minimize_convex(lambda s: point_cylinder_distance(_lerp(a, b, s), radius, half_length))


def segment_hits_box(a: Vec, b: Vec, half: Vec) -> bool:
    """Whether segment ``a -> b`` (box frame) meets the solid box ``[-half, half]``.

    Clips the segment parameter interval [0, 1] against the three slabs
    ``-half[i] <= x_i <= half[i]`` (Liang & Barsky 1984).
    """
    lo, hi = 0.0, 1.0
    for i in range(3):
        d = b[i] - a[i]
        if d == 0.0:
            if abs(a[i]) > half[i]:
                return False
            continue
        t0 = (-half[i] - a[i]) / d
        t1 = (half[i] - a[i]) / d
        lo = max(lo, min(t0, t1))
        hi = min(hi, max(t0, t1))
    return lo <= hi


def _to_frame(p: Vec, centre: Vec, rot: Sequence[Vec]) -> tuple[float, float, float]:
    """Coordinates of world point ``p`` in a frame at ``centre`` with axes ``rot`` columns."""
    v = [p[i] - centre[i] for i in range(3)]
    x, y, z = (sum(rot[j][i] * v[j] for j in range(3)) for i in range(3))
    return (x, y, z)


Point = tuple[float, float, float]


def _from_frame(local: Vec, centre: Vec, rot: Sequence[Vec]) -> Point:
    """World coordinates of ``local`` given in a frame at ``centre`` with axes ``rot``."""
    x, y, z = (centre[i] + sum(rot[i][j] * local[j] for j in range(3)) for i in range(3))
    return (x, y, z)


def box_edges(centre: Vec, rot: Sequence[Vec], half: Vec) -> list[tuple[Point, Point]]:
    """The 12 edges of an oriented box as pairs of end points (world frame), metres."""
    corners = [
        (sx * half[0], sy * half[1], sz * half[2])
        for sx in (-1.0, 1.0)
        for sy in (-1.0, 1.0)
        for sz in (-1.0, 1.0)
    ]
    edges = []
    for i, p in enumerate(corners):
        for q in corners[i + 1 :]:
            if sum(p[k] != q[k] for k in range(3)) == 1:
                edges.append((_from_frame(p, centre, rot), _from_frame(q, centre, rot)))
    return edges


def boxes_overlap(
    centre_a: Vec,
    rot_a: Sequence[Vec],
    half_a: Vec,
    centre_b: Vec,
    rot_b: Sequence[Vec],
    half_b: Vec,
) -> bool:
    """Whether two solid oriented boxes (world frame) share a point.

    Two convex polyhedra meet if and only if an edge of one meets the other: every vertex
    of their (non-empty, bounded) intersection lies on three facet planes, so at least
    two of them belong to one polyhedron, and the vertex lies on an edge of that one.
    ``rot`` holds the box axes as columns (a rotation matrix, row by row).
    """
    for e0, e1 in box_edges(centre_a, rot_a, half_a):
        if segment_hits_box(_to_frame(e0, centre_b, rot_b), _to_frame(e1, centre_b, rot_b), half_b):
            return True
    for e0, e1 in box_edges(centre_b, rot_b, half_b):
        if segment_hits_box(_to_frame(e0, centre_a, rot_a), _to_frame(e1, centre_a, rot_a), half_a):
            return True
    return False


def boxes_distance(
    centre_a: Vec,
    rot_a: Sequence[Vec],
    half_a: Vec,
    centre_b: Vec,
    rot_b: Sequence[Vec],
    half_b: Vec,
) -> float:
    """Distance between two solid oriented boxes (world frame), metres.

    The closest points of two convex polyhedra can be chosen with one of them on an edge
    (a vertex lies on edges too), so the distance is the least distance from an edge of
    either box to the other box.
    """
    best = math.inf
    for (c1, r1, h1), (c2, r2, h2) in (
        ((centre_a, rot_a, half_a), (centre_b, rot_b, half_b)),
        ((centre_b, rot_b, half_b), (centre_a, rot_a, half_a)),
    ):
        for e0, e1 in box_edges(c1, r1, h1):
            d = segment_box_distance(_to_frame(e0, c2, r2), _to_frame(e1, c2, r2), h2)
            best = min(best, d)
    return best
