"""Certified workspace spheres: how far a point of a revolute chain can get from a fixed point.

``farthest`` bounds ``f(q) = |p(q) - c|`` over the joint limits, ``p`` the tool point of the
chain and ``c`` a point fixed in A, by branch and bound on boxes of joint values. On a box
with centre ``q0`` and half-widths ``h``, two bounds hold for every configuration in it:

* first order: ``f(q) <= f(q0) + sum_i L_i h_i``, where ``L_i`` bounds ``|df/dq_i|``;
* second order, on ``F = |p - c|^2 / 2``: ``F(q) <= F(q0) + sum_i |g_i| h_i +
  1/2 sum_ij M_ij h_i h_j`` (Taylor's theorem with the remainder bounded entrywise), with
  ``g = grad F(q0)`` and ``M_ij`` bounding ``|d2F/dq_i dq_j|`` everywhere.

The constants come from the geometry of rotations (Murray, Li, Sastry, "A Mathematical
Introduction to Robotic Manipulation", 1994, section 3.4: ``dp/dq_i = u_i x (p - o_i)`` for
joint axis ``u_i`` through ``o_i``). Since ``(p - c) . (u_i x (p - c)) = 0``,

    dF/dq_i = (p - c) . (u_i x (c - o_i)),     |df/dq_i| <= min(d(c, axis_i), d(p, axis_i)),

and differentiating once more (joint ``j >= i`` moves ``p`` only, not axis ``i`` nor ``c``)

    |d2F/dq_i dq_j| <= d(p, axis_j) d(c, axis_i)     for i <= j.

``S_i >= d(p, axis_i)`` and ``P_i >= d(c, axis_i)`` follow from the constant transforms of
the chain (lengths are kept by rotations): ``S_i`` is the offset of the next joint off axis
``i`` plus every later offset, ``P_i`` the offset of ``o_i`` off axis ``i`` seen from its
parent plus a bound of ``|c - o_{i-1}|``. A joint with ``S_i = 0`` or ``P_i = 0`` does not
change ``f`` at all and is not branched on. Boxes whose bound is within ``tol_m`` of the
largest ``f`` seen are dropped; the result, the largest ``f`` seen plus ``tol_m``, is an
upper bound of the true maximum by construction (and at most ``tol_m`` above it), not an
estimate. When the box budget runs out the largest remaining box bound is returned, still
an upper bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from baseloc_core.types import BoolArray, FloatArray
from baseloc_plugins.kinematics._pin_chain import TWO_PI, JointKind, SerialChain

TOL_M = 1e-3
"""Largest excess of a certified radius over the true farthest distance, metres."""

_MAX_BOXES = 150_000  # boxes evaluated per bound; beyond, the remaining boxes' bound is kept
_ROUNDING_M = 1e-9  # covers floating-point rounding of the kinematics, metres


def farthest(chain: SerialChain, centre: FloatArray, tol_m: float = TOL_M) -> float:
    """A certified upper bound, in metres, of the tool point's distance from ``centre``.

    Parameters
    ----------
    chain:
        A chain of revolute (or continuous) joints; the tool point is its ``C_tool`` origin.
    centre:
        ``(3,)`` point fixed in A, metres.
    tol_m:
        Target excess of the bound over the true maximum over the joint limits, metres.

    Returns
    -------
    float
        ``r`` with ``|p(q) - centre| <= r`` for every ``q`` within the joint limits.
    """
    c = np.asarray(centre, dtype=float)
    lip, hess = _derivative_bounds(chain, c)
    n = chain.dof
    active = np.nonzero(lip > 1e-12)[0]
    width = np.minimum(chain.upper - chain.lower, TWO_PI)
    h = np.zeros((n, 1))
    h[active, 0] = 0.5 * width[active]
    q0 = chain.lower[:, None] + h
    best, bound, spent = 0.0, math.inf, 0
    while q0.shape[1]:
        spent += q0.shape[1]
        f, g = _distance_and_gradient(chain, q0, c)
        best = max(best, float(f.max()))
        first = f + lip @ h
        quad = 0.5 * f * f + np.abs(g * h).sum(axis=0) + 0.5 * (h * (hess @ h)).sum(axis=0)
        ub = np.minimum(first, np.sqrt(2.0 * np.maximum(quad, 0.0)))
        keep = ub > best + tol_m
        q0, h, g = q0[:, keep], h[:, keep], g[:, keep]
        if not keep.any():
            bound = best + tol_m
            break
        if spent + 2 * q0.shape[1] > _MAX_BOXES:
            bound = max(best + tol_m, float(ub[keep].max()))
            break
        # halve each box across the joint that contributes most to its bound
        share = np.abs(g) * h + 0.5 * h * (hess @ h)
        share = np.maximum(share, lip[:, None] * h * 1e-3)
        axis = np.argmax(share, axis=0)
        cols = np.arange(q0.shape[1])
        half = h[axis, cols] * 0.5
        h = h.copy()
        h[axis, cols] = half
        left, right = q0.copy(), q0.copy()
        left[axis, cols] -= half
        right[axis, cols] += half
        q0, h = np.concatenate([left, right], axis=1), np.concatenate([h, h], axis=1)
    # every offset adds at most its length: the plain bound, sometimes tighter
    lengths = np.linalg.norm(chain.constants[1:, :3, 3], axis=1).sum()
    plain = float(np.linalg.norm(c - chain.constants[0, :3, 3]) + lengths)
    return min(bound, plain) + _ROUNDING_M


def _derivative_bounds(chain: SerialChain, c: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``L`` ``(n,)``, bounds of ``|df/dq_i|``, and ``M`` ``(n, n)``, of ``|d2F/dq_i dq_j|``."""
    if any(k is JointKind.PRISMATIC for k in chain.kinds):
        raise ValueError("farthest() handles revolute chains only")
    n = chain.dof
    t = chain.constants[:, :3, 3]
    rot = chain.constants[:, :3, :3]
    norms = np.linalg.norm(t, axis=1)
    tail = np.r_[np.cumsum(norms[::-1])[::-1], 0.0]  # tail[j] = sum of norms[j:]
    off = np.array([math.hypot(v[0], v[1]) for v in t[1:]])  # next offset off axis i
    s = off + tail[2:]
    p = np.empty(n)
    w0 = rot[0].T @ (c - t[0])
    p[0] = math.hypot(w0[0], w0[1])
    reach = float(np.linalg.norm(c - t[0]))  # bounds |c - o_{i-1}|
    for i in range(1, n):
        v = rot[i].T @ t[i]
        p[i] = math.hypot(v[0], v[1]) + reach
        reach += norms[i]
    lip = np.minimum(p, s)
    lip[lip <= 1e-12] = 0.0
    rows, cols = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    hess = s[np.maximum(rows, cols)] * p[np.minimum(rows, cols)]
    dead = lip == 0.0
    hess[dead, :] = 0.0
    hess[:, dead] = 0.0
    return lip, hess


def _distance_and_gradient(
    chain: SerialChain, q: FloatArray, c: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``f = |p - c|`` ``(m,)`` and ``grad F`` ``(n, m)`` at configurations ``q`` ``(n, m)``."""
    frames, tool = chain.frames(np.ascontiguousarray(q))
    jac = chain.jacobian(frames, tool, pose=False)  # (3, n, m)
    d = tool[3] - c[:, None]
    f = np.sqrt((d * d).sum(axis=0))
    return f, np.asarray((jac * d[:, None, :]).sum(axis=0))


@dataclass(frozen=True)
class Workspace:
    """Spheres that hold every reachable target, certified by ``farthest``.

    Attributes
    ----------
    reach_m:
        Bound of the tool point's distance from the origin of A, metres.
    centre:
        ``(3,)`` point of the first joint axis (nearest the second axis), metres in A.
    tool_radius_m:
        Bound of the tool point's distance from ``centre``, metres.
    wrist:
        ``(3,)`` point of the last joint axis (nearest the axis before it) in the tool
        frame, metres: where it lies in A is fixed by a pose target; ``None`` when the
        chain has fewer than two joints.
    wrist_radius_m:
        Bound of that point's distance from ``centre``, metres.
    """

    reach_m: float
    centre: FloatArray
    tool_radius_m: float
    wrist: FloatArray | None
    wrist_radius_m: float

    def may_reach(self, points: FloatArray, rotations: FloatArray | None) -> BoolArray:
        """``(t,)`` False where a target is provably out of reach: its tool point, or (pose
        targets, ``rotations`` ``(t, 3, 3)``) its wrist point, lies beyond its sphere."""
        d = points - self.centre
        ok = np.asarray((d * d).sum(axis=1) <= self.tool_radius_m**2)
        if rotations is not None and self.wrist is not None:
            w = points + rotations @ self.wrist - self.centre
            ok &= (w * w).sum(axis=1) <= self.wrist_radius_m**2
        return ok


def workspace(chain: SerialChain) -> Workspace | None:
    """The certified spheres of a revolute chain (``None`` if it has a prismatic joint)."""
    if any(k is JointKind.PRISMATIC for k in chain.kinds):
        return None
    n = chain.dof
    c0 = chain.constants[0]
    axis0 = c0[:3, 2]
    centre = c0[:3, 3].copy()
    if n > 1:  # the point of axis 0 nearest axis 1 (axis 1 turns about axis 0 with q_0)
        second = c0 @ chain.constants[1]
        centre = c0[:3, 3] + axis0 * _nearest_on_line(
            c0[:3, 3], axis0, second[:3, 3], second[:3, 2]
        )
    tool = farthest(chain, centre)
    reach = min(farthest(chain, np.zeros(3)), float(np.linalg.norm(centre)) + tool)
    if n < 2:
        return Workspace(reach, centre, tool, None, math.inf)
    # the point of the last axis nearest the one before it, in the last joint's frame
    last = chain.constants[n - 1]
    s = _nearest_on_line(np.zeros(3), np.array([0.0, 0.0, 1.0]), *_axis_in(last))
    point = np.array([0.0, 0.0, s, 1.0])
    truncated = SerialChain(
        chain.joint_names[: n - 1],
        chain.kinds[: n - 1],
        np.concatenate([chain.constants[: n - 1], (last @ _translation_z(s))[None]]),
        chain.axis_turns[: n - 1],
        chain.lower[: n - 1],
        chain.upper[: n - 1],
    )
    wrist_in_tool = np.linalg.solve(chain.constants[n], point)[:3]
    return Workspace(reach, centre, tool, wrist_in_tool, farthest(truncated, centre))


def _axis_in(last: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Axis ``n - 2`` (z of the parent frame) seen from the frame of joint ``n - 1``."""
    inv = np.asarray(np.linalg.inv(last), dtype=float)
    return inv[:3, 3], inv[:3, 2]


def _translation_z(s: float) -> FloatArray:
    out = np.eye(4)
    out[2, 3] = s
    return out


def _nearest_on_line(a: FloatArray, u: FloatArray, b: FloatArray, v: FloatArray) -> float:
    """Parameter ``s`` of the point ``a + s u`` of line (a, u) nearest line (b, v); unit
    directions; for parallel lines the foot of ``b``."""
    w = a - b
    uv = float(u @ v)
    den = 1.0 - uv * uv
    if den < 1e-12:
        return float(-(w @ u))
    return float((uv * (w @ v) - (w @ u)) / den)
