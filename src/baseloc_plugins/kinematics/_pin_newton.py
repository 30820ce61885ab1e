"""Batched damped least-squares (Levenberg-Marquardt) inverse kinematics of a serial chain.

Every problem of the batch is one (target, start configuration) pair; all are iterated at
once with numpy, the batch on the last axis. One iteration:

1. residual ``e = [p* - p; log(R* R^T)]`` (pose) or ``e = p* - p`` (position), in the axes
   of A; ``log`` is the rotation vector of SO(3) (angle times axis), so that
   ``exp([J_w dq]) R ~ R*`` to first order;
2. step ``dq = J^T (J J^T + lambda I)^-1 e`` when the chain has at least as many joints as
   the task has dimensions (the minimum-norm step for redundant chains), else
   ``dq = (J^T J + lambda I)^-1 J^T e``; Levenberg's damping ``lambda`` (K. Levenberg,
   Quart. Appl. Math. 2, 1944; D. W. Marquardt, J. SIAM 11, 1963) is divided by 10 after a
   step that lowers ``|e|`` and multiplied by 10 after one that does not (rejected);
3. joint limits: an angle beyond a limit is turned by 2 pi when that brings it inside,
   otherwise clipped (projected); angles of joints whose range spans a full turn are free.

A problem stops when both errors are below ``tol`` (converged), when ``lambda`` exceeds
``_LAMBDA_MAX`` (stalled) or after ``max_iter`` iterations. The small dense systems are
solved by an unrolled Cholesky factorisation over the batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from baseloc_core.types import BoolArray, FloatArray
from baseloc_plugins.kinematics._pin_chain import TWO_PI, SerialChain

_LAMBDA_MIN = 1e-12
_LAMBDA_MAX = 1e6
_SMALL_BATCH = 1024  # below this many problems, fewer and larger numpy calls are faster
_NEAR_PI_SIN = 1e-3  # below this sin(angle), with cos < 0, the log uses the symmetric part


@dataclass(frozen=True)
class Targets:
    """IK targets, batch last: ``points`` ``(3, m)`` metres; ``columns`` ``(3, 3, m)`` (the
    columns of the tool rotation, ``columns[j]`` is column j) or ``None`` for position."""

    points: FloatArray
    columns: FloatArray | None

    def take(self, idx: np.ndarray) -> Targets:
        cols = None if self.columns is None else self.columns[..., idx]
        return Targets(self.points[:, idx], cols)


def rotation_error(target: FloatArray, current: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rotation vector ``log(R* R^T)`` and its angle, from column-major rotations.

    Parameters
    ----------
    target, current:
        ``(3, 3, m)`` columns of ``R*`` and ``R`` (``x[j]`` is column j, shape ``(3, m)``).

    Returns
    -------
    tuple
        ``omega`` ``(3, m)`` in the axes of A (radians) and the angle ``(m,)`` in [0, pi].
    """
    # With M = R* R^T: vee(M - M^T) = sum_j R[:, j] x R*[:, j], trace(M) = sum_j R[:, j].R*[:, j]
    r, t = current, target
    v = np.zeros_like(r[0])
    v[0] = (r[:, 1] * t[:, 2] - r[:, 2] * t[:, 1]).sum(0)
    v[1] = (r[:, 2] * t[:, 0] - r[:, 0] * t[:, 2]).sum(0)
    v[2] = (r[:, 0] * t[:, 1] - r[:, 1] * t[:, 0]).sum(0)
    cos = 0.5 * ((r * t).sum((0, 1)) - 1.0)
    sin = 0.5 * np.sqrt((v * v).sum(0))
    angle = np.arctan2(sin, cos)
    small = sin < 1e-8
    factor = np.where(small, 0.5 + angle * angle / 12.0, angle / (2.0 * np.where(small, 1.0, sin)))
    omega = v * factor
    near_pi = (cos < 0.0) & (sin < _NEAR_PI_SIN)
    if near_pi.any():
        omega[:, near_pi] = _log_near_pi(
            t[..., near_pi], r[..., near_pi], v[:, near_pi], cos[near_pi], angle[near_pi]
        )
    return omega, angle


def _log_near_pi(
    t: FloatArray, r: FloatArray, v: FloatArray, cos: FloatArray, angle: FloatArray
) -> FloatArray:
    # (M + M^T) / 2 - cos I = (1 - cos) a a^T: the axis from its largest diagonal entry,
    # its sign from the (small but exact in sign) skew part
    m_ab = sum(t[j][:, None, :] * r[j][None, :, :] for j in range(3))  # M = R* R^T
    sym = 0.5 * (m_ab + m_ab.transpose(1, 0, 2)) - cos * np.eye(3)[:, :, None]
    k = np.argmax(np.stack([sym[0, 0], sym[1, 1], sym[2, 2]]), axis=0)
    cols = np.take_along_axis(sym, k[None, None, :], axis=1)[:, 0]  # (3, m)
    diag = np.take_along_axis(cols, k[None, :], axis=0)[0]
    axis = cols / np.sqrt(np.maximum(diag * (1.0 - cos), 1e-300))
    axis *= np.where((axis * v).sum(0) < 0.0, -1.0, 1.0)
    return np.asarray(axis * angle)


def residual(targets: Targets, tool: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Task residual ``(d, m)``, position error ``(m,)`` (metres) and angle error (radians)."""
    dp = targets.points - tool[3]
    pos = np.sqrt((dp * dp).sum(0))
    if targets.columns is None:
        return dp, pos, np.zeros_like(pos)
    omega, angle = rotation_error(targets.columns, tool[:3])
    return np.concatenate([dp, omega]), pos, angle


def spd_solve(a: FloatArray, b: FloatArray) -> FloatArray:
    """Solve ``a x = b`` for symmetric positive definite ``a`` ``(d, d, m)``, ``b`` ``(d, m)``.

    Cholesky ``a = L L^T`` unrolled over the small dimension, vectorised over the batch.
    """
    d = a.shape[0]
    low: list[list[FloatArray]] = [[] for _ in range(d)]
    inv: list[FloatArray] = []
    for j in range(d):
        acc = a[j, j].copy()
        for k in range(j):
            acc -= low[j][k] * low[j][k]
        inv.append(1.0 / np.sqrt(np.maximum(acc, 1e-300)))
        for i in range(j + 1, d):
            acc = a[i, j].copy()
            for k in range(j):
                acc -= low[i][k] * low[j][k]
            low[i].append(acc * inv[j])
        low[j].append(inv[j])  # placeholder for the diagonal; never read as L[j][j]
    y: list[FloatArray] = []
    for i in range(d):
        acc = b[i].copy()
        for k in range(i):
            acc -= low[i][k] * y[k]
        y.append(acc * inv[i])
    x: list[FloatArray] = [y[0]] * d
    for i in reversed(range(d)):
        acc = y[i].copy()
        for k in range(i + 1, d):
            acc -= low[k][i] * x[k]
        x[i] = acc * inv[i]
    return np.array(x)


def _gram(jac: FloatArray, rows: bool) -> FloatArray:
    """``J J^T`` (``rows``) or ``J^T J`` for a batch ``(d, n, m)``.

    Plain elementwise products summed in a fixed order: every problem's result is the same
    whatever the batch around it (``einsum``'s SIMD kernels are not), so a target solved
    alone gets the very same solutions as in a batch.
    """
    if not rows:
        jac = jac.transpose(1, 0, 2)
    d, n, m = jac.shape
    if m <= _SMALL_BATCH:  # the same sums in the same order, in fewer numpy calls
        return np.asarray((jac[:, None] * jac[None]).sum(axis=2))
    out = np.empty((d, d, m))
    for i in range(d):
        for j in range(i, d):
            acc = jac[i, 0] * jac[j, 0]
            for k in range(1, n):
                acc += jac[i, k] * jac[j, k]
            out[i, j] = acc
            out[j, i] = acc
    return out


def _times_transposed(jac: FloatArray, v: FloatArray) -> FloatArray:
    """``J^T v`` ``(n, m)`` for ``J`` ``(d, n, m)`` and ``v`` ``(d, m)`` (fixed order)."""
    out = jac[0] * v[0]
    for i in range(1, jac.shape[0]):
        out += jac[i] * v[i]
    return np.asarray(out)


def damped_step(jac: FloatArray, e: FloatArray, lam: FloatArray) -> FloatArray:
    """The Levenberg-Marquardt step ``(n, m)`` for Jacobians ``(d, n, m)`` and residuals."""
    d, n, _ = jac.shape
    if n >= d:
        a = _gram(jac, rows=True)
        a[np.arange(d), np.arange(d)] += lam
        return _times_transposed(jac, spd_solve(a, e))
    a = _gram(jac, rows=False)
    a[np.arange(n), np.arange(n)] += lam
    return spd_solve(a, _times_transposed(jac, e))


def project(
    q: FloatArray, lower: FloatArray, upper: FloatArray, free: BoolArray, angle: BoolArray
) -> FloatArray:
    """Bring ``q`` ``(n, m)`` inside the limits: turn angles by 2 pi if that suffices, else
    clip. Rows where ``free`` (full-turn angle joints) are left alone."""
    lo, hi = lower[:, None], upper[:, None]
    turned = np.where(q > hi, q - TWO_PI, np.where(q < lo, q + TWO_PI, q))
    q = np.where(angle[:, None] & (turned >= lo) & (turned <= hi), turned, q)
    return np.where(free[:, None], q, np.clip(q, lo, hi))


@dataclass
class NewtonResult:
    """Outcome of ``solve``: ``q`` ``(n, m)``, errors ``(m,)`` in metres and radians."""

    q: FloatArray
    position_error: FloatArray
    angle_error: FloatArray


@dataclass(frozen=True)
class Options:
    """Settings of one ``solve``.

    Attributes
    ----------
    max_iter:
        Iteration budget per problem.
    lam0:
        Initial damping (m^2 for the position rows).
    tol:
        Stop when the position error (metres) and angle error (radians) are below it.
    max_step:
        Largest joint change per iteration, radians (a trust region for far starts).
    """

    max_iter: int
    lam0: float
    tol: float
    max_step: float


def solve(chain: SerialChain, targets: Targets, q0: FloatArray, opts: Options) -> NewtonResult:
    """Run damped Newton from every start ``q0`` ``(n, m)`` towards its target.

    Parameters
    ----------
    chain:
        The kinematics.
    targets:
        One target per problem (batch ``m``), in A.
    q0:
        Start configurations, radians (metres for prismatic joints).
    opts:
        Budget, damping, tolerance and trust region.

    Returns
    -------
    NewtonResult
        The last accepted configuration of each problem and its errors.
    """
    pose = targets.columns is not None
    free, angle = chain.wraps, chain.revolute
    q = project(q0, chain.lower, chain.upper, free, angle)
    axes, origins, tool = chain.screws(q)
    e, pos, ang = residual(targets, tool)
    jac = chain.jacobian(axes, origins, tool, pose)
    out_q, out_pos, out_ang = q.copy(), pos.copy(), ang.copy()
    err2 = (e * e).sum(0)
    lam = np.full(q.shape[1], opts.lam0)
    ids = np.arange(q.shape[1])
    tg = targets
    tol = opts.tol
    for _ in range(opts.max_iter):
        live = ~((pos <= tol) & (ang <= tol)) & (lam <= _LAMBDA_MAX)
        if not live.all():
            out_q[:, ids], out_pos[ids], out_ang[ids] = q, pos, ang
            ids, q, e, err2, lam, jac = (
                ids[live],
                q[:, live],
                e[:, live],
                err2[live],
                lam[live],
                jac[..., live],
            )
            pos, ang = pos[live], ang[live]
            tg = tg.take(live)
        if not ids.size:
            break
        dq = damped_step(jac, e, lam)
        big = np.abs(dq).max(0)
        dq *= np.minimum(1.0, opts.max_step / np.maximum(big, 1e-300))
        qn = project(q + dq, chain.lower, chain.upper, free, angle)
        axes, origins, tooln = chain.screws(qn)
        en, posn, angn = residual(tg, tooln)
        err2n = (en * en).sum(0)
        ok = err2n < err2
        lam = np.where(ok, np.maximum(lam * 0.1, _LAMBDA_MIN), lam * 10.0)
        if ok.all():
            q, e, err2, pos, ang = qn, en, err2n, posn, angn
            jac = chain.jacobian(axes, origins, tooln, pose)
        elif ok.any():
            q = np.where(ok, qn, q)
            e = np.where(ok, en, e)
            err2, pos, ang = (
                np.where(ok, err2n, err2),
                np.where(ok, posn, pos),
                np.where(ok, angn, ang),
            )
            jac = np.where(ok, chain.jacobian(axes, origins, tooln, pose), jac)
    out_q[:, ids], out_pos[ids], out_ang[ids] = q, pos, ang
    return NewtonResult(out_q, out_pos, out_ang)


def unit_columns(rotations: FloatArray) -> FloatArray:
    """``(m, 3, 3)`` rotation matrices as column-major ``(3, 3, m)`` (``out[j]`` = column j)."""
    return np.ascontiguousarray(rotations.transpose(2, 1, 0))
