"""Vectorised exact distance and overlap kernels for capsules, spheres, boxes and cylinders.

Every kernel works on ``N`` shape pairs at once: arguments are ``(N, 3)`` point arrays and
``(N,)`` or ``(N, 3)`` size arrays (broadcasting against a single size is allowed), and
results are ``(N,)``. Each solid is given in its own frame:

* a box ``[-h, h]`` with half extents ``h`` is centred at the origin, edges along the axes;
* a cylinder of radius ``r`` and half-length ``h`` has its axis on z, from ``-h`` to ``h``.

Lengths are metres; ``*_sq`` kernels return squared distances (m^2). Distances are to the
solid (zero when the shapes meet). A segment ``a -> b`` is the set
``p(s) = a + s (b - a)``, ``s`` in [0, 1]; a zero-length segment is a point.

Exactness. ``point_segment_sq``, ``segment_segment_sq``, ``point_box_sq``,
``segment_box_sq``, ``point_cylinder_distance``, ``segment_hits_box``,
``segment_hits_cylinder``, ``boxes_overlap`` and ``box_cylinder_overlap`` are closed form:
exact up to floating-point rounding (about 1e-15 m for coordinates of a few metres). The
segment-to-cylinder distance has no convenient closed form (the closest point may lie on a
rim circle, which leads to a quartic); ``segment_cylinder_bounds`` brackets it by a golden
section search with a rigorous error bound (see there). ``_distance_reference`` holds
plain scalar versions of the same quantities; the tests check that both agree.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from baseloc_core.types import BoolArray, FloatArray

CYLINDER_TOL_M = 1e-9
"""Width (metres) of the uncertainty band of the segment-to-cylinder distance."""

ROUNDING_M = 1e-12
"""Allowance (metres) for floating-point rounding in the golden-section bracket."""

_PHI = (math.sqrt(5.0) - 1.0) / 2.0  # golden ratio conjugate, 0.618...


def _f(x: ArrayLike) -> FloatArray:
    return np.asarray(x, dtype=np.float64)


def dot(u: FloatArray, v: FloatArray) -> FloatArray:
    return np.einsum("...i,...i->...", u, v)


# ------------------------------------------------------------------------- points, segments


def point_segment_sq(p: ArrayLike, a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Squared distance from points ``p`` to segments ``a -> b``, m^2.

    The closest point is ``p(s)`` with ``s`` the projection parameter clamped to [0, 1]
    (``s = 0`` for a zero-length segment).
    """
    p, a, b = _f(p), _f(a), _f(b)
    d = b - a
    dd = dot(d, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(dd > 0.0, dot(p - a, d) / dd, 0.0)
    s = np.clip(s, 0.0, 1.0)
    e = a + s[..., None] * d - p
    return dot(e, e)


def segment_segment_sq(p0: ArrayLike, p1: ArrayLike, q0: ArrayLike, q1: ArrayLike) -> FloatArray:
    """Squared distance between segments ``p0 -> p1`` and ``q0 -> q1``, m^2.

    The squared distance ``|p(s) - q(t)|^2`` is a convex quadratic on the square
    [0, 1]^2, so its minimum is either the stationary point of the two lines (when it is
    unique and lies inside the square) or on an edge of the square, where one parameter is
    0 or 1: an end point against the other segment. The kernel takes the least of these
    five candidates, each evaluated as a true point-pair distance (Lumelsky 1985 and
    Ericson, *Real-Time Collision Detection*, 2005, section 5.1.9, derive the same
    stationary point). Near-parallel segments are safe: a rounding error in the
    stationary point only changes a candidate's value to second order, and the end point
    candidates do not depend on it.
    """
    p0, p1, q0, q1 = _f(p0), _f(p1), _f(q0), _f(q1)
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = dot(d1, d1)
    e = dot(d2, d2)
    b = dot(d1, d2)
    c = dot(d1, r)
    f = dot(d2, r)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (b * f - c * e) / denom
        t = (a * f - b * c) / denom
    inside = (denom > 0.0) & (s >= 0.0) & (s <= 1.0) & (t >= 0.0) & (t <= 1.0)
    s = np.where(inside, s, 0.0)
    t = np.where(inside, t, 0.0)
    gap = r + s[..., None] * d1 - t[..., None] * d2
    best = np.where(inside, dot(gap, gap), np.inf)
    best = np.minimum(best, point_segment_sq(p0, q0, q1))
    best = np.minimum(best, point_segment_sq(p1, q0, q1))
    best = np.minimum(best, point_segment_sq(q0, p0, p1))
    return np.minimum(best, point_segment_sq(q1, p0, p1))


# -------------------------------------------------------------------------------- boxes


def point_box_sq(p: ArrayLike, half: ArrayLike) -> FloatArray:
    """Squared distance from points ``p`` (box frame) to the boxes ``[-half, half]``, m^2."""
    p = _f(p)
    excess = np.maximum(np.abs(p) - _f(half), 0.0)
    return dot(excess, excess)


def segment_hits_box(a: ArrayLike, b: ArrayLike, half: ArrayLike) -> BoolArray:
    """Whether segments ``a -> b`` (box frame) meet the solid boxes ``[-half, half]``.

    Liang & Barsky (1984) clipping: the parameter interval [0, 1] is cut by the three
    slabs ``-half_i <= x_i <= half_i``; the segment meets the box iff something is left.
    """
    a, b = _f(a), _f(b)
    half = np.broadcast_to(_f(half), a.shape)
    d = b - a
    moving = d != 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (-half - a) / d
        t1 = (half - a) / d
    inside = np.abs(a) <= half
    t_enter = np.where(moving, np.minimum(t0, t1), np.where(inside, -np.inf, np.inf))
    t_exit = np.where(moving, np.maximum(t0, t1), np.where(inside, np.inf, -np.inf))
    lo = np.maximum(t_enter.max(axis=-1), 0.0)
    hi = np.minimum(t_exit.min(axis=-1), 1.0)
    return np.asarray(lo <= hi)


def segment_box_sq(a: ArrayLike, b: ArrayLike, half: ArrayLike) -> FloatArray:
    """Squared distance from segments ``a -> b`` (box frame) to boxes ``[-half, half]``, m^2.

    ``g(s) = sum_i max(|p_i(s)| - half_i, 0)^2`` is convex and piecewise quadratic in
    ``s``: its pieces are delimited by the (at most six) parameters where ``p(s)`` crosses
    a slab plane ``x_i = +-half_i``. Between two consecutive crossings the set of clamped
    axes and the side of each is fixed, so ``g`` is one quadratic there and its minimum
    over the piece is the stationary point clamped to the piece. The kernel sorts the
    crossings, finds each piece's active set at the piece's midpoint, and returns the least
    value of the true ``g`` over the seven candidates: exact up to rounding.
    """
    a, b = _f(a), _f(b)
    n = a.shape[0]
    half = np.broadcast_to(_f(half), a.shape)
    d = b - a
    moving = d != 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (-half - a) / d
        t1 = (half - a) / d
    knots = np.empty((n, 8))
    knots[:, 0] = 0.0
    knots[:, 7] = 1.0
    knots[:, 1:4] = np.where(moving, t0, 0.0)
    knots[:, 4:7] = np.where(moving, t1, 0.0)
    np.clip(knots, 0.0, 1.0, out=knots)
    knots.sort(axis=1)
    lo, hi = knots[:, :-1], knots[:, 1:]
    a3, d3, h3 = a[:, None, :], d[:, None, :], half[:, None, :]
    mid = a3 + (0.5 * (lo + hi))[:, :, None] * d3
    above = mid > h3
    below = mid < -h3
    target = np.where(above, h3, np.where(below, -h3, 0.0))
    d_active = np.where(above | below, d3, 0.0)
    num = np.sum(d_active * (a3 - target), axis=-1)
    den = np.sum(d_active * d3, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(den > 0.0, -num / den, lo)
    s = np.clip(s, lo, hi)
    excess = np.maximum(np.abs(a3 + s[:, :, None] * d3) - h3, 0.0)
    return np.asarray(np.sum(excess * excess, axis=-1).min(axis=-1))


_CORNERS = np.array(
    [[sx, sy, sz] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0) for sz in (-1.0, 1.0)]
)
_EDGES = np.array(
    [(i, j) for i in range(8) for j in range(i + 1, 8) if np.sum(_CORNERS[i] != _CORNERS[j]) == 1]
)


def boxes_overlap(
    centre_a: ArrayLike,
    rot_a: ArrayLike,
    half_a: ArrayLike,
    centre_b: ArrayLike,
    rot_b: ArrayLike,
    half_b: ArrayLike,
) -> BoolArray:
    """Whether pairs of solid oriented boxes share a point (touching counts).

    Separating axis theorem for boxes (Gottschalk, Lin & Manocha 1996; Ericson 2005,
    section 4.4.1): two boxes are disjoint iff their projections on one of 15 axes (the
    three face normals of each, and the nine cross products of an edge direction of one
    with one of the other) are disjoint. Any vector is a valid test axis, so a cross
    product that rounding has bent slightly is still a sound test, and a zero cross
    product (parallel edges) never separates: the face normals cover that case.

    Parameters
    ----------
    centre_a, centre_b:
        ``(N, 3)`` box centres, metres, in a common frame.
    rot_a, rot_b:
        ``(N, 3, 3)`` rotations whose columns are the box axes in that frame.
    half_a, half_b:
        ``(N, 3)`` half edge lengths, metres.
    """
    rot_a, rot_b = _f(rot_a), _f(rot_b)
    half_a, half_b = _f(half_a), _f(half_b)
    rot = np.einsum("nki,nkj->nij", rot_a, rot_b)  # B's axes in A's frame, as columns
    t = np.einsum("nki,nk->ni", rot_a, _f(centre_b) - _f(centre_a))
    n = rot.shape[0]
    axes = np.empty((n, 15, 3))
    axes[:, :3] = np.eye(3)
    axes[:, 3:6] = np.swapaxes(rot, 1, 2)
    for i in range(3):
        axes[:, 6 + 3 * i : 9 + 3 * i] = np.cross(np.eye(3)[i], np.swapaxes(rot, 1, 2))
    gap = np.abs(np.einsum("nlk,nk->nl", axes, t))
    reach_a = np.einsum("nlk,nk->nl", np.abs(axes), half_a)
    reach_b = np.einsum("nlk,nk->nl", np.abs(np.einsum("nlk,nkj->nlj", axes, rot)), half_b)
    return np.asarray(~np.any(gap > reach_a + reach_b, axis=1))


# ---------------------------------------------------------------------------- cylinders


def point_cylinder_distance(p: ArrayLike, radius: ArrayLike, half_length: ArrayLike) -> FloatArray:
    """Distance from points ``p`` (cylinder frame) to solid cylinders, metres.

    Radial excess ``max(rho - r, 0)`` and axial excess ``max(|z| - h, 0)`` are the legs of
    a right triangle whose hypotenuse is the distance.
    """
    p = _f(p)
    radial = np.maximum(np.hypot(p[..., 0], p[..., 1]) - _f(radius), 0.0)
    axial = np.maximum(np.abs(p[..., 2]) - _f(half_length), 0.0)
    return np.hypot(radial, axial)


def segment_hits_cylinder(
    a: ArrayLike, b: ArrayLike, radius: ArrayLike, half_length: ArrayLike
) -> BoolArray:
    """Whether segments ``a -> b`` (cylinder frame) meet the solid cylinders.

    The segment is clipped to the slab ``|z| <= h``; what is left meets the cylinder iff
    its projection on the xy plane comes within ``r`` of the axis.
    """
    a, b = _f(a), _f(b)
    radius, half_length = _f(radius), _f(half_length)
    d = b - a
    dz = d[:, 2]
    moving = dz != 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (-half_length - a[:, 2]) / dz
        t1 = (half_length - a[:, 2]) / dz
    inside = np.abs(a[:, 2]) <= half_length
    lo = np.maximum(np.where(moving, np.minimum(t0, t1), np.where(inside, 0.0, 2.0)), 0.0)
    hi = np.minimum(np.where(moving, np.maximum(t0, t1), np.where(inside, 1.0, -1.0)), 1.0)
    clipped = lo <= hi
    lo, hi = np.where(clipped, lo, 0.0), np.where(clipped, hi, 0.0)
    e0 = a[:, :2] + lo[:, None] * d[:, :2]
    e1 = a[:, :2] + hi[:, None] * d[:, :2]
    zeros = np.zeros_like(e0)
    flat = point_segment_sq(zeros, e0, e1)
    return np.asarray(clipped & (flat <= radius * radius))


def segment_cylinder_bounds(
    a: ArrayLike,
    b: ArrayLike,
    radius: ArrayLike,
    half_length: ArrayLike,
    threshold: ArrayLike | None = None,
    tol: float = CYLINDER_TOL_M,
) -> tuple[FloatArray, FloatArray]:
    """Lower and upper bounds of the distance from segments to solid cylinders, metres.

    ``f(s)`` = distance from ``p(s)`` to the cylinder is convex in ``s`` and Lipschitz with
    constant ``L = |b - a|`` (the segment length). A vectorised golden section search
    keeps a bracket ``[lo, hi]`` that contains a minimiser (convexity), so that

    * ``upper`` = the least ``f`` evaluated is a true distance, >= the minimum, and
    * ``lower`` = ``f(x) - L max(x - lo, hi - x)`` for the interior points ``x`` (less a
      rounding allowance ``ROUNDING_M``) is <= the minimum.

    Each pair stops when ``upper - lower <= tol`` (about ``log(L / tol) / 0.48`` steps:
    45 for a 2 m segment and ``tol`` = 1e-9 m) or, when ``threshold`` is given, as soon
    as the bounds decide ``distance <= threshold`` (``upper <= threshold``) or
    ``distance > threshold`` (``lower > threshold``).

    Parameters
    ----------
    a, b:
        ``(N, 3)`` segment end points, cylinder frame, metres.
    radius, half_length:
        ``(N,)`` cylinder radii and half-lengths, metres.
    threshold:
        Optional ``(N,)`` distances (metres) to decide against.
    tol:
        Target width of the bracket of the distance, metres.

    Returns
    -------
    tuple of numpy.ndarray
        ``(lower, upper)``, each ``(N,)``, metres.
    """
    a, b = _f(a), _f(b)
    n = a.shape[0]
    radius = np.broadcast_to(_f(radius), (n,))
    half_length = np.broadcast_to(_f(half_length), (n,))
    thr = None if threshold is None else np.broadcast_to(_f(threshold), (n,))
    d = b - a
    length = np.sqrt(dot(d, d))

    out_lower = np.empty(n)
    out_upper = np.empty(n)
    idx = np.arange(n)

    def f(s: FloatArray) -> FloatArray:
        return point_cylinder_distance(a[idx] + s[:, None] * d[idx], radius[idx], half_length[idx])

    lo = np.zeros(n)
    hi = np.ones(n)
    upper = np.minimum(f(lo), f(hi))
    x1 = hi - _PHI * (hi - lo)
    x2 = lo + _PHI * (hi - lo)
    f1, f2 = f(x1), f(x2)
    upper = np.minimum(upper, np.minimum(f1, f2))
    ln = length
    while True:
        lower = np.maximum(
            f1 - ln * np.maximum(x1 - lo, hi - x1), f2 - ln * np.maximum(x2 - lo, hi - x2)
        )
        lower = np.maximum(lower - ROUNDING_M, 0.0)
        done = upper - lower <= tol
        if thr is not None:
            t = thr[idx]
            done |= (upper <= t) | (lower > t)
        out_lower[idx[done]] = lower[done]
        out_upper[idx[done]] = upper[done]
        if done.all():
            return out_lower, out_upper
        keep = ~done
        idx, lo, hi, x1, x2, f1, f2, upper, ln = (
            v[keep] for v in (idx, lo, hi, x1, x2, f1, f2, upper, ln)
        )
        left = f1 <= f2  # a minimiser lies in [lo, x2]
        lo = np.where(left, lo, x1)
        hi = np.where(left, x2, hi)
        xn = np.where(left, hi - _PHI * (hi - lo), lo + _PHI * (hi - lo))
        fn = f(xn)
        upper = np.minimum(upper, fn)
        x1, f1, x2, f2 = (
            np.where(left, xn, x2),
            np.where(left, fn, f2),
            np.where(left, x1, xn),
            np.where(left, f1, fn),
        )


def box_cylinder_overlap(
    centre: ArrayLike, rot: ArrayLike, half: ArrayLike, radius: float, half_length: float
) -> bool:
    """Whether one solid box meets one solid cylinder (touching counts). Scalar.

    In the cylinder frame the cylinder is ``{x^2 + y^2 <= r^2, |z| <= h}``, so the two
    meet iff the projection on the xy plane of ``box ∩ {|z| <= h}`` comes within ``r`` of
    the origin. That intersection is a convex polytope whose vertices are the box corners
    inside the slab and the points where box edges cross the planes ``z = +-h``; its
    projection is the convex hull of theirs (Andrew's monotone chain, 1979). Exact up to
    rounding.

    Parameters
    ----------
    centre:
        ``(3,)`` box centre in the cylinder frame, metres.
    rot:
        ``(3, 3)`` box axes (columns) in the cylinder frame.
    half:
        ``(3,)`` half edge lengths of the box, metres.
    radius, half_length:
        Cylinder radius and half-length, metres.
    """
    corners = _f(centre) + (_CORNERS * _f(half)) @ _f(rot).T
    z = corners[:, 2]
    points = [corners[np.abs(z) <= half_length, :2]]
    za, zb = z[_EDGES[:, 0]], z[_EDGES[:, 1]]
    for plane in (-half_length, half_length):
        crossing = (za - plane) * (zb - plane) < 0.0
        if crossing.any():
            i, j = _EDGES[crossing, 0], _EDGES[crossing, 1]
            s = (plane - z[i]) / (z[j] - z[i])
            points.append((corners[i] + s[:, None] * (corners[j] - corners[i]))[:, :2])
    flat = np.concatenate(points)
    if flat.shape[0] == 0:
        return False
    return _origin_to_hull_sq(flat) <= radius * radius


def _origin_to_hull_sq(points: FloatArray) -> float:
    """Squared distance from the origin to the convex hull of 2-D ``points`` (k, 2)."""
    order = np.lexsort((points[:, 1], points[:, 0]))
    pts = [(float(x), float(y)) for x, y in points[order]]

    def turn(o: tuple[float, float], p: tuple[float, float], q: tuple[float, float]) -> float:
        return (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and turn(lower[-2], lower[-1], p) <= 0.0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and turn(upper[-2], upper[-1], p) <= 0.0:
            upper.pop()
        upper.append(p)
    hull = lower[:-1] + upper[:-1] or [pts[0]]  # counter-clockwise
    origin = (0.0, 0.0)
    if len(hull) >= 3 and all(
        turn(hull[i], hull[(i + 1) % len(hull)], origin) >= 0.0 for i in range(len(hull))
    ):
        return 0.0
    start = np.array(hull)
    end = np.roll(start, -1, axis=0)
    zero = np.zeros_like(start)
    pad = np.zeros((len(hull), 1))
    return float(
        point_segment_sq(
            np.hstack([zero, pad]), np.hstack([start, pad]), np.hstack([end, pad])
        ).min()
    )
