"""``analytic_3r``: any 3R positioning arm given by DH parameters, with closed-form IK.

The inverse kinematics follows Pieper's elimination (D. L. Pieper, "The kinematics of
manipulators under computer control", PhD thesis, Stanford, 1968; as presented in J. J.
Craig, "Introduction to Robotics", 3rd ed., section 4.6, "Pieper's solution when three axes
intersect"): the squared distance of the tool point from a fixed point of the first axis
and its height along that axis do not depend on theta1; eliminating theta2 between them
leaves one equation in theta3, a quartic in ``t = tan(theta3 / 2)``. Every real root gives
one (theta1, theta2, theta3). The IK is vectorised over targets, without a Python loop per
point: all quartics are factored at once in closed form (Ferrari), theta2 and theta1 follow
by back-substitution, the tool point is checked in closed form, and Newton steps on the
joints are left to the few candidates that miss (near folds). Craig writes the wrist centre
of a 6R arm; here the same point is the tool point of the 3R arm.

Frames
------
A is the arm base frame (``baseloc_core.types``). Internally every arm is brought to one
form, Craig's modified DH (Khalil & Kleinfinger, "A new geometric notation for open and
closed-loop robots", ICRA 1986)::

    A -> B = Rx(alpha0) Tx(a0)                      constant base transform
      -> Rz(theta1) Tz(d1) Rx(alpha1) Tx(a1)
      -> Rz(theta2) Tz(d2) Rx(alpha2) Tx(a2)
      -> Rz(theta3) Tz(d3)                            frame 3 of the modified convention
      -> tool point ``tool3`` (constant, in frame 3)

``theta_i = q_i + theta_offset_i``. A standard-DH arm (Denavit & Hartenberg 1955,
``T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``) has the same form because
``Tx(a) Rx(alpha) = Rx(alpha) Tx(a)``: ``B = I``, (alpha1, a1), (alpha2, a2) are its first two
twists and lengths, and ``Tx(a3) Rx(alpha3)`` moves into the tool.

``link_frames(q)`` returns four frames: 0 is A; frame ``i`` (1..3) is the *joint frame* of
joint i: its z axis is the axis of joint i, its origin the foot of the common normal from
the previous axis (before the offset ``d_i``), and it turns with ``q_i`` from the zero
position (the theta offset is folded into the constant transform to the next joint). These
are also the URDF link frames of ``urdf()``, whose fixed origins then only need roll and
yaw angles (exact, no gimbal lock).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal, Self

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from baseloc_core.errors import ConfigError
from baseloc_core.interfaces import KinematicModel, KinematicTags
from baseloc_core.params import Mount
from baseloc_core.types import (
    BoolArray,
    FloatArray,
    IKSolutions,
    IKTargets,
    LinkShape,
    RobotGeometry,
    ShapeKind,
    UrdfDescription,
    continuous_joints,
)

Vec3 = tuple[float, float, float]

_HALF_PI = 0.5 * math.pi
_DH_FIELDS = ("convention", "a", "alpha", "d", "theta_offset", "tool")
_ZERO_LENGTH_M = 1e-12  # segments shorter than this carry no shape
_ZERO_REL = 1e-9  # relative size below which a1, sin(alpha1) or a coefficient is zero
_IMAG_TOL = 1e-5  # |Im t| / (1 + |t|^2) up to which a root counts as real (split double root)
_DISTINCT_RAD = 1e-7  # solutions closer than this (every joint, modulo 2 pi) are one
_LIMIT_TOL_RAD = 1e-12
_BACKWARD_TOL = 1e-12  # relative backward error of Ferrari's factorisation still accepted
_NEWTON_STEPS = 2
_ALUMINIUM_KG_M3 = 2700.0

# Eight sample angles psi of E(theta3), their basis [1, cos, sin, cos 2, sin 2] (8, 5), and
# the cosines and sines of delta = psi - pi and 2 delta (4, 8), for the shift of the roots.
_SAMPLES = np.arange(8) * (np.pi / 4)
_SAMPLE_BASIS = np.stack(
    [np.ones(8), np.cos(_SAMPLES), np.sin(_SAMPLES), np.cos(2 * _SAMPLES), np.sin(2 * _SAMPLES)],
    axis=1,
)
_SHIFT_TRIG = np.stack(
    [
        np.cos(_SAMPLES - np.pi),
        np.sin(_SAMPLES - np.pi),
        np.cos(2 * (_SAMPLES - np.pi)),
        np.sin(2 * (_SAMPLES - np.pi)),
    ]
)
# the pairs (i, j), i < j, of solution slots, in the order in which duplicates are removed
_PAIRS = (np.array([0, 0, 1, 0, 1, 2]), np.array([1, 2, 2, 3, 3, 3]))
# for each validity pattern sum(2^slot) of the four slots, the slot order with the valid
# ones first (stable)
_SLOT_BITS = np.array([1, 2, 4, 8])
_VALID_FIRST = np.array(
    [sorted(range(4), key=lambda slot: not (pattern >> slot) & 1) for pattern in range(16)]
)

_Vectors = tuple[FloatArray, FloatArray, FloatArray]  # x, y, z components of a batch
_Columns = tuple[_Vectors, _Vectors, _Vectors]  # of a batch of 3x3 matrices


@dataclass(frozen=True)
class DHTable:
    """Resolved DH description of the arm (preset filled in), lengths in metres, angles in
    radians; see ``Analytic3R.Params`` for the meaning of each list."""

    convention: Literal["standard", "modified"]
    a: Vec3
    alpha: Vec3
    d: Vec3
    theta_offset: Vec3
    tool: Vec3


WENGER_ORTHOGONAL = DHTable(
    # Wenger's orthogonal cuspidal arm in modified DH: d2=1, d3=2, d4=1.5, r2=1, r3=0 m
    # (span d2 + d3 + d4 = 4.5 m; reach sqrt(49/4 + 3 sqrt(10)) = 4.662 m from the origin of
    # A, at q2 = 0, tan q3 = 1/3); see tests/data/wenger_3r.json.
    convention="modified",
    a=(0.0, 1.0, 2.0),
    alpha=(0.0, -_HALF_PI, _HALF_PI),
    d=(0.0, 1.0, 0.0),
    theta_offset=(0.0, 0.0, 0.0),
    tool=(1.5, 0.0, 0.0),
)
"""DH values of the ``wenger_orthogonal`` preset (P. Wenger, "A new general formalism for
the kinematic analysis of all nonredundant manipulators", ICRA 1992)."""


def _rx(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rz(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]])


def _trans(x: float, y: float, z: float) -> FloatArray:
    out = np.eye(4)
    out[:3, 3] = (x, y, z)
    return out


def _cos_sin_of_half_tangent(t: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Cosine and sine of ``2 atan(t)``: ``(1 - t^2, 2 t) / (1 + t^2)``."""
    two = 2.0 / (1.0 + t * t)
    return two - 1.0, t * two


def _cos_sin(angle: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Cosine and sine of ``angle`` (any shape, radians) from ``t = tan(angle / 2)``, to
    about 1e-16 (t stays finite in floating point: 1.6e16 at pi). numpy's tangent is
    vectorised; its cosine and sine loop over libm, several times slower."""
    return _cos_sin_of_half_tangent(np.tan(0.5 * angle))


def _turn(frames: FloatArray, c: FloatArray, s: FloatArray) -> None:
    """``frames <- frames Rz`` in place, for frames ``(4, 4, m)`` (the configurations last)
    and the cosines, sines ``(m,)`` of the angles: only the x and y columns change."""
    x, y = frames[:3, 0], frames[:3, 1]
    xs = x * s
    x *= c
    x += y * s
    y *= c
    y -= xs


def _rotate_z(c: FloatArray, s: FloatArray, v: _Vectors) -> _Vectors:
    """``Rz v`` for the cosines, sines of the angles and a vector given by its components."""
    return c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]


def _cross(u: _Vectors, v: _Vectors) -> _Vectors:
    """``u x v`` for vectors given by their components."""
    return u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]


def _largest_cubic_root(b: FloatArray, c: FloatArray, d: FloatArray) -> FloatArray:
    """Largest real root of ``u^3 + b u^2 + c u + d = 0``, elementwise.

    Cardano and Viete (Abramowitz & Stegun, "Handbook of Mathematical Functions", 3.8.2):
    with ``u = w - b/3``, ``w^3 + P w + Q = 0``. If ``(Q/2)^2 + (P/3)^3 <= 0`` the three
    roots are real, the largest ``2 sqrt(-P/3) cos(phi/3)`` with ``cos(phi) = -(Q/2)
    (-P/3)^(-3/2)``; otherwise the one real root is ``v - P / (3 v)``, ``v`` the cube root
    of ``-Q/2 - sign(Q) sqrt((Q/2)^2 + (P/3)^3)`` (the sum without cancellation). One
    Newton step restores the digits these lose where roots nearly coincide.
    """
    big_p = c - b * b / 3.0
    big_q = (2.0 / 27.0 * b * b - c / 3.0) * b + d
    disc = 0.25 * big_q * big_q + big_p * big_p * big_p / 27.0
    rad = np.sqrt(np.maximum(-big_p / 3.0, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = np.arccos(np.clip(-0.5 * big_q / (rad * rad * rad), -1.0, 1.0))
        v = np.cbrt(-0.5 * big_q - np.copysign(np.sqrt(np.maximum(disc, 0.0)), big_q))
        w = np.where(disc > 0.0, v - big_p / (3.0 * v), 2.0 * rad * np.cos(phi / 3.0))
        u = np.where(np.isnan(w), 0.0, w) - b / 3.0  # P = Q = 0: the triple root -b/3
        slope = (3.0 * u + 2.0 * b) * u + c
        return np.asarray(np.where(slope != 0.0, u - (((u + b) * u + c) * u + d) / slope, u))


def _quadratic_factors(
    a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Real quadratic factors of the quartics ``t^4 + a t^3 + b t^2 + c t + d`` ``(n,)``.

    Returns ``alpha`` and ``gamma`` ``(2, n)``, the quartic being ``(t^2 + alpha_0 t +
    gamma_0)(t^2 + alpha_1 t + gamma_1)``, and the backward error ``(n,)``: the largest
    coefficient error of that product relative to the largest coefficient of the quartic.

    Ferrari's method (Cardano, "Ars Magna", 1545, ch. 39; A&S 3.8.3): with ``t = y - a/4``
    the quartic is ``y^4 + p y^2 + q y + r``, and for every m it equals ``(y^2 + m)^2 -
    ((2m - p) y^2 - q y + m^2 - r)``. The bracket is the square ``(s y - e)^2`` when
    ``q^2 = 4 (2m - p)(m^2 - r)``, a cubic in m; its largest root has ``2m - p >= 0`` (the
    cubic is ``-q^2 <= 0`` at ``m = p/2``), so ``s = sqrt(2m - p)`` is real and the quartic
    is ``(y^2 + s y + m - e)(y^2 - s y + m + e)`` with ``e = q / (2s) = sign(q) sqrt(m^2 -
    r)``. Each form of e loses digits somewhere (s near 0, m^2 near r): the one with the
    smaller backward error is kept.
    """
    a2 = a * a
    p = b - 0.375 * a2
    q = c - 0.5 * a * b + 0.125 * a2 * a
    r = d - 0.25 * a * c + 0.0625 * a2 * b - 3.0 / 256.0 * a2 * a2
    m = _largest_cubic_root(-0.5 * p, -r, 0.5 * p * r - 0.125 * q * q)
    s = np.sqrt(np.maximum(2.0 * m - p, 0.0))
    alpha = np.stack([0.5 * a + s, 0.5 * a - s])
    base, skew = 0.0625 * a2 + m, 0.25 * a * s  # gamma = base + skew - e, base - skew + e

    def error(e: FloatArray) -> FloatArray:
        g0, g1 = base + skew - e, base - skew + e
        return np.asarray(
            np.maximum(np.abs(alpha[0] * g1 + alpha[1] * g0 - c), np.abs(g0 * g1 - d))
        )

    with np.errstate(divide="ignore", invalid="ignore"):
        e_q = np.where(s > 0.0, 0.5 * q / s, 0.0)
    e_r = np.copysign(np.sqrt(np.maximum(m * m - r, 0.0)), q)
    err_q, err_r = error(e_q), error(e_r)
    e = np.where(err_q <= err_r, e_q, e_r)
    gamma = np.stack([base + skew - e, base - skew + e])
    err = np.maximum(np.minimum(err_q, err_r), np.abs(alpha[0] * alpha[1] + 2.0 * base - b))
    size = np.maximum(np.maximum(1.0, np.abs(a)), np.maximum(np.abs(b), np.abs(c)))
    return alpha, gamma, err / np.maximum(size, np.abs(d))


def _quadratic_roots(alpha: FloatArray, gamma: FloatArray) -> FloatArray:
    """Real roots ``(4, n)`` (NaN-padded) of the factors ``t^2 + alpha_k t + gamma_k``
    ``(2, n)``. The larger root comes without cancellation, the smaller from the product
    ``gamma``. A complex pair within ``_IMAG_TOL`` of the real axis (``|Im t| <= _IMAG_TOL
    (1 + |t|^2)``, ``|t|^2 = gamma``) is a double root split by rounding, as at a fold: it
    gives one root, its real part."""
    disc = 0.25 * alpha * alpha - gamma
    real = disc >= 0.0
    near = ~real & (-disc <= (_IMAG_TOL * (1.0 + gamma)) ** 2)
    large = -0.5 * alpha - np.copysign(np.sqrt(np.maximum(disc, 0.0)), alpha)
    with np.errstate(divide="ignore", invalid="ignore"):
        small = np.where(large != 0.0, gamma / large, 0.0)
    first = np.where(real, large, np.where(near, -0.5 * alpha, np.nan))
    second = np.where(real, small, np.nan)
    return np.concatenate([first, second])


def _companion_roots(monic: FloatArray) -> FloatArray:
    """Real roots ``(4, k)`` (NaN-padded) of the quartics ``t^4 + a t^3 + b t^2 + c t + d``
    with coefficients ``(4, k)`` = (a, b, c, d): eigenvalues of the companion matrices,
    roots within ``_IMAG_TOL`` of the real axis taken as real."""
    companion = np.zeros((monic.shape[1], 4, 4))
    companion[:, 0, :] = -monic.T
    companion[:, 1, 0] = companion[:, 2, 1] = companion[:, 3, 2] = 1.0
    t = np.linalg.eigvals(companion).T
    return np.where(np.abs(t.imag) <= _IMAG_TOL * (1.0 + np.abs(t) ** 2), t.real, np.nan)


def _real_quartic_roots(monic: FloatArray) -> FloatArray:
    """Real roots ``(4, n)`` (NaN-padded; a double root may come once) of the quartics
    ``t^4 + a t^3 + b t^2 + c t + d`` with finite coefficients ``monic`` ``(4, n)`` = (a, b,
    c, d).

    From Ferrari's factorisation, or, where its backward error exceeds ``_BACKWARD_TOL``
    (close complex pairs: about one target in 400 on random arms, none of them with a real
    root in sampling), from the companion-matrix eigenvalues. Both are backward stable, so
    the roots are as accurate as the quartic allows: Newton steps on it gain nothing.
    """
    alpha, gamma, backward = _quadratic_factors(*monic)
    t = _quadratic_roots(alpha, gamma)
    redo = np.nonzero(~(backward <= _BACKWARD_TOL))[0]
    if len(redo):
        t[:, redo] = _companion_roots(monic[:, redo])
    return t


# Trigonometric polynomials in theta3: an affine one is [c0, c_cos, c_sin]; a quadratic one
# is [c0, c_cos, c_sin, c_cos2, c_sin2] (products of affine ones, with c^2 = (1 + cos2)/2,
# s^2 = (1 - cos2)/2, c s = sin2/2).
def _trig_product(u: FloatArray, v: FloatArray) -> FloatArray:
    return np.array(
        [
            u[0] * v[0] + 0.5 * (u[1] * v[1] + u[2] * v[2]),
            u[0] * v[1] + u[1] * v[0],
            u[0] * v[2] + u[2] * v[0],
            0.5 * (u[1] * v[1] - u[2] * v[2]),
            0.5 * (u[1] * v[2] + u[2] * v[1]),
        ]
    )


def _pad5(u: FloatArray) -> FloatArray:
    return np.concatenate([u, [0.0, 0.0]])


def _axis_pitch_yaw(axis: FloatArray) -> tuple[float, float]:
    """Pitch and yaw of ``Rz(yaw) Ry(pitch)``, the rotation taking z onto the unit ``axis``."""
    return math.atan2(math.hypot(axis[0], axis[1]), axis[2]), math.atan2(axis[1], axis[0])


@dataclass(frozen=True)
class _Segment:
    name: str
    frame: int
    p0: FloatArray
    p1: FloatArray


class Analytic3R(KinematicModel):
    """A 3R positioning arm of any DH structure, with every IK solution in closed form.

    Up to four IK solutions per target (``max_solutions = 4``), exact to 1e-9 m, within the
    joint limits and distinct modulo 2 pi. The tool pose of ``forward`` has the rotation of
    the last link frame (frame 3 of the chosen convention) and the tool point as
    translation. Orientation is not controlled (a positioning arm).
    """

    name: ClassVar[str] = "analytic_3r"

    class Params(BaseModel):
        """Parameters of ``analytic_3r``.

        Give either ``preset`` or the DH lists (``a``, ``alpha``, ``d``, and optionally
        ``convention``, ``theta_offset``, ``tool``), not both. With neither, the arm is the
        ``wenger_orthogonal`` preset (the robot of the paper's reconstruction).
        """

        model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

        preset: Literal["wenger_orthogonal"] | None = Field(
            None,
            description="Named arm whose DH values are filled in: 'wenger_orthogonal' is "
            "Wenger's orthogonal cuspidal 3R arm (d2=1, d3=2, d4=1.5, r2=1, r3=0 m; span "
            "d2+d3+d4 = 4.5 m, reach 4.662 m from the shoulder). Incompatible with the DH "
            "lists.",
        )
        convention: Literal["standard", "modified"] | None = Field(
            None,
            description="DH convention of the lists. 'standard': T_i = Rz(theta_i) Tz(d_i) "
            "Tx(a_i) Rx(alpha_i). 'modified' (Khalil-Kleinfinger/Craig): T_{i-1,i} = "
            "Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i). Default 'standard'.",
        )
        a: Vec3 | None = Field(
            None,
            description="Common-normal lengths, metres: [a1, a2, a3] (standard) or "
            "[a0, a1, a2] (modified).",
        )
        alpha: Vec3 | None = Field(
            None,
            description="Twists, radians: [alpha1, alpha2, alpha3] (standard) or "
            "[alpha0, alpha1, alpha2] (modified).",
        )
        d: Vec3 | None = Field(
            None, description="Offsets [d1, d2, d3] along the joint axes, metres."
        )
        theta_offset: Vec3 | None = Field(
            None,
            description="theta_i = q_i + theta_offset_i, radians. Default zeros.",
        )
        tool: Vec3 | None = Field(
            None,
            description="Tool point in the last joint frame (frame 3 of the convention), "
            "metres; e.g. [d4, 0, 0] for a modified-DH arm whose end point lies d4 along x3. "
            "Default zeros.",
        )
        joint_lower: Vec3 = Field(
            (-math.pi, -math.pi, -math.pi),
            description="Lower joint limits [q1, q2, q3], radians. A joint whose range "
            "joint_upper - joint_lower is at least 2 pi (as the default [-pi, pi]) is "
            "continuous: it turns without stops, its angles are compared modulo 2 pi, a "
            "planned joint path may unwind beyond the limits, and the URDF export writes "
            "it as type 'continuous'. A narrower range is a hard limit that every IK "
            "solution and every planned joint angle respects.",
        )
        joint_upper: Vec3 = Field(
            (math.pi, math.pi, math.pi),
            description="Upper joint limits [q1, q2, q3], radians; a range of 2 pi or more "
            "makes the joint continuous (see joint_lower).",
        )
        link_radius_m: float = Field(
            0.05, gt=0.0, description="Radius of the capsule around every link segment, metres."
        )
        pedestal_m: float = Field(
            0.0,
            ge=0.0,
            description="Length of a vertical column below the arm base origin, along -z of "
            "frame A, fixed to the base, metres (0: none).",
        )
        mount: Mount = Field(
            default_factory=Mount,
            description="Placement of the arm base frame A on the mobile base (metres, radians).",
        )

        @model_validator(mode="after")
        def _check(self) -> Self:
            given = [f for f in _DH_FIELDS if getattr(self, f) is not None]
            if self.preset is not None and given:
                raise ValueError(
                    f"preset '{self.preset}' fills the DH values, so {', '.join(given)} cannot "
                    f"be given too; remove them, or remove preset to describe your own arm"
                )
            missing = [f for f in ("a", "alpha", "d") if getattr(self, f) is None]
            if given and missing:
                raise ValueError(
                    f"the DH description needs a, alpha and d; {', '.join(missing)} missing"
                )
            low = [i + 1 for i in range(3) if self.joint_lower[i] > self.joint_upper[i]]
            if low:
                raise ValueError(
                    f"joint_lower exceeds joint_upper for joint(s) {low}; swap the limits"
                )
            return self

        def dh(self) -> DHTable:
            """The DH description, with the preset (or the default arm) filled in."""
            if self.a is None or self.alpha is None or self.d is None:
                return WENGER_ORTHOGONAL
            zero = (0.0, 0.0, 0.0)
            return DHTable(
                convention=self.convention or "standard",
                a=self.a,
                alpha=self.alpha,
                d=self.d,
                theta_offset=self.theta_offset or zero,
                tool=self.tool or zero,
            )

    # ------------------------------------------------------------------- set-up

    def setup(self) -> None:
        """Bring the arm to the internal form, check it is not degenerate, precompute.

        Raises
        ------
        baseloc_core.errors.ConfigError
            When the structure cannot position a point in 3-D with finitely many solutions
            (two coincident joint axes, tool point on axis 3, ...), saying why.
        """
        if self._is_setup:
            return
        p = self._p
        dh = p.dh()
        a, al, d = dh.a, dh.alpha, dh.d
        if dh.convention == "modified":
            base = _rx(al[0]) @ _trans(a[0], 0.0, 0.0)
            self._a1, self._al1, self._a2, self._al2 = a[1], al[1], a[2], al[2]
            a3, al3 = 0.0, 0.0
        else:
            base = np.eye(4)
            self._a1, self._al1, self._a2, self._al2 = a[0], al[0], a[1], al[1]
            a3, al3 = a[2], al[2]
        self._d = np.array(d, dtype=float)
        self._offset = np.array(dh.theta_offset, dtype=float)
        # tool point in modified frame 3: Tx(a3) Rx(alpha3) tool (standard), tool (modified)
        self._tool3 = tool3 = (_trans(a3, 0.0, 0.0) @ _rx(al3) @ np.array([*dh.tool, 1.0]))[:3]
        self._base = base
        self._lower = np.array(p.joint_lower, dtype=float)
        self._upper = np.array(p.joint_upper, dtype=float)
        self._continuous = continuous_joints(self._lower, self._upper)

        # Constant transforms between joint frames (see module docstring):
        # J1 = B Rz(q1);  J_i = J_{i-1} O_i Rz(q_i);  tool = J3 O_tool, with
        # O_i = Rz(off_{i-1}) Tz(d_{i-1}) Rx(alpha_{i-1}) Tx(a_{i-1}).
        off = self._offset
        self._o2 = _rz(off[0]) @ _trans(0, 0, d[0]) @ _rx(self._al1) @ _trans(self._a1, 0, 0)
        self._o3 = _rz(off[1]) @ _trans(0, 0, d[1]) @ _rx(self._al2) @ _trans(self._a2, 0, 0)
        o_tool = _rz(off[2]) @ _trans(0, 0, d[2]) @ _rx(al3)
        o_tool[:3, 3] = (_rz(off[2]) @ _trans(0, 0, d[2]) @ np.array([*tool3, 1.0]))[:3]
        self._o_tool = o_tool

        self._segments = self._build_segments(a3)
        span = float(
            sum(np.linalg.norm(s.p1 - s.p0) for s in self._segments if s.name != "pedestal")
        )
        self._scale = max(span, _ZERO_LENGTH_M)
        self._a1_zero = abs(self._a1) <= _ZERO_REL * self._scale
        self._s1_zero = abs(math.sin(self._al1)) <= _ZERO_REL
        self._check_structure()
        self._model = self._elimination_model(self._a1, self._al1)
        self._reach = self._reach_bound()
        self._is_setup = True

    def _reach_bound(self, tol_m: float = 0.01) -> float:
        """A rigorous upper bound of the tool's distance from the origin of A, metres.

        q1 turns about an axis through the origin of B, so ``f = |tool - B_t|`` depends on
        (q2, q3) only. Turning joint i by d moves the tool by at most ``L_i * d``, where
        ``L_i`` is the length of the chain after joint i; so on a square of (q2, q3) of
        width h, ``f(centre) + (L_2 + L_3) * h / 2`` bounds f. Branch and bound keeps the
        squares whose bound reaches the best value seen and halves them until the margin
        is below ``tol_m`` (or too many squares tie, as on a ridge of maxima): the result
        is a bound, within ``tol_m`` of the true maximum when the refinement completes.
        """
        lever = sum(
            float(np.linalg.norm(s.p1 - s.p0)) for s in self._segments if s.frame >= 2
        ) + sum(float(np.linalg.norm(s.p1 - s.p0)) for s in self._segments if s.frame >= 3)
        n = 48
        h = 2.0 * math.pi / n
        g = -math.pi + h * (np.arange(n) + 0.5)
        centres = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
        quarter = np.array([[-1.0, -1.0], [-1.0, 1.0], [1.0, -1.0], [1.0, 1.0]])
        while True:
            q = np.column_stack([np.zeros(len(centres)), centres])
            tool = self._tool_stack(self._frame_stack(q)[3])[:, 3]
            f = np.linalg.norm(tool - self._base[:3, 3, None], axis=0)
            upper = f + lever * h / 2.0
            keep = upper >= f.max()
            if lever * h / 2.0 < tol_m or keep.sum() > 4096:  # a ridge: stop, still a bound
                return float(np.linalg.norm(self._base[:3, 3]) + upper[keep].max())
            h /= 2.0
            centres = (centres[keep][:, None, :] + quarter[None] * (h / 2.0)).reshape(-1, 2)

    @property
    def _p(self) -> Analytic3R.Params:
        params = self.params
        assert isinstance(params, Analytic3R.Params)
        return params

    def _ready(self) -> None:
        if not self._is_setup:
            self.setup()

    def _check_structure(self) -> None:
        scale = self._scale
        if self._a1_zero and self._s1_zero:
            raise ConfigError(
                "analytic_3r: the axes of joints 1 and 2 coincide (a1 = 0 and sin(alpha1) = 0), "
                "so both joints turn about the same line and the arm cannot reach a volume; "
                "give the first link a non-zero length a1 or a non-zero twist alpha1."
            )
        # The elimination equation E(theta3; r, z) must depend on theta3 for some target,
        # else every theta3 (or none) fits: computed on the arm scaled to unit size.
        unit = self._elimination_model(self._a1 / scale, self._al1, 1.0 / scale)
        if max(float(np.abs(v[1:]).max()) for v in unit[2:]) <= _ZERO_REL:
            raise ConfigError(
                "analytic_3r: joint 3 cannot be found from the tool position (the tool point "
                "lies on axis 3, axes 2 and 3 coincide, all three axes are parallel, or all "
                "three meet in one point), so a target has no or infinitely many solutions; "
                "change the DH parameters or the tool point."
            )

    def _elimination_model(
        self, a1: float, alpha1: float, scale: float = 1.0
    ) -> tuple[float, float, FloatArray, FloatArray, FloatArray]:
        """Coefficients of the equation in theta3 left after eliminating theta1, theta2.

        Craig section 4.6 (Pieper's method), in the internal modified-DH form: the
        tool point seen from frame 2 is ``f(theta3) = Rx(alpha2) Tx(a2) Rz(theta3) Tz(d3)
        tool3``; with ``k1 = f1, k2 = -f2``, ``k3 = |f|^2 + a1^2 + d2^2 + 2 d2 f3`` and
        ``k4 = cos(alpha1) (f3 + d2)``, a target at squared distance ``r`` from the foot of
        axis 1 and height ``z`` along it satisfies::

            r = 2 a1 (k1 c2 + k2 s2) + k3,     z = sin(alpha1) (k1 s2 - k2 c2) + k4.

        Squaring and adding eliminates theta2::

            E = sin^2(alpha1) (r - k3)^2 + 4 a1^2 (z - k4)^2
                - 4 a1^2 sin^2(alpha1) (k1^2 + k2^2) = 0.

        When a1 = 0 (resp. sin(alpha1) = 0) the first (second) relation alone fixes theta3:
        ``E = r - k3`` (``E = z - k4``), of degree 1 in (cos, sin) theta3.

        Returns ``(E_rr, E_zz, E_r, E_z, E_0)`` with ``E = (E_rr r^2 + E_zz z^2) [1, 0..] +
        E_r r + E_z z + E_0``, each a 5-vector of a trigonometric polynomial in theta3.
        """
        d2, d3 = self._d[1] * scale, self._d[2] * scale
        a2 = self._a2 * scale
        tx, ty, tz = (float(v) * scale for v in self._tool3)
        w = tz + d3
        c1, s1 = math.cos(alpha1), math.sin(alpha1)
        c2, s2 = math.cos(self._al2), math.sin(self._al2)
        # f = (a2 + c3 tx - s3 ty, c(alpha2) u - s(alpha2) w, s(alpha2) u + c(alpha2) w) with
        # u = s3 tx + c3 ty, w = tz + d3; k1^2 + k2^2 = |f|^2 - f3^2, |f|^2 affine in c3, s3
        f3 = np.array([c2 * w, s2 * ty, s2 * tx])
        ff = np.array([a2 * a2 + tx * tx + ty * ty + w * w, 2 * a2 * tx, -2 * a2 * ty])
        k3 = ff + np.array([a1 * a1 + d2 * d2, 0.0, 0.0]) + 2.0 * d2 * f3
        k4 = c1 * (f3 + np.array([d2, 0.0, 0.0]))
        unit = np.array([1.0, 0, 0, 0, 0])
        zero = np.zeros(5)
        if self._a1_zero:
            return 0.0, 0.0, unit, zero, -_pad5(k3)
        if self._s1_zero:
            return 0.0, 0.0, zero, unit, -_pad5(k4)
        sq, aa = s1 * s1, 4.0 * a1 * a1
        e0 = (
            sq * _trig_product(k3, k3)
            + aa * _trig_product(k4, k4)
            - aa * sq * (_pad5(ff) - _trig_product(f3, f3))
        )
        return sq, aa, -2.0 * sq * _pad5(k3), -2.0 * aa * _pad5(k4), e0

    def _build_segments(self, a3: float) -> list[_Segment]:
        """Straight link segments in chain order, each in the frame of its link."""
        d = self._d
        off = self._offset
        o = np.zeros(3)
        ez = np.array([0.0, 0.0, 1.0])

        def normal(i: int, length: float) -> FloatArray:
            # a common normal of length ``length`` leaving axis i at height d_i (joint frame i)
            return np.array([length * math.cos(off[i]), length * math.sin(off[i]), d[i]])

        base_o1 = (self._base @ np.array([0.0, 0.0, d[0], 1.0]))[:3]
        tip3 = d[2] * ez + (_rz(off[2])[:3, :3] @ self._tool3)
        chain = [
            _Segment("pedestal", 0, o, -self._p.pedestal_m * ez),
            _Segment("link0_a0", 0, o, self._base[:3, 3].copy()),
            _Segment("link0_d1", 0, self._base[:3, 3].copy(), base_o1),
            _Segment("link1_a1", 1, d[0] * ez, normal(0, self._a1)),
            _Segment("link2_d2", 2, o, d[1] * ez),
            _Segment("link2_a2", 2, d[1] * ez, normal(1, self._a2)),
            _Segment("link3_d3", 3, o, d[2] * ez),
            _Segment("link3_a3", 3, d[2] * ez, normal(2, a3)),
            _Segment("link3_tool", 3, normal(2, a3), tip3),
        ]
        return [s for s in chain if np.linalg.norm(s.p1 - s.p0) > _ZERO_LENGTH_M]

    # ------------------------------------------------------------- properties

    def tags(self) -> KinematicTags:
        """Position-only, exact closed-form IK, singularity sign and URDF export."""
        return KinematicTags(
            supports_orientation=False,
            exact_ik=True,
            accepts_seeds=False,
            singularity_sign=True,
            exports_urdf=True,
        )

    @property
    def dof(self) -> int:
        """Three joints."""
        return 3

    @property
    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        """``(lower, upper)`` joint limits, each ``(3,)``, radians; a joint whose range spans
        2 pi or more is continuous (``baseloc_core.types.continuous_joints``)."""
        p = self._p
        return np.array(p.joint_lower, dtype=float), np.array(p.joint_upper, dtype=float)

    @property
    def max_solutions(self) -> int:
        """At most four IK solutions (the roots of a quartic)."""
        return 4

    @property
    def reach_m(self) -> float:
        """Upper bound of the tool point's distance from the origin of A, metres (see
        ``_reach_bound``)."""
        self._ready()
        return self._reach

    @property
    def extent_m(self) -> float:
        """The link segments form a chain from the origin of A (the pedestal a branch down
        from it), so no point of a capsule is farther than the chain's total length (or
        the pedestal's) plus the link radius, metres."""
        self._ready()
        chain = sum(
            float(np.linalg.norm(s.p1 - s.p0)) for s in self._segments if s.name != "pedestal"
        )
        return max(chain, self._p.pedestal_m) + self._p.link_radius_m

    @property
    def mount(self) -> FloatArray:
        """``(4, 4)`` M <- A placement from ``params.mount``."""
        return self._p.mount.transform()

    # ------------------------------------------------------------------ forward

    def _frame_stack(self, q: FloatArray) -> FloatArray:
        """``(4, 4, 4, m)``: A and joint frames 1-3 for ``q`` ``(m, 3)``, indexed [frame,
        row, column, configuration].

        The configurations come last, so that every operation runs over long contiguous
        rows: ``J_i = J_{i-1} O_i Rz(q_i)`` is one (4, 4) x (4, m) product per matrix row
        for the constant ``O_i`` and a mix of two columns for the turn.
        """
        c, s = _cos_sin(np.ascontiguousarray(q.T))
        frames = np.empty((4, 4, 4, q.shape[0]))
        frames[0] = np.eye(4)[:, :, None]
        frames[1:, 3] = np.array([0.0, 0.0, 0.0, 1.0])[:, None]
        frames[1, :3] = self._base[:3, :, None]
        _turn(frames[1], c[0], s[0])
        for i, constant in ((2, self._o2), (3, self._o3)):
            np.matmul(constant.T, frames[i - 1, :3], out=frames[i, :3])
            _turn(frames[i], c[i - 1], s[i - 1])
        return frames

    def _tool_stack(self, joint3: FloatArray) -> FloatArray:
        """Rows 0-2 ``(3, 4, m)`` of the tool poses ``J3 O_tool``, for joint frames 3
        ``(4, 4, m)`` as in ``_frame_stack``."""
        return np.asarray(np.matmul(self._o_tool.T, joint3[:3]))

    @staticmethod
    def _as_q(q: FloatArray) -> FloatArray:
        return np.asarray(q, dtype=np.float64).reshape(-1, 3)

    def forward(self, q: FloatArray) -> FloatArray:
        """Tool poses ``(m, 4, 4)`` in frame A for joint vectors ``q`` ``(m, 3)``, radians.

        The rotation is the one of the last link frame (frame 3 of the chosen DH
        convention); the translation is the tool point, metres.
        """
        self._ready()
        frames = self._frame_stack(self._as_q(q))
        out = np.empty((frames.shape[-1], 4, 4))
        out.transpose(1, 2, 0)[:3] = self._tool_stack(frames[3])
        out[:, 3] = (0.0, 0.0, 0.0, 1.0)
        return out

    def link_frames(self, q: FloatArray) -> FloatArray:
        """``(m, 4, 4, 4)`` frames in A carrying the link shapes: A and joint frames 1-3.

        The array is a view with the configurations last in memory (not C-contiguous):
        consumers that read one matrix entry across all configurations, as collision
        checking does, then read contiguous rows; a copy would cost more than the rest.
        """
        self._ready()
        return self._frame_stack(self._as_q(q)).transpose(3, 0, 1, 2)

    def _tool_in_frame2(self, c3: FloatArray, s3: FloatArray) -> _Vectors:
        """The tool point ``f = Rx(alpha2) Tx(a2) Rz(theta3) Tz(d3) tool3`` in Craig's frame
        {2}, metres, for the cosines and sines of theta3 (any shape)."""
        tx, ty, tz = self._tool3
        w = tz + self._d[2]
        u = s3 * tx + c3 * ty
        ca, sa = math.cos(self._al2), math.sin(self._al2)
        return self._a2 + c3 * tx - s3 * ty, ca * u - sa * w, sa * u + ca * w

    def _frame2_to_1(self, c2: FloatArray, s2: FloatArray, v: _Vectors) -> _Vectors:
        """``Rx(alpha1) Rz(theta2) v``: a vector of Craig's frame {2} seen in frame {1}."""
        ca, sa = math.cos(self._al1), math.sin(self._al1)
        across = s2 * v[0] + c2 * v[1]
        return c2 * v[0] - s2 * v[1], ca * across - sa * v[2], sa * across + ca * v[2]

    def _tool_in_frame1(self, c2: FloatArray, s2: FloatArray, f: _Vectors) -> _Vectors:
        """The tool point ``Rx(alpha1) Tx(a1) Rz(theta2) Tz(d2) f`` in Craig's frame {1},
        metres; the tool point in A is then ``B Rz(theta1) Tz(d1)`` of it."""
        g1, g2, g3 = self._frame2_to_1(c2, s2, (f[0], f[1], f[2] + self._d[1]))
        return g1 + self._a1, g2, g3

    def _jacobian_in_frame2(self, c2: FloatArray, s2: FloatArray, f: _Vectors) -> _Columns:
        """Columns ``z_i x (p - o_i)`` of the position Jacobian, in Craig's frame {2}.

        There axis 2 is the z axis, axis 3 passes through ``(a2, 0, 0)`` along ``(0,
        -sin alpha2, cos alpha2)``, axis 1 through ``(-a1 c2, a1 s2, -d2)`` along ``(sin
        alpha1 s2, sin alpha1 c2, cos alpha1)``, and the tool point p is ``f``.
        """
        sa1, ca1 = math.sin(self._al1), math.cos(self._al1)
        sa2, ca2 = math.sin(self._al2), math.cos(self._al2)
        a1, d2 = self._a1, self._d[1]
        f1, f2, f3 = f
        axis1 = (sa1 * s2, sa1 * c2, np.full_like(f1, ca1))
        col1 = _cross(axis1, (f1 + a1 * c2, f2 - a1 * s2, f3 + d2))
        col2 = (-f2, f1, np.zeros_like(f1))
        col3 = (-sa2 * f3 - ca2 * f2, ca2 * (f1 - self._a2), sa2 * (f1 - self._a2))
        return col1, col2, col3

    def _local_tool_and_jacobian(self, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Tool points ``(3, k)`` and position Jacobians ``(k, 3, 3)`` (d point / d q) for
        the DH angles ``theta`` ``(3, k)``, in the frame of ``_target_coordinates``
        (frame B raised by d1 along axis 1), metres."""
        c, s = _cos_sin(theta)
        f = self._tool_in_frame2(c[2], s[2])
        point = _rotate_z(c[0], s[0], self._tool_in_frame1(c[1], s[1], f))
        columns = [
            _rotate_z(c[0], s[0], self._frame2_to_1(c[1], s[1], col))
            for col in self._jacobian_in_frame2(c[1], s[1], f)
        ]
        return np.array(point), np.array(columns).transpose(2, 1, 0)

    def jacobian_det(self, q: FloatArray) -> FloatArray:
        """Determinant ``(m,)`` of the 3x3 position Jacobian d(tool point)/dq, m^3/rad^3.

        It vanishes at the singularities; for the Wenger arm it equals
        ``d4 (d3 + c3 d4) (d2 s3 + c2 (d3 s3 - r2 c3))``. Computed in closed form as the
        triple product of the columns ``z_i x (p - o_i)`` in Craig's frame {2} (rotations
        keep the determinant; it does not depend on q1).
        """
        self._ready()
        q = self._as_q(q)
        c, s = _cos_sin(q[:, 1:].T + self._offset[1:, None])
        col1, col2, col3 = self._jacobian_in_frame2(c[0], s[0], self._tool_in_frame2(c[1], s[1]))
        normal = _cross(col2, col3)
        return np.asarray(col1[0] * normal[0] + col1[1] * normal[1] + col1[2] * normal[2])

    def singularity_sign(self, q: FloatArray) -> np.ndarray:
        """Sign (-1, 0, +1) of ``jacobian_det``, ``(m,)`` int8; 0 when ``|det|`` is below
        1e-12 of the cube of the arm's size. Not a posture label: the Wenger arm is cuspidal."""
        det = self.jacobian_det(q)
        sign = np.sign(det).astype(np.int8)
        sign[np.abs(det) <= 1e-12 * self._scale**3] = 0
        return sign

    # ----------------------------------------------------------------------- IK

    def _target_coordinates(self, points: FloatArray) -> tuple[FloatArray, ...]:
        """Target seen from the foot of axis 1: x, y, height z along axis 1 above d1, and
        the squared distance r (Craig's r = x^2 + y^2 + z^2), each ``(n,)``."""
        x, y, z = ((points - self._base[:3, 3]) @ self._base[:3, :3]).T.copy()
        z -= self._d[0]
        return x, y, z, x * x + y * y + z * z

    def _trig_coefficients(self, r: FloatArray, z: FloatArray) -> FloatArray:
        """``(5, n)`` coefficients of E(theta3) for targets at ``r``, ``z`` (see below)."""
        e_rr, e_zz, e_r, e_z, e_0 = self._model
        coef = e_r[:, None] * r + e_z[:, None] * z + e_0[:, None]
        coef[0] += e_rr * r * r + e_zz * z * z
        return np.asarray(coef)

    def quartic_coefficients(self, points: FloatArray) -> FloatArray:
        """Coefficients ``(n, 5)``, highest degree first, of the polynomial in
        ``t = tan(theta3 / 2)`` whose real roots give the IK solutions of each target.

        ``theta3 = q3 + theta_offset3`` is the DH angle of joint 3. Substituting
        ``cos = (1 - t^2)/(1 + t^2)``, ``sin = 2 t/(1 + t^2)`` in E (see
        ``_elimination_model``) and multiplying by ``(1 + t^2)^2``. For an arm with a1 = 0 or
        sin(alpha1) = 0 the equation is quadratic and the first two coefficients are 0.
        ``points`` are ``(n, 3)`` targets in frame A, metres.
        """
        self._ready()
        _, _, z, r = self._target_coordinates(np.asarray(points, dtype=float).reshape(-1, 3))
        a0, a1, b1, a2, b2 = self._trig_coefficients(r, z)
        if self._a1_zero or self._s1_zero:
            zero = np.zeros_like(a0)
            return np.stack([zero, zero, a0 - a1, 2 * b1, a0 + a1], axis=1)
        return np.stack(
            [a0 - a1 + a2, 2 * b1 - 4 * b2, 2 * a0 - 6 * a2, 2 * b1 + 4 * b2, a0 + a1 + a2],
            axis=1,
        )

    @staticmethod
    def _roots_degree2(coef: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Real roots theta ``(4, n)`` (NaN-padded) of a degree-2 trigonometric polynomial
        with coefficients ``coef`` ``(5, n)``, and their cosines and sines.

        With ``theta = delta + phi`` and ``t = tan(phi / 2)`` the leading coefficient of the
        quartic in t is ``E(delta + pi)``; ``delta`` is chosen per target so that it is the
        largest of eight samples of ``|E|``, which keeps roots away from t = infinity
        (theta3 = pi is then an ordinary root) and the quartic well scaled; its real roots
        come from ``_real_quartic_roots``.
        """
        best = np.argmax(np.abs(_SAMPLE_BASIS @ coef), axis=0)
        cd, sd, c2d, s2d = _SHIFT_TRIG[:, best]
        a0, a1, b1, a2, b2 = coef
        a1, b1 = a1 * cd + b1 * sd, b1 * cd - a1 * sd
        a2, b2 = a2 * c2d + b2 * s2d, b2 * c2d - a2 * s2d
        with np.errstate(divide="ignore", invalid="ignore"):
            monic = np.stack([2 * b1 - 4 * b2, 2 * a0 - 6 * a2, 2 * b1 + 4 * b2, a0 + a1 + a2])
            monic /= a0 - a1 + a2
        # not finite for NaN targets, or where E vanishes at all eight samples (E = 0)
        finite = np.isfinite(monic).all(axis=0)
        monic[:, ~finite] = 0.0
        t = _real_quartic_roots(monic)
        t[:, ~finite] = np.nan
        # theta = delta + phi, phi = 2 atan(t)
        c_phi, s_phi = _cos_sin_of_half_tangent(t)
        theta = _SAMPLES[best] - np.pi + 2.0 * np.arctan(t)
        return theta, c_phi * cd - s_phi * sd, s_phi * cd + c_phi * sd

    @staticmethod
    def _roots_degree1(coef: FloatArray) -> FloatArray:
        """Real roots theta ``(2, n)`` of ``c0 + c_cos cos(theta) + c_sin sin(theta) = 0``
        (coefficients ``(3+, n)``): ``theta = phi +- acos(-c0 / R)`` with ``R cos(theta -
        phi)`` the first harmonic."""
        radius = np.hypot(coef[1], coef[2])
        phi = np.arctan2(coef[2], coef[1])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = -coef[0] / radius
        ok = np.abs(ratio) <= 1.0 + _ZERO_REL
        half = np.where(ok, np.arccos(np.clip(ratio, -1.0, 1.0)), np.nan)
        return np.stack([phi + half, phi - half])

    def _candidates(
        self, x: FloatArray, y: FloatArray, z: FloatArray, r: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """DH angles ``(3, 4, n)`` of every root of E, back-substituted (NaN if none), and
        the distance ``(4, n)`` of their tool point from the target, metres (NaN if none)."""
        coef = self._trig_coefficients(r, z)
        reduced = self._a1_zero or self._s1_zero
        if reduced:  # two theta3 roots, each with two theta2 branches
            th3 = self._roots_degree1(coef)[[0, 0, 1, 1]]
            c3, s3 = _cos_sin(th3)
        else:
            th3, c3, s3 = self._roots_degree2(coef)
        f1, f2, f3 = self._tool_in_frame2(c3, s3)
        d2, a1 = self._d[1], self._a1
        s1 = math.sin(self._al1)
        k3 = f1 * f1 + f2 * f2 + f3 * f3 + (a1 * a1 + d2 * d2) + 2 * d2 * f3
        k4 = math.cos(self._al1) * (f3 + d2)
        # theta2 from  k1 c2 + k2 s2 = (r - k3) / (2 a1),  k1 s2 - k2 c2 = (z - k4) / s(alpha1)
        if reduced:
            # one relation: R cos(theta2 - phi) = X, or R sin(theta2 - phi) = Y; two branches
            phi = np.arctan2(-f2, f1)
            radius = np.hypot(f1, f2)
            with np.errstate(divide="ignore", invalid="ignore"):
                relation = (z - k4) / s1 if self._a1_zero else (r - k3) / (2 * a1)
                ratio = relation / radius
            # on axis 2 (radius 0) theta2 is free: keep one candidate, at phi
            on_axis2 = radius <= _ZERO_REL * self._scale
            ratio = np.where(on_axis2, 0.0, ratio)
            ok = np.abs(ratio) <= 1.0 + _ZERO_REL
            ratio = np.clip(ratio, -1.0, 1.0)
            second = (np.arange(4) % 2 == 1)[:, None]
            if self._a1_zero:
                branch = np.arcsin(ratio)
                turn = np.where(second, np.pi - branch, branch)
            else:
                branch = np.arccos(ratio)
                turn = np.where(second, -branch, branch)
            th2 = np.where(ok & ~(on_axis2 & second), phi + turn, np.nan)
            c2, s2 = _cos_sin(th2)
        else:
            big_x, big_y = (r - k3) / (2 * a1), (z - k4) / s1
            # cos and sin of theta2 = atan2(num, den) without trigonometry
            num, den = f1 * big_y - f2 * big_x, f1 * big_x + f2 * big_y
            th2 = np.arctan2(num, den)
            norm = np.sqrt(num * num + den * den)
            with np.errstate(divide="ignore", invalid="ignore"):
                c2 = np.where(norm == 0.0, 1.0, den / norm)
                s2 = np.where(norm == 0.0, 0.0, num / norm)
        g1, g2, g3 = self._tool_in_frame1(c2, s2, (f1, f2, f3))
        # (x + i y) = exp(i theta1) (g1 + i g2). On axis 1 (x = y = g1 = g2 = 0) theta1 is
        # free: pick 0, so that both copies of the double root give one solution.
        rho = np.sqrt(x * x + y * y)
        on_axis = rho <= _ZERO_LENGTH_M * self._scale
        th1 = np.where(on_axis, 0.0, np.arctan2(y, x) - np.arctan2(g2, g1))
        # the tool point Rz(theta1) g lies at the target's azimuth, |g_xy| from axis 1
        radial = np.sqrt(g1 * g1 + g2 * g2) - rho
        if on_axis.any():  # there theta1 = 0 instead
            radial = np.where(on_axis, np.sqrt((g1 - x) ** 2 + (g2 - y) ** 2), radial)
        residual = np.sqrt(radial * radial + (g3 - z) ** 2)
        return np.stack([th1, th2, th3]), residual

    def _refine(
        self,
        theta: FloatArray,
        residual: FloatArray,
        goal: FloatArray,
        tol: float,
    ) -> None:
        """Newton steps ``theta -= J^+ (p(theta) - goal)`` on the candidates ``(3, 4, n)``
        whose ``residual`` ``(4, n)`` exceeds ``tol`` (near folds, or roots taken as real
        from a complex pair), each kept only where it lowers the residual; both arrays are
        updated in place. ``goal`` ``(3, n)`` are the targets as in ``_target_coordinates``.
        """
        slot, target = np.nonzero(residual > tol)
        if not len(slot):
            return
        th, goal = theta[:, slot, target], goal[:, target]
        point, jac = self._local_tool_and_jacobian(th)
        err = np.linalg.norm(point - goal, axis=0)
        for _ in range(_NEWTON_STEPS):
            trial = th - np.einsum("kij,jk->ik", np.linalg.pinv(jac), point - goal)
            point_t, jac_t = self._local_tool_and_jacobian(trial)
            err_t = np.linalg.norm(point_t - goal, axis=0)
            better = err_t < err
            th[:, better], point[:, better] = trial[:, better], point_t[:, better]
            jac[better], err[better] = jac_t[better], err_t[better]
        theta[:, slot, target] = th
        residual[slot, target] = err

    def _within_limits(self, q: FloatArray) -> tuple[FloatArray, BoolArray]:
        """The representative of each angle of ``q`` ``(3, ...)`` modulo 2 pi nearest the
        middle of its limits, and whether all three lie within the limits."""
        shape = (3,) + (1,) * (q.ndim - 1)
        lower, upper = self._lower.reshape(shape), self._upper.reshape(shape)
        rep = q + 2 * np.pi * np.round(((lower + upper) / 2 - q) / (2 * np.pi))
        ok = ((rep >= lower - _LIMIT_TOL_RAD) & (rep <= upper + _LIMIT_TOL_RAD)).all(axis=0)
        return np.clip(rep, lower, upper), ok

    def solve_ik(
        self, targets: IKTargets | FloatArray, seeds: FloatArray | None = None
    ) -> IKSolutions:
        """Every IK solution of every target, in closed form (seeds are ignored).

        Parameters
        ----------
        targets:
            ``(n, 3)`` tool points in frame A, metres, as ``IKTargets`` or a plain array
            (rotations are ignored).
        seeds:
            Ignored (``accepts_seeds`` is False).

        Returns
        -------
        IKSolutions
            ``q`` ``(n, 4, 3)`` radians and ``valid`` ``(n, 4)``; valid solutions come first,
            reproduce the target to ``max(1e-9 m, 1e-13 reach)``, lie within the joint limits
            and are distinct modulo 2 pi (closer than 1e-7 rad counts as one); the other
            slots are NaN. Near a fold (double root), roots whose imaginary part is of the
            order of sqrt(machine epsilon) are taken as real; candidates that miss the
            target are polished by Newton steps on the forward kinematics and kept only if
            their residual then passes.
        """
        self._ready()
        points = np.asarray(IKTargets.of(targets).points, dtype=np.float64).reshape(-1, 3)
        x, y, z, r = self._target_coordinates(points)
        theta, residual = self._candidates(x, y, z, r)
        tol = max(1e-9, 1e-13 * self._reach)
        self._refine(theta, residual, np.stack([x, y, z]), tol)
        q, in_limits = self._within_limits(theta - self._offset[:, None, None])
        valid = (residual <= tol) & in_limits
        # representatives lie within pi of the middle of the limits: |difference| <= 2 pi
        gap = np.abs(q[:, _PAIRS[0]] - q[:, _PAIRS[1]])
        same = np.all(np.minimum(gap, 2 * np.pi - gap) < _DISTINCT_RAD, axis=0)
        for pair, (i, j) in enumerate(zip(*_PAIRS, strict=True)):
            valid[j] &= ~(valid[i] & same[pair])
        order = _VALID_FIRST[_SLOT_BITS @ valid]
        rows = np.arange(valid.shape[1])[:, None]
        q = np.where(valid, q, np.nan).transpose(2, 1, 0)[rows, order]
        return IKSolutions(q=q, valid=valid.T[rows, order])

    # ----------------------------------------------------------------- geometry

    def geometry(self) -> RobotGeometry:
        """One capsule of radius ``link_radius_m`` per non-zero link segment.

        Segments, in chain order: the pedestal (frame 0, along -z of A); a0 (modified DH)
        and d1 along axis 1 (frame 0: a segment on axis 1 does not move with joint 1); then
        per joint i the offset d_i along axis i and the common normal a_i towards the next
        axis (frame i); in frame 3 the tool segments (a3 along x3 for standard DH, then the
        straight bar to the tool point).

        ``base_shapes`` are the frame-0 shapes. ``self_collision_pairs`` are the pairs of
        capsules on links that are not neighbours (link indices differing by 2 or more)
        and that do not follow each other in the chain (consecutive capsules share an end
        point, which happens across a link without any segment).
        """
        self._ready()
        radius = self._p.link_radius_m
        shapes = tuple(
            LinkShape(
                name=s.name,
                frame=s.frame,
                kind=ShapeKind.CAPSULE,
                p0=(float(s.p0[0]), float(s.p0[1]), float(s.p0[2])),
                p1=(float(s.p1[0]), float(s.p1[1]), float(s.p1[2])),
                radius=radius,
            )
            for s in self._segments
        )
        pairs = tuple(
            (i, j)
            for j in range(len(shapes))
            for i in range(j - 1)
            if abs(shapes[i].frame - shapes[j].frame) >= 2
        )
        base = tuple(i for i, s in enumerate(shapes) if s.frame == 0)
        return RobotGeometry(shapes=shapes, self_collision_pairs=pairs, base_shapes=base)

    # --------------------------------------------------------------------- URDF

    def urdf(self) -> UrdfDescription:
        """The arm as URDF: links ``link0`` (A) .. ``link3`` (the joint frames of
        ``link_frames``), joints ``joint1``..``joint3`` whose angle is q (theta offsets
        folded into the fixed origins), a fixed ``tool`` frame at the tool point with the
        rotation of ``forward``, and aluminium-rod inertias. A joint whose limits span 2 pi
        or more is ``continuous`` (no position limits, as the planner treats it); the others
        are ``revolute`` with the limits of ``joint_lower`` / ``joint_upper``.

        Each capsule of ``geometry()`` is a ``<cylinder>`` collision marked as a capsule by
        the ``<collision_checking><capsule name=...>`` link extension, which Pinocchio's URDF
        parser (and HPP) read as an exact capsule; other parsers see the cylinder without
        its end caps. The collision elements follow the order of ``geometry().shapes``, so
        Pinocchio's geometry object i is shape i. The SRDF can only filter whole link pairs:
        it disables every pair of links with a capsule pair that ``geometry()`` does not
        check (neighbour links, and links whose capsules touch across a link without any
        segment); ``geometry().self_collision_pairs`` is the exact list.
        """
        self._ready()
        return UrdfDescription(
            urdf_xml=self._urdf_xml(),
            srdf_xml=self._srdf_xml(),
            package_dirs=(),
            joint_names=("joint1", "joint2", "joint3"),
            tool_frame="tool",
        )

    @staticmethod
    def _origin(transform: FloatArray, roll: float, yaw: float) -> str:
        x, y, z = (repr(float(v)) for v in transform[:3, 3])
        return f'<origin xyz="{x} {y} {z}" rpy="{roll!r} 0.0 {yaw!r}"/>'

    def _urdf_xml(self) -> str:
        dh = self._p.dh()
        off, radius = self._offset, self._p.link_radius_m
        al0 = dh.alpha[0] if dh.convention == "modified" else 0.0
        al3 = dh.alpha[2] if dh.convention == "standard" else 0.0
        # (transform, roll, yaw) of joint1..3 and the tool joint: Rz(yaw) Rx(roll) + xyz
        origins = [
            (self._base, al0, 0.0),
            (self._o2, self._al1, float(off[0])),
            (self._o3, self._al2, float(off[1])),
            (self._o_tool, al3, float(off[2])),
        ]
        lines = ['<?xml version="1.0"?>', f'<robot name="{self.name}">']
        for link in range(4):
            segments = [s for s in self._segments if s.frame == link]
            lines.append(f'  <link name="link{link}">')
            lines.extend(self._inertial_xml(segments, radius))
            for s in segments:
                axis = s.p1 - s.p0
                length = float(np.linalg.norm(axis))
                pitch, yaw = _axis_pitch_yaw(axis / length)
                mid = " ".join(repr(float(v)) for v in (s.p0 + s.p1) / 2)
                lines += [
                    f'    <collision name="{s.name}">',
                    f'      <origin xyz="{mid}" rpy="0.0 {pitch!r} {yaw!r}"/>',
                    f'      <geometry><cylinder radius="{radius!r}" length="{length!r}"/>'
                    "</geometry>",
                    "    </collision>",
                ]
            if segments:
                lines.append("    <collision_checking>")
                lines += [f'      <capsule name="{s.name}"/>' for s in segments]
                lines.append("    </collision_checking>")
            lines.append("  </link>")
        lines.append('  <link name="tool"/>')
        for i, (transform, roll, yaw) in enumerate(origins):
            child = f"link{i + 1}" if i < 3 else "tool"
            name = f"joint{i + 1}" if i < 3 else "tool_joint"
            kind = "fixed" if i == 3 else "continuous" if self._continuous[i] else "revolute"
            lines += [
                f'  <joint name="{name}" type="{kind}">',
                f'    <parent link="link{i}"/>',
                f'    <child link="{child}"/>',
                f"    {self._origin(transform, roll, yaw)}",
            ]
            if kind == "continuous":  # no position limits: the joint turns freely
                lines += ['    <axis xyz="0 0 1"/>', '    <limit effort="100.0" velocity="1.0"/>']
            elif kind == "revolute":
                lines += [
                    '    <axis xyz="0 0 1"/>',
                    f'    <limit lower="{float(self._lower[i])!r}" '
                    f'upper="{float(self._upper[i])!r}" effort="100.0" velocity="1.0"/>',
                ]
            lines.append("  </joint>")
        lines.append("</robot>")
        return "\n".join(lines) + "\n"

    @staticmethod
    def _inertial_xml(segments: list[_Segment], radius: float) -> list[str]:
        """Inertial block of a link whose segments are solid aluminium cylinders."""
        masses, centres, inertias = [], [], []
        for s in segments:
            axis = s.p1 - s.p0
            length = float(np.linalg.norm(axis))
            u = axis / length
            mass = _ALUMINIUM_KG_M3 * math.pi * radius * radius * length
            along, across = mass * radius**2 / 2, mass * (3 * radius**2 + length**2) / 12
            masses.append(mass)
            centres.append((s.p0 + s.p1) / 2)
            inertias.append(across * (np.eye(3) - np.outer(u, u)) + along * np.outer(u, u))
        if not masses:
            mass, com, inertia = 1e-3, np.zeros(3), 1e-6 * np.eye(3)
        else:
            mass = float(sum(masses))
            com = np.average(np.array(centres), axis=0, weights=masses)
            inertia = np.zeros((3, 3))
            for m, c, i_c in zip(masses, centres, inertias, strict=True):
                dc = c - com
                inertia += i_c + m * (float(dc @ dc) * np.eye(3) - np.outer(dc, dc))
        x, y, z = (repr(float(v)) for v in com)
        i = inertia.tolist()
        return [
            "    <inertial>",
            f'      <origin xyz="{x} {y} {z}" rpy="0 0 0"/>',
            f'      <mass value="{float(mass)!r}"/>',
            f'      <inertia ixx="{i[0][0]!r}" ixy="{i[0][1]!r}" ixz="{i[0][2]!r}" '
            f'iyy="{i[1][1]!r}" iyz="{i[1][2]!r}" izz="{i[2][2]!r}"/>',
            "    </inertial>",
        ]

    def _srdf_xml(self) -> str:
        geometry = self.geometry()
        shapes, checked = geometry.shapes, set(geometry.self_collision_pairs)
        unchecked = {
            (shapes[i].frame, shapes[j].frame)
            for j in range(len(shapes))
            for i in range(j)
            if shapes[i].frame != shapes[j].frame and (i, j) not in checked
        }
        lines = [f'<robot name="{self.name}">']
        for fi, fj in sorted(unchecked):
            reason = "Adjacent" if fj - fi == 1 else "Never"
            lines.append(
                f'  <disable_collisions link1="link{fi}" link2="link{fj}" reason="{reason}"/>'
            )
        lines.append("</robot>")
        return "\n".join(lines) + "\n"
