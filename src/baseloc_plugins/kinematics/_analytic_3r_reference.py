"""Plain reference implementation of the ``analytic_3r`` kinematics, for tests.

Deliberately simple and independent of the fast code path: forward kinematics, the joint
frames and the geometric Jacobian multiply the textbook DH matrices of the user's
convention one joint at a time; the inverse kinematics loops over targets, builds the
polynomial in ``t = tan(theta3 / 2)`` by polynomial arithmetic (Craig, "Introduction to
Robotics", section 4.6; Pieper 1968), takes ``numpy.roots``, and back-substitutes both
branches where the equations are of degree one.
"""

from __future__ import annotations

import math

import numpy as np

from baseloc_core.types import FloatArray
from baseloc_plugins.kinematics.analytic_3r import Analytic3R, DHTable

_RESIDUAL_M = 1e-9
_ZERO = 1e-9


def _reduced(a1: float, alpha1: float) -> bool:
    """Whether a1 = 0 or sin(alpha1) = 0: one of Craig's two relations alone fixes theta3."""
    return abs(a1) <= _ZERO or abs(math.sin(alpha1)) <= _ZERO


def _rx(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def _rz(a: float) -> FloatArray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1]])


def _tx(v: float) -> FloatArray:
    out = np.eye(4)
    out[0, 3] = v
    return out


def _tz(v: float) -> FloatArray:
    out = np.eye(4)
    out[2, 3] = v
    return out


def reference_forward(dh: DHTable, q: FloatArray) -> FloatArray:
    """Tool pose (4, 4) in frame A for one joint vector ``q`` (3,), radians."""
    pose = np.eye(4)
    for i in range(3):
        theta = float(q[i]) + dh.theta_offset[i]
        if dh.convention == "standard":
            pose = pose @ _rz(theta) @ _tz(dh.d[i]) @ _tx(dh.a[i]) @ _rx(dh.alpha[i])
        else:
            pose = pose @ _rx(dh.alpha[i]) @ _tx(dh.a[i]) @ _rz(theta) @ _tz(dh.d[i])
    pose[:3, 3] = (pose @ np.array([*dh.tool, 1.0]))[:3]
    return pose


def reference_link_frames(dh: DHTable, q: FloatArray) -> FloatArray:
    """Frames (4, 4, 4) in A: A itself and, for joint i, the textbook chain up to its
    rotation ``Rz(theta_i)``, turned by ``q_i`` only (the theta offset belongs to the next
    link). Their z axes are the joint axes; their origins lie on them."""
    frames, pose = [np.eye(4)], np.eye(4)
    for i in range(3):
        if dh.convention == "modified":
            pose = pose @ _rx(dh.alpha[i]) @ _tx(dh.a[i])
        frames.append(pose @ _rz(float(q[i])))
        pose = pose @ _rz(float(q[i]) + dh.theta_offset[i]) @ _tz(dh.d[i])
        if dh.convention == "standard":
            pose = pose @ _tx(dh.a[i]) @ _rx(dh.alpha[i])
    return np.array(frames)


def reference_jacobian(dh: DHTable, q: FloatArray) -> FloatArray:
    """Position Jacobian (3, 3) d(tool point)/dq in A: column i is ``z_i x (p - o_i)`` for
    the axis ``z_i`` through ``o_i`` of joint i and the tool point p."""
    frames = reference_link_frames(dh, q)
    p = reference_forward(dh, q)[:3, 3]
    return np.column_stack([np.cross(f[:3, 2], p - f[:3, 3]) for f in frames[1:]])


def _structure(dh: DHTable) -> tuple[FloatArray, float, float, float, float, FloatArray]:
    """Base transform, (alpha1, a1), (alpha2, a2) between axes 1-2 and 2-3, and the tool
    point in the modified-DH frame 3."""
    if dh.convention == "modified":
        base = _rx(dh.alpha[0]) @ _tx(dh.a[0])
        return base, dh.alpha[1], dh.a[1], dh.alpha[2], dh.a[2], np.array(dh.tool)
    tool = (_tx(dh.a[2]) @ _rx(dh.alpha[2]) @ np.array([*dh.tool, 1.0]))[:3]
    return np.eye(4), dh.alpha[0], dh.a[0], dh.alpha[1], dh.a[1], tool


def reference_polynomial(dh: DHTable, point: FloatArray) -> FloatArray:
    """Coefficients, highest degree first, of the polynomial in ``t = tan(theta3/2)``.

    Every term of Craig's equations is multiplied by ``D = 1 + t^2`` (``cos theta3 D =
    1 - t^2``, ``sin theta3 D = 2 t``; coefficient lists lowest degree first), and the
    equation by ``D^2``. Always 5 coefficients (the first two are 0 when it is quadratic).
    """
    base, al1, a1, al2, a2, (tx, ty, tz) = _structure(dh)
    d1, d2, d3 = dh.d
    local = np.linalg.inv(base) @ np.array([*point, 1.0])
    z = local[2] - d1
    r = local[0] ** 2 + local[1] ** 2 + z**2
    one, cos_d, sin_d = np.array([1.0, 0, 1]), np.array([1.0, 0, -1]), np.array([0.0, 2, 0])
    w = tz + d3
    f1 = a2 * one + tx * cos_d - ty * sin_d
    u = tx * sin_d + ty * cos_d
    f2 = math.cos(al2) * u - math.sin(al2) * w * one
    f3 = math.sin(al2) * u + math.cos(al2) * w * one
    k3 = (a2**2 + tx**2 + ty**2 + w**2 + a1**2 + d2**2) * one + 2 * a2 * (tx * cos_d - ty * sin_d)
    k3 = k3 + 2 * d2 * f3
    k4 = math.cos(al1) * (f3 + d2 * one)
    dr, dz = r * one - k3, z * one - k4
    s1 = math.sin(al1)
    if _reduced(a1, al1):
        out = np.zeros(5)
        out[2:] = (dr if abs(a1) <= _ZERO else dz)[::-1]
        return out
    mul = np.convolve  # product of polynomials (coefficient lists of equal order)
    poly = s1**2 * mul(dr, dr) + 4 * a1**2 * (mul(dz, dz) - s1**2 * (mul(f1, f1) + mul(f2, f2)))
    return np.asarray(poly[::-1], dtype=np.float64)


def reference_solve_ik(params: Analytic3R.Params, point: FloatArray) -> list[FloatArray]:
    """Every IK solution (list of (3,) joint vectors, radians) of one target in frame A."""
    dh = params.dh()
    base, al1, a1, al2, a2, (tx, ty, tz) = _structure(dh)
    d1, d2, d3 = dh.d
    local = np.linalg.inv(base) @ np.array([*point, 1.0])
    x, y, z = local[0], local[1], local[2] - d1
    r = x * x + y * y + z * z
    poly = reference_polynomial(dh, point)
    roots = np.roots(poly)
    theta3s = [2 * math.atan(t.real) for t in roots if abs(t.imag) <= 1e-5 * (1 + abs(t) ** 2)]
    lead = poly[2] if _reduced(a1, al1) else poly[0]
    if abs(lead) <= 1e-9 * np.abs(poly).max():
        theta3s.append(math.pi)  # the root at t = infinity
    reduced_a1 = abs(a1) <= _ZERO
    reduced_s1 = not reduced_a1 and abs(math.sin(al1)) <= _ZERO
    candidates = []
    for th3 in theta3s:
        c3, s3 = math.cos(th3), math.sin(th3)
        w = tz + d3
        f1 = a2 + c3 * tx - s3 * ty
        u = s3 * tx + c3 * ty
        f2 = math.cos(al2) * u - math.sin(al2) * w
        f3 = math.sin(al2) * u + math.cos(al2) * w
        k3 = f1 * f1 + f2 * f2 + f3 * f3 + a1 * a1 + d2 * d2 + 2 * d2 * f3
        k4 = math.cos(al1) * (f3 + d2)
        phi, radius = math.atan2(-f2, f1), math.hypot(f1, f2)
        if reduced_a1:
            s = (z - k4) / math.sin(al1) / radius if radius > 0 else 0.0
            s = max(-1.0, min(1.0, s)) if abs(s) <= 1 + 1e-9 else math.nan
            theta2s = [phi + math.asin(s), phi + math.pi - math.asin(s)][: 2 if radius else 1]
        elif reduced_s1:
            c = (r - k3) / (2 * a1) / radius if radius > 0 else 0.0
            c = max(-1.0, min(1.0, c)) if abs(c) <= 1 + 1e-9 else math.nan
            theta2s = [phi + math.acos(c), phi - math.acos(c)][: 2 if radius else 1]
        else:
            bx, by = (r - k3) / (2 * a1), (z - k4) / math.sin(al1)
            theta2s = [math.atan2(-f2 * bx + f1 * by, f1 * bx + f2 * by)]
        for th2 in theta2s:
            if math.isnan(th2):
                continue
            c2, s2 = math.cos(th2), math.sin(th2)
            g1 = a1 + c2 * f1 - s2 * f2
            g2 = math.cos(al1) * (s2 * f1 + c2 * f2) - math.sin(al1) * (f3 + d2)
            th1 = math.atan2(y, x) - math.atan2(g2, g1)
            candidates.append(np.array([th1, th2, th3]) - np.array(dh.theta_offset))
    lower, upper = np.array(params.joint_lower), np.array(params.joint_upper)
    found: list[FloatArray] = []
    for q in candidates:
        q = _newton(dh, q, np.asarray(point, dtype=float))
        if np.linalg.norm(reference_forward(dh, q)[:3, 3] - point) > _RESIDUAL_M:
            continue
        rep = q + 2 * np.pi * np.round(((lower + upper) / 2 - q) / (2 * np.pi))
        if np.any(rep < lower - 1e-12) or np.any(rep > upper + 1e-12):
            continue
        rep = np.clip(rep, lower, upper)
        if all(np.abs((rep - o + np.pi) % (2 * np.pi) - np.pi).max() >= 1e-7 for o in found):
            found.append(rep)
    return found


def _newton(dh: DHTable, q: FloatArray, point: FloatArray) -> FloatArray:
    """Three Newton steps with a central-difference Jacobian, each kept if it helps."""
    err = np.linalg.norm(reference_forward(dh, q)[:3, 3] - point)
    for _ in range(3):
        jac = np.empty((3, 3))
        for k in range(3):
            dq = np.zeros(3)
            dq[k] = 1e-6
            plus = reference_forward(dh, q + dq)[:3, 3]
            minus = reference_forward(dh, q - dq)[:3, 3]
            jac[:, k] = (plus - minus) / 2e-6
        res = reference_forward(dh, q)[:3, 3] - point
        trial = q - np.linalg.lstsq(jac, res, rcond=None)[0]
        err_t = np.linalg.norm(reference_forward(dh, trial)[:3, 3] - point)
        if err_t < err:
            q, err = trial, err_t
    return q
