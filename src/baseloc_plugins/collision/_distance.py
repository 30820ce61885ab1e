"""Vectorised exact distance and overlap kernels for capsules, spheres, boxes and cylinders.

Every kernel works on ``N`` shape pairs at once. Points are ``(3, N)`` arrays, one row per
coordinate, so that each coordinate is contiguous in memory; sizes are ``(N,)`` (radii,
half-lengths) or ``(3, N)`` (box half extents), and any of them may be a broadcastable
single value (``(3, 1)``, a float). Results are ``(N,)``. Each solid is in its own frame:

* a box ``[-h, h]`` with half extents ``h`` is centred at the origin, edges along the axes;
* a cylinder of radius ``r`` and half-length ``h`` has its axis on z, from ``-h`` to ``h``.

Lengths are metres; ``*_sq`` kernels return squared distances (m^2). Distances are to the
solid (zero when the shapes meet). A segment ``a -> b`` is the set
``p(s) = a + s (b - a)``, ``s`` in [0, 1]; a zero-length segment is a point.

Exactness: every kernel except ``segment_cylinder_bounds`` is closed form, exact up to
floating-point rounding (about 1e-15 m for coordinates of a few metres). The
segment-to-cylinder distance has no convenient closed form (the closest point may lie on a
rim circle, which leads to a quartic); ``segment_cylinder_bounds`` brackets it with a
rigorous error bound. ``_distance_reference`` holds plain scalar versions of the same
quantities; the tests check that both agree.

The closed-form kernels avoid ``numpy.where`` (several times slower than arithmetic): a
zero divisor is replaced by ``_TINY`` where the quotient is then clipped or irrelevant,
and selections use ``clip``, ``minimum`` and ``maximum``. They run fastest on
C-contiguous inputs; gather with ``take(..., axis=1)``, not ``x[:, index]`` (which
returns a transposed layout).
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

_TINY = 1e-300
_PHI = (math.sqrt(5.0) - 1.0) / 2.0  # golden ratio conjugate, 0.618...


def _f(x: ArrayLike) -> FloatArray:
    return np.asarray(x, dtype=np.float64)


def dot3(u: FloatArray, v: FloatArray) -> FloatArray:
    """Dot products along the first axis of ``(3, ...)`` arrays."""
    out: FloatArray = np.einsum("i...,i...->...", u, v)
    return out


def _nonzero(d: FloatArray) -> FloatArray:
    """``d`` with exact zeros replaced by ``_TINY`` (keeps quotients finite or +-inf)."""
    return np.asarray(d + (d == 0.0) * _TINY)


# ------------------------------------------------------------------------- points, segments


def point_segment_sq(p: ArrayLike, a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Squared distance from points ``p`` to segments ``a -> b``, m^2.

    The closest point is ``p(s)`` with ``s`` the projection parameter clamped to [0, 1]
    (``s = 0`` for a zero-length segment).
    """
    p, a, b = _f(p), _f(a), _f(b)
    d = b - a
    s = np.clip(dot3(p - a, d) / np.maximum(dot3(d, d), _TINY), 0.0, 1.0)
    e = a + s * d - p
    return dot3(e, e)


def segment_segment_sq(p0: ArrayLike, p1: ArrayLike, q0: ArrayLike, q1: ArrayLike) -> FloatArray:
    """Squared distance between segments ``p0 -> p1`` and ``q0 -> q1``, m^2.

    ``|p(s) - q(t)|^2`` is a convex quadratic on the square [0, 1]^2, so its minimum is
    either the stationary point of the two lines (when unique and inside the square) or
    on an edge of the square, where one parameter is 0 or 1 and the other is the clamped
    projection of that end point on the other segment. The kernel takes the least of
    these five candidates, each evaluated as a true point-pair distance (the stationary
    point is the one of Lumelsky 1985, or Ericson, *Real-Time Collision Detection*, 2005,
    section 5.1.9). Near-parallel segments are safe: a rounding error in the stationary
    point changes its value only to second order, and the edge candidates do not depend
    on it.
    """
    p0, p1, q0, q1 = _f(p0), _f(p1), _f(q0), _f(q1)
    d1 = p1 - p0
    d2 = q1 - q0
    r = p0 - q0
    a = dot3(d1, d1)
    e = dot3(d2, d2)
    b = dot3(d1, d2)
    c = dot3(d1, r)
    f = dot3(d2, r)
    inv_a = 1.0 / np.maximum(a, _TINY)
    inv_e = 1.0 / np.maximum(e, _TINY)
    denom = np.maximum(a * e - b * b, _TINY)
    with np.errstate(over="ignore", invalid="ignore"):
        s = np.clip((b * f - c * e) / denom, 0.0, 1.0)
        t = np.clip((a * f - b * c) / denom, 0.0, 1.0)
        t_at_p0 = np.clip(f * inv_e, 0.0, 1.0)
        t_at_p1 = np.clip((f + b) * inv_e, 0.0, 1.0)
        s_at_q0 = np.clip(-c * inv_a, 0.0, 1.0)
        s_at_q1 = np.clip((b - c) * inv_a, 0.0, 1.0)
    gap = r + s * d1 - t * d2
    best = dot3(gap, gap)
    gap = r - t_at_p0 * d2
    best = np.minimum(best, dot3(gap, gap))
    gap = (r + d1) - t_at_p1 * d2
    best = np.minimum(best, dot3(gap, gap))
    gap = r + s_at_q0 * d1
    best = np.minimum(best, dot3(gap, gap))
    gap = (r - d2) + s_at_q1 * d1
    return np.minimum(best, dot3(gap, gap))


# -------------------------------------------------------------------------------- boxes


def point_box_sq(p: ArrayLike, half: ArrayLike) -> FloatArray:
    """Squared distance from points ``p`` (box frame) to the boxes ``[-half, half]``, m^2."""
    excess = np.maximum(np.abs(_f(p)) - _f(half), 0.0)
    return dot3(excess, excess)


def _slab_interval(a: FloatArray, d: FloatArray, half: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Parameters ``(t_enter, t_exit)`` between which ``a + t d`` lies in the slabs
    ``-half <= x <= half`` (row by row).

    A coordinate that does not move (``d == 0``) is divided by ``_TINY`` instead, with
    the slab widened by ``_TINY``: its interval then holds [0, 1] when it lies in the slab
    (boundary included) and is empty or outside [0, 1] when it does not.
    """
    still = (d == 0.0) * _TINY
    d = d + still
    with np.errstate(over="ignore"):
        t0 = (-half - a - still) / d
        t1 = (half - a + still) / d
    return np.minimum(t0, t1), np.maximum(t0, t1)


def segment_hits_box(a: ArrayLike, b: ArrayLike, half: ArrayLike) -> BoolArray:
    """Whether segments ``a -> b`` (box frame) meet the solid boxes ``[-half, half]``.

    Liang & Barsky (1984) clipping: the parameter interval [0, 1] is cut by the three
    slabs ``-half_i <= x_i <= half_i``; the segment meets the box iff something is left.
    """
    a, b = _f(a), _f(b)
    enter, leave = _slab_interval(a, b - a, _f(half))
    lo = np.maximum(np.maximum(enter[0], enter[1]), np.maximum(enter[2], 0.0))
    hi = np.minimum(np.minimum(leave[0], leave[1]), np.minimum(leave[2], 1.0))
    return np.asarray(lo <= hi)


def segment_box_slabs(
    c: ArrayLike, v: ArrayLike, half: ArrayLike, reach: ArrayLike
) -> tuple[BoolArray, BoolArray]:
    """Decide by slab clipping alone most pairs of segments and boxes ``[-half, half]``
    against a clearance ``reach`` (N,). The segments are ``c + s v``, ``s`` in [-1, 1]
    (mid-points ``c`` and half-vectors ``v``, box frame).

    Returns ``(beyond, within)``, each ``(N,)``:

    * ``beyond``: the segment misses the box grown by ``reach`` on every side, which holds
      every point within ``reach`` of the box, so its distance exceeds ``reach``;
    * ``within``: the segment meets one of the three boxes grown by ``reach`` along a
      single axis, which hold only points within ``reach`` of the box, so its distance is
      at most ``reach``.

    A pair that is neither passes by an edge or a corner of the grown box (or met a
    non-finite value), and only ``segment_box_sq`` decides it. Liang & Barsky clipping as
    in ``segment_hits_box``: the slab ``|x_i| <= h_i`` holds the ``s`` between
    ``-c_i / v_i -+ h_i / |v_i|``, and growing it by ``r`` widens that interval by
    ``r / |v_i|`` at each end. A coordinate that does not move (``v_i^2 = 0``: zero or
    too small to square) is divided by ``_TINY`` instead, its slab widened by ``_TINY``:
    its interval then holds [-1, 1] when it lies in the slab (boundary included) and is far
    outside [-1, 1] when it does not.
    """
    c, v, reach = _f(c), _f(v), _f(reach)
    still = v * v == 0.0
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        inv = 1.0 / (v + still * _TINY)
        scale = np.abs(inv)
        mid = c * inv  # the slab's interval is centred on -mid
        span = _f(half) * scale + still
        enter = -mid - span
        leave = span - mid
        widen = reach * scale
        grown_enter, grown_leave = enter - widen, leave + widen
        beyond = np.maximum(grown_enter.max(axis=0), -1.0) > np.minimum(
            grown_leave.min(axis=0), 1.0
        )
        # the box grown along axis i only: that slab grown, the other two as they are
        within = np.zeros(c.shape[1:], dtype=bool)
        for i, j, k in ((0, 1, 2), (1, 0, 2), (2, 0, 1)):
            lo = np.maximum(np.maximum(grown_enter[i], enter[j]), np.maximum(enter[k], -1.0))
            hi = np.minimum(np.minimum(grown_leave[i], leave[j]), np.minimum(leave[k], 1.0))
            within |= lo <= hi
    return np.asarray(beyond), within


def _half_slope(s: FloatArray, a: FloatArray, d: FloatArray, half: FloatArray) -> FloatArray:
    """``g'(s) / 2 = sum_i d_i (p_i - clamp(p_i))`` at parameters ``s`` (see below)."""
    p = a + s * d
    p -= np.clip(p, -half, half)
    p *= d
    return np.asarray(p.sum(axis=0))


def segment_box_sq(a: ArrayLike, b: ArrayLike, half: ArrayLike) -> FloatArray:
    """Squared distance from segments ``a -> b`` (box frame) to boxes ``[-half, half]``, m^2.

    ``g(s) = sum_i (p_i(s) - clamp(p_i(s), -half_i, half_i))^2`` is convex and
    continuously differentiable, and piecewise quadratic: its pieces are delimited by the
    (at most six) knots where ``p(s)`` crosses a slab plane ``x_i = +-half_i``. On a
    piece the set of clamped axes is fixed, so ``g'`` is linear there. With ``lo`` the
    largest knot (or 0) where ``g' < 0`` and ``hi`` the smallest knot (or 1) where
    ``g' >= 0``, no knot lies between them (``g'`` is non-decreasing), so the minimiser
    is the root of the linear ``g'`` on ``[lo, hi]`` (or an end of [0, 1]), found by one
    linear interpolation; the kernel returns the true ``g`` there. Exact up to rounding:
    a rounding error in the root moves ``g`` only to second order.
    """
    a, b = _f(a), _f(b)
    half = np.broadcast_to(_f(half), a.shape)
    d = b - a
    dn = _nonzero(d)
    with np.errstate(over="ignore"):
        knots = np.concatenate([(-half - a) / dn, (half - a) / dn])  # (6, N)
    np.clip(knots, 0.0, 1.0, out=knots)
    a3, d3, h3 = a[:, None], d[:, None], half[:, None]
    falling = _half_slope(knots, a3, d3, h3) < 0.0
    lo = (knots * falling).max(axis=0)
    hi = np.minimum((knots + 2.0 * falling).min(axis=0), 1.0)
    slope = _half_slope(np.stack([lo, hi]), a3, d3, h3)
    with np.errstate(over="ignore", invalid="ignore"):
        frac = np.clip(-slope[0] / np.maximum(slope[1] - slope[0], _TINY), 0.0, 1.0)
    excess = np.maximum(np.abs(a + (lo + frac * (hi - lo)) * d) - half, 0.0)
    return dot3(excess, excess)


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
        ``(3, N)`` box centres, metres, in a common frame.
    rot_a, rot_b:
        ``(N, 3, 3)`` rotations whose columns are the box axes in that frame.
    half_a, half_b:
        ``(3, N)`` half edge lengths, metres.
    """
    rot_a, rot_b = _f(rot_a), _f(rot_b)
    rot = np.einsum("nki,nkj->nij", rot_a, rot_b)  # B's axes in A's frame, as columns
    t = np.einsum("nki,kn->ni", rot_a, _f(centre_b) - _f(centre_a))
    n = rot.shape[0]
    axes = np.empty((n, 15, 3))
    axes[:, :3] = np.eye(3)
    axes[:, 3:6] = np.swapaxes(rot, 1, 2)
    for i in range(3):
        axes[:, 6 + 3 * i : 9 + 3 * i] = np.cross(np.eye(3)[i], np.swapaxes(rot, 1, 2))
    gap = np.abs(np.einsum("nlk,nk->nl", axes, t))
    reach_a = np.einsum("nlk,kn->nl", np.abs(axes), _f(half_a))
    reach_b = np.einsum("nlk,kn->nl", np.abs(np.einsum("nlk,nkj->nlj", axes, rot)), _f(half_b))
    return np.asarray(~np.any(gap > reach_a + reach_b, axis=1))


def box_corners(centre: ArrayLike, rot: ArrayLike, half: ArrayLike) -> FloatArray:
    """Corners ``(3, 8, N)`` of oriented boxes (centres and half extents ``(3, N)``,
    axes as the columns of ``rot`` ``(N, 3, 3)``), metres."""
    offsets = np.einsum("nij,cj,jn->icn", _f(rot), _CORNERS, _f(half))
    return np.asarray(_f(centre)[:, None, :] + offsets)


def boxes_distance_sq(
    centre_a: ArrayLike,
    rot_a: ArrayLike,
    half_a: ArrayLike,
    centre_b: ArrayLike,
    rot_b: ArrayLike,
    half_b: ArrayLike,
) -> FloatArray:
    """Squared distance between pairs of solid oriented boxes, m^2 (0 when they meet).

    Arguments as for ``boxes_overlap``. Between disjoint convex polyhedra the distance is
    attained with a vertex of one (against the other solid) or with an edge of each: the
    set of closest point pairs is convex, and its extreme pairs lie on such features. So
    the distance is the least of 16 vertex-to-box and 144 edge-to-edge distances.
    """
    centre_a, half_a, centre_b, half_b = _f(centre_a), _f(half_a), _f(centre_b), _f(half_b)
    rot_a, rot_b = _f(rot_a), _f(rot_b)
    n = rot_a.shape[0]
    corners_a = box_corners(centre_a, rot_a, half_a)
    corners_b = box_corners(centre_b, rot_b, half_b)

    def vertex_sq(
        corners: FloatArray, centre: FloatArray, rot: FloatArray, half: FloatArray
    ) -> FloatArray:
        local = np.einsum("nji,jcn->icn", rot, corners - centre[:, None, :])
        return np.asarray(point_box_sq(local, half[:, None, :]).min(axis=0))

    best = np.minimum(
        vertex_sq(corners_a, centre_b, rot_b, half_b), vertex_sq(corners_b, centre_a, rot_a, half_a)
    )
    i, j = _EDGES[:, 0], _EDGES[:, 1]
    shape = (3, 12, 12, n)
    edges = [
        np.broadcast_to(corners_a[:, i, None, :], shape).reshape(3, -1),
        np.broadcast_to(corners_a[:, j, None, :], shape).reshape(3, -1),
        np.broadcast_to(corners_b[:, None, i, :], shape).reshape(3, -1),
        np.broadcast_to(corners_b[:, None, j, :], shape).reshape(3, -1),
    ]
    best = np.minimum(best, segment_segment_sq(*edges).reshape(144, n).min(axis=0))
    overlap = boxes_overlap(centre_a, rot_a, half_a, centre_b, rot_b, half_b)
    return np.asarray(best * ~overlap)


# ---------------------------------------------------------------------------- cylinders


def point_cylinder_distance(p: ArrayLike, radius: ArrayLike, half_length: ArrayLike) -> FloatArray:
    """Distance from points ``p`` (cylinder frame) to solid cylinders, metres.

    Radial excess ``max(rho - r, 0)`` and axial excess ``max(|z| - h, 0)`` are the legs of
    a right triangle whose hypotenuse is the distance.
    """
    p = _f(p)
    radial = np.maximum(np.sqrt(p[0] * p[0] + p[1] * p[1]) - _f(radius), 0.0)
    axial = np.maximum(np.abs(p[2]) - _f(half_length), 0.0)
    return np.asarray(np.sqrt(radial * radial + axial * axial))


def segment_hits_cylinder(
    a: ArrayLike, b: ArrayLike, radius: ArrayLike, half_length: ArrayLike
) -> BoolArray:
    """Whether segments ``a -> b`` (cylinder frame) meet the solid cylinders.

    The segment is clipped to the slab ``|z| <= h``; what is left meets the cylinder iff
    its projection on the xy plane comes within ``r`` of the axis.
    """
    a, b = _f(a), _f(b)
    radius = _f(radius)
    d = b - a
    enter, leave = _slab_interval(a[2], d[2], _f(half_length))
    lo = np.maximum(enter, 0.0)
    hi = np.minimum(leave, 1.0)
    clipped = lo <= hi
    e0 = a + np.minimum(lo, 1.0) * d
    e1 = a + np.maximum(hi, 0.0) * d
    e0[2] = 0.0
    e1[2] = 0.0
    flat = point_segment_sq(np.zeros_like(e0), e0, e1)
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
    * ``lower`` = ``f(x) - L max(x - lo, hi - x)`` for the interior points ``x``, less a
      rounding allowance ``ROUNDING_M``, is <= the minimum.

    Each pair stops when ``upper - lower <= tol`` (about ``log(L / tol) / 0.48`` steps:
    45 for a 2 m segment and ``tol`` = 1e-9 m) or, when ``threshold`` is given, as soon
    as the bounds decide ``distance <= threshold`` (``upper <= threshold``) or
    ``distance > threshold`` (``lower > threshold``).

    Parameters
    ----------
    a, b:
        ``(3, N)`` segment end points, cylinder frame, metres.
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
    n = a.shape[1]
    radius = np.broadcast_to(_f(radius), (n,))
    half_length = np.broadcast_to(_f(half_length), (n,))
    thr = None if threshold is None else np.broadcast_to(_f(threshold), (n,))
    d = b - a
    length = np.sqrt(dot3(d, d))

    out_lower = np.empty(n)
    out_upper = np.empty(n)
    idx = np.arange(n)

    def f(s: FloatArray) -> FloatArray:
        return point_cylinder_distance(
            a.take(idx, axis=1) + s * d.take(idx, axis=1), radius[idx], half_length[idx]
        )

    lo = np.zeros(n)
    hi = np.ones(n)
    x1 = hi - _PHI * (hi - lo)
    x2 = lo + _PHI * (hi - lo)
    f1, f2 = f(x1), f(x2)
    upper = np.minimum(np.minimum(f(lo), f(hi)), np.minimum(f1, f2))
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
        keep = np.flatnonzero(~done)
        idx = idx[keep]
        lo, hi, x1, x2, f1, f2, upper, ln = (v[keep] for v in (lo, hi, x1, x2, f1, f2, upper, ln))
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
    corners = _f(centre) + (_CORNERS * _f(half)) @ _f(rot).T  # (8, 3)
    z = corners[:, 2]
    points = [corners[np.abs(z) <= half_length, :2]]
    i, j = _EDGES[:, 0], _EDGES[:, 1]
    for plane in (-half_length, half_length):
        crossing = (z[i] - plane) * (z[j] - plane) < 0.0
        if crossing.any():
            ci, cj = i[crossing], j[crossing]
            s = (plane - z[ci]) / (z[cj] - z[ci])
            points.append((corners[ci] + s[:, None] * (corners[cj] - corners[ci]))[:, :2])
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

    def chain(seq: list[tuple[float, float]]) -> list[tuple[float, float]]:
        out: list[tuple[float, float]] = []
        for p in seq:
            while len(out) >= 2 and turn(out[-2], out[-1], p) <= 0.0:
                out.pop()
            out.append(p)
        return out

    hull = chain(pts)[:-1] + chain(pts[::-1])[:-1] or pts[:1]  # counter-clockwise
    k = len(hull)
    origin = (0.0, 0.0)
    if k >= 3 and all(turn(hull[i], hull[(i + 1) % k], origin) >= 0.0 for i in range(k)):
        return 0.0
    start = np.zeros((3, k))
    start[:2] = np.array(hull).T
    end = np.roll(start, -1, axis=1)
    return float(point_segment_sq(np.zeros((3, k)), start, end).min())
