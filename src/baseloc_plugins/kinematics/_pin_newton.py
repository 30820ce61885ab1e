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
solved by Gaussian elimination without pivoting (the matrix is symmetric positive
definite), one numpy operation per pivot over the whole batch.

Every number of a problem comes from elementwise operations and sums over the small axes
in a fixed order, so a problem gets bit for bit the same result whatever the batch around
it. The state of the batch is two ``(rows, m)`` arrays (``_Layout``): accepting the
improved problems is one masked copy (none when all improve), and dropping the finished
ones two ``compress``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from baseloc_core.types import BoolArray, FloatArray
from baseloc_plugins.kinematics._pin_chain import TWO_PI, SerialChain

_LAMBDA_MIN = 1e-12
_LAMBDA_MAX = 1e6
_SMALL_BATCH = 512  # above this many problems, temporaries of the Gram matrix outgrow caches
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


def rotation_error(
    target: FloatArray, current: FloatArray, out: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """Rotation vector ``log(R* R^T)`` and its angle, from column-major rotations.

    Parameters
    ----------
    target, current:
        ``(3, 3, m)`` columns of ``R*`` and ``R`` (``x[j]`` is column j, shape ``(3, m)``).
    out:
        Optional ``(3, m)`` array for the rotation vector.

    Returns
    -------
    tuple
        ``omega`` ``(3, m)`` in the axes of A (radians) and the angle ``(m,)`` in [0, pi].
    """
    # With M = R* R^T: vee(M - M^T) = sum_j R[:, j] x R*[:, j], trace(M) = sum_j R[:, j].R*[:, j]
    r, t = current, target
    v = np.empty((3, r.shape[-1]))
    for c, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):  # component c of the cross products
        x = r[:, a] * t[:, b]
        x -= r[:, b] * t[:, a]
        np.add(x[0] + x[1], x[2], out=v[c])  # the three columns, in a fixed order
    cos = 0.5 * ((r * t).sum(axis=0).sum(axis=0) - 1.0)  # 3 + 3 terms, in a fixed order
    sin = 0.5 * np.sqrt((v * v).sum(axis=0))
    angle = np.arctan2(sin, cos)
    # angle / (2 sin) -> 1/2 as the angle -> 0; v = 0 exactly gives omega = 0
    omega = np.multiply(v, 0.5 * angle / np.maximum(sin, 1e-300), out=out)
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


def spd_solve(aug: FloatArray) -> FloatArray:
    """Solve ``a x = b`` for symmetric positive definite ``a`` ``(d, d, m)``, given as the
    augmented ``[a | b]`` ``(d, d + 1, m)`` (overwritten); returns ``x`` ``(d, m)``.

    Gaussian elimination without pivoting (stable for such matrices, G. H. Golub and C. F.
    Van Loan, "Matrix Computations", 4th ed., section 4.2), then back substitution by
    columns, vectorised over the batch.
    """
    d = aug.shape[0]
    for j in range(d - 1):
        f = aug[j + 1 :, j] / aug[j, j]
        aug[j + 1 :, j + 1 :] -= f[:, None] * aug[j, None, j + 1 :]
    b = aug[:, d]
    for i in range(d - 1, 0, -1):
        b[i] /= aug[i, i]
        b[:i] -= aug[:i, i] * b[i]
    b[0] /= aug[0, 0]
    return b


def damped_step(jac: FloatArray, e: FloatArray, lam: FloatArray) -> FloatArray:
    """The Levenberg-Marquardt step ``(n, m)`` for Jacobians ``(d, n, m)`` and residuals.

    The Gram matrix sums at most 7 products per entry (numpy sums 8 or more terms of a
    lone problem pairwise, of a batch in order).
    """
    d, n, m = jac.shape
    rows = n >= d  # (J J^T + lambda I) y = e, dq = J^T y; else (J^T J + lambda I) dq = J^T e
    size = d if rows else n
    aug = np.empty((size, size + 1, m))
    factors = jac if rows else jac.transpose(1, 0, 2)
    if m <= _SMALL_BATCH:
        np.sum(factors[:, None] * factors[None], axis=2, out=aug[:, :size])
    else:  # the same sums, entry by entry, in cache-sized temporaries
        for i in range(size):
            for j in range(i, size):
                np.sum(factors[i] * factors[j], axis=0, out=aug[i, j])
                aug[j, i] = aug[i, j]
    if rows:
        aug[:, size] = e
    else:
        np.sum(jac * e[:, None], axis=0, out=aug[:, size])
    aug.reshape(size * (size + 1), m)[:: size + 2] += lam
    x = spd_solve(aug)
    return np.asarray((jac * x[:, None]).sum(axis=0)) if rows else x


@dataclass(frozen=True)
class Bounds:
    """Joint limits as ``project`` uses them: only the limited joints, as ``(r, 1)`` columns.

    Attributes
    ----------
    rows:
        Joints whose range is less than a full turn (or prismatic), in ``q`` order.
    lower, upper:
        Their limits, radians (metres for prismatic joints).
    angle:
        Which of them are angles (may be turned by 2 pi).
    """

    rows: np.ndarray
    lower: FloatArray
    upper: FloatArray
    angle: BoolArray

    @classmethod
    def of(cls, chain: SerialChain) -> Bounds:
        rows = np.nonzero(~chain.wraps)[0]
        return cls(
            rows, chain.lower[rows, None], chain.upper[rows, None], chain.revolute[rows, None]
        )


def project(q: FloatArray, bounds: Bounds) -> FloatArray:
    """Bring ``q`` ``(n, m)`` inside the limits in place: turn angles by 2 pi if that
    suffices, else clip; full-turn joints are left alone."""
    if not bounds.rows.size:
        return q
    sub = q[bounds.rows]
    lo, hi = bounds.lower, bounds.upper
    turned = np.where(sub > hi, sub - TWO_PI, np.where(sub < lo, sub + TWO_PI, sub))
    sub = np.where(bounds.angle & (turned >= lo) & (turned <= hi), turned, sub)
    q[bounds.rows] = np.clip(sub, lo, hi)
    return q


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


class _Layout:
    """Rows of the batch state, in two arrays: what a step replaces (``q``, residual ``e``,
    ``|e|^2``, position and angle errors, Jacobian), and what it keeps (damping, iteration
    budget, problem index, the target: point and, in pose mode, the rotation's nine
    entries by columns)."""

    def __init__(self, n: int, d: int) -> None:
        self.n, self.d = n, d
        self.q = slice(0, n)
        self.e = slice(n, n + d)
        self.err2, self.pos, self.ang = n + d, n + d + 1, n + d + 2
        self.jac = slice(n + d + 3, n + d + 3 + d * n)
        self.step = self.jac.stop
        self.lam, self.budget, self.ids = 0, 1, 2
        self.point = slice(3, 6)
        self.cols = slice(6, 6 + 9 * (d == 6))
        self.kept = self.cols.stop


def _evaluate(
    chain: SerialChain, lay: _Layout, q: FloatArray, kept: FloatArray, out: FloatArray
) -> None:
    """The replaced rows ``out`` for configurations ``q`` ``(n, m)`` and the targets held in
    the kept rows ``kept``."""
    frames, tool = chain.frames(q)
    out[lay.q] = q
    e = out[lay.e]
    np.subtract(kept[lay.point], tool[3], out=e[:3])
    np.sqrt((e[:3] * e[:3]).sum(axis=0), out=out[lay.pos])
    if lay.d == 6:
        cols = kept[lay.cols].reshape(3, 3, -1)
        _, angle = rotation_error(cols, tool[:3], out=e[3:])
        out[lay.ang] = angle
    else:
        out[lay.ang] = 0.0
    out[lay.err2] = (e * e).sum(axis=0)
    chain.jacobian(frames, tool, lay.d == 6, out=out[lay.jac].reshape(lay.d, lay.n, -1))


def solve(
    chain: SerialChain,
    targets: Targets,
    q0: FloatArray,
    opts: Options | tuple[Options, ...],
    group: np.ndarray | None = None,
) -> NewtonResult:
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
        Budget, damping, tolerance and trust region; or several, problem ``i`` following
        ``opts[group[i]]`` (they must share ``tol`` and ``max_step``), so that runs with
        different budgets share the iterations of one batch.
    group:
        ``(m,)`` index into ``opts`` when it is a tuple.

    Returns
    -------
    NewtonResult
        The last accepted configuration of each problem and its errors.
    """
    n, m = q0.shape
    lay = _Layout(n, 6 if targets.columns is not None else 3)
    options = opts if isinstance(opts, tuple) else (opts,)
    which = np.zeros(m, dtype=np.intp) if group is None else group
    tol, max_step = options[0].tol, options[0].max_step
    assert all(o.tol == tol and o.max_step == max_step for o in options)
    bounds = Bounds.of(chain)
    kept = np.empty((lay.kept, m))
    kept[lay.lam] = np.array([o.lam0 for o in options])[which]
    kept[lay.budget] = np.array([o.max_iter for o in options], dtype=float)[which]
    kept[lay.ids] = np.arange(m)
    kept[lay.point] = targets.points
    if targets.columns is not None:
        kept[lay.cols] = targets.columns.reshape(9, m)
    state = np.empty((lay.step, m))
    _evaluate(chain, lay, project(q0.copy(), bounds), kept, state)
    out = np.empty((n + 2, m))  # q, position error, angle error
    rows = [*range(n), lay.pos, lay.ang]
    for it in range(max(o.max_iter for o in options) + 1):
        live = (state[lay.pos] > tol) | (state[lay.ang] > tol)
        live &= (kept[lay.lam] <= _LAMBDA_MAX) & (kept[lay.budget] > it)
        if not live.all():
            done = ~live
            out[:, kept[lay.ids, done].astype(np.intp)] = state[rows][:, done]
            state, kept = np.compress(live, state, axis=1), np.compress(live, kept, axis=1)
            if not state.shape[1]:
                break
        mm = state.shape[1]
        jac = state[lay.jac].reshape(lay.d, n, mm)
        dq = damped_step(jac, state[lay.e], kept[lay.lam])
        big = np.abs(dq).max(axis=0)
        dq *= np.minimum(1.0, max_step / np.maximum(big, 1e-300))
        dq += state[lay.q]
        trial = np.empty((lay.step, mm))
        _evaluate(chain, lay, project(dq, bounds), kept, trial)
        ok = trial[lay.err2] < state[lay.err2]
        if ok.all():
            state = trial
        else:
            np.copyto(state, trial, where=ok)
        lam = kept[lay.lam]
        lam *= np.where(ok, 0.1, 10.0)
        np.maximum(lam, _LAMBDA_MIN, out=lam)
    return NewtonResult(out[:n], out[n], out[n + 1])


def unit_columns(rotations: FloatArray) -> FloatArray:
    """``(m, 3, 3)`` rotation matrices as column-major ``(3, 3, m)`` (``out[j]`` = column j)."""
    return np.ascontiguousarray(rotations.transpose(2, 1, 0))
