"""``analytic_3r``: any 3R positioning arm given by DH parameters, with closed-form IK.

The inverse kinematics follows Pieper's elimination (D. L. Pieper, "The kinematics of
manipulators under computer control", PhD thesis, Stanford, 1968; as presented in J. J.
Craig, "Introduction to Robotics", 3rd ed., section 4.6, "Pieper's solution when three axes
intersect"): the squared distance of the tool point from a fixed point of the first axis
and its height along that axis do not depend on theta1; eliminating theta2 between them
leaves one equation in theta3, a quartic in ``t = tan(theta3 / 2)``. Every real root gives
one (theta1, theta2, theta3); the IK is vectorised over targets (batched companion-matrix
eigenvalues, no Python loop per point). Craig writes the wrist centre of a 6R arm; here the
same point is the tool point of the 3R arm.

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
)

Vec3 = tuple[float, float, float]

_HALF_PI = 0.5 * math.pi
_DH_FIELDS = ("convention", "a", "alpha", "d", "theta_offset", "tool")
_ZERO_LENGTH_M = 1e-12  # segments shorter than this carry no shape
_ZERO_REL = 1e-9  # relative size below which a1, sin(alpha1) or a coefficient is zero
_IMAG_TOL = 1e-5  # |Im t| / (1 + |t|^2) accepted as a real root before polishing
_DISTINCT_RAD = 1e-7  # solutions closer than this (every joint, modulo 2 pi) are one
_LIMIT_TOL_RAD = 1e-12
_NEWTON_STEPS = 2
_ALUMINIUM_KG_M3 = 2700.0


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
    # (span d2 + d3 + d4 = 4.5 m); see tests/data/wenger_3r.json.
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


def _times_rz(frames: FloatArray, angle: FloatArray) -> FloatArray:
    """``frames @ Rz(angle)`` for batches ``(m, 4, 4)`` and ``(m,)``."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    out = np.array(frames)
    out[:, :, 0] = frames[:, :, 0] * c + frames[:, :, 1] * s
    out[:, :, 1] = frames[:, :, 1] * c - frames[:, :, 0] * s
    return out


def _times(frames: FloatArray, constant: FloatArray) -> FloatArray:
    """``frames @ constant`` for a batch ``(m, 4, 4)``, as one (4 m, 4) x (4, 4) product."""
    return np.asarray((frames.reshape(-1, 4) @ constant).reshape(frames.shape))


def _rotate_z(v: FloatArray, c: FloatArray, s: FloatArray) -> FloatArray:
    """``Rz v`` for vectors ``v`` ``(m, ..., 3)`` and the cosines, sines ``(m,)``."""
    c, s = c.reshape(-1, *[1] * (v.ndim - 2)), s.reshape(-1, *[1] * (v.ndim - 2))
    x, y = v[..., 0], v[..., 1]
    return np.stack([c * x - s * y, s * x + c * y, v[..., 2]], axis=-1)


def _z_cross(v: FloatArray) -> FloatArray:
    """``e_z x v`` for vectors ``v`` ``(..., 3)``."""
    return np.stack([-v[..., 1], v[..., 0], np.zeros_like(v[..., 0])], axis=-1)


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
            "Wenger's orthogonal cuspidal 3R arm (d2=1, d3=2, d4=1.5, r2=1, r3=0 m, span "
            "4.5 m). Incompatible with the DH lists.",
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
            (-math.pi, -math.pi, -math.pi), description="Lower joint limits, radians."
        )
        joint_upper: Vec3 = Field(
            (math.pi, math.pi, math.pi), description="Upper joint limits, radians."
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
            f = np.linalg.norm(self._joint_frames(q)[:, 4, :3, 3] - self._base[:3, 3], axis=1)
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
        """``(lower, upper)`` joint limits, each ``(3,)``, radians."""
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
    def mount(self) -> FloatArray:
        """``(4, 4)`` M <- A placement from ``params.mount``."""
        return self._p.mount.transform()

    # ------------------------------------------------------------------ forward

    def _joint_frames(self, q: FloatArray) -> FloatArray:
        """``(m, 5, 4, 4)``: A, joint frames 1-3 and the tool pose, for ``q`` ``(m, 3)``."""
        m = q.shape[0]
        j1 = _times_rz(np.broadcast_to(self._base, (m, 4, 4)), q[:, 0])
        j2 = _times_rz(_times(j1, self._o2), q[:, 1])
        j3 = _times_rz(_times(j2, self._o3), q[:, 2])
        a = np.broadcast_to(np.eye(4), (m, 4, 4))
        return np.stack([a, j1, j2, j3, _times(j3, self._o_tool)], axis=1)

    @staticmethod
    def _as_q(q: FloatArray) -> FloatArray:
        return np.asarray(q, dtype=np.float64).reshape(-1, 3)

    def forward(self, q: FloatArray) -> FloatArray:
        """Tool poses ``(m, 4, 4)`` in frame A for joint vectors ``q`` ``(m, 3)``, radians.

        The rotation is the one of the last link frame (frame 3 of the chosen DH
        convention); the translation is the tool point, metres.
        """
        self._ready()
        return np.ascontiguousarray(self._joint_frames(self._as_q(q))[:, 4])

    def link_frames(self, q: FloatArray) -> FloatArray:
        """``(m, 4, 4, 4)`` frames in A carrying the link shapes: A and joint frames 1-3."""
        self._ready()
        return np.ascontiguousarray(self._joint_frames(self._as_q(q))[:, :4])

    def _position_jacobian(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Tool points ``(m, 3)`` in A and position Jacobians ``(m, 3, 3)`` at ``q`` ``(m, 3)``.

        Column i is ``z_i x (p - o_i)``: in joint frame i it is ``e_z x v_i`` with ``v_i``
        the tool point seen from that frame; points and columns are carried outwards
        frame by frame with vector operations only (no 4x4 products).
        """
        c, s = np.cos(q).T, np.sin(q).T
        v3 = np.broadcast_to(self._o_tool[:3, 3], q.shape)
        cols = _z_cross(v3)[:, None, :]  # column 3, in joint frame 3
        # into joint frame 2: x_2 = R_O3 Rz(q3) x_3 + t_O3 (columns: no translation)
        v2 = _rotate_z(v3, c[2], s[2]) @ self._o3[:3, :3].T + self._o3[:3, 3]
        cols = _rotate_z(cols, c[2], s[2]) @ self._o3[:3, :3].T
        cols = np.concatenate([_z_cross(v2)[:, None, :], cols], axis=1)
        v1 = _rotate_z(v2, c[1], s[1]) @ self._o2[:3, :3].T + self._o2[:3, 3]
        cols = _rotate_z(cols, c[1], s[1]) @ self._o2[:3, :3].T
        cols = np.concatenate([_z_cross(v1)[:, None, :], cols], axis=1)
        point = _rotate_z(v1, c[0], s[0]) @ self._base[:3, :3].T + self._base[:3, 3]
        cols = _rotate_z(cols, c[0], s[0]) @ self._base[:3, :3].T
        return point, np.swapaxes(cols, 1, 2)

    def jacobian_det(self, q: FloatArray) -> FloatArray:
        """Determinant ``(m,)`` of the 3x3 position Jacobian d(tool point)/dq, m^3/rad^3.

        It vanishes at the singularities; for the Wenger arm it equals
        ``d4 (d3 + c3 d4) (d2 s3 + c2 (d3 s3 - r2 c3))``.
        """
        self._ready()
        return np.asarray(np.linalg.det(self._position_jacobian(self._as_q(q))[1]))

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
        local = (points - self._base[:3, 3]) @ self._base[:3, :3]
        x, y, z = local[:, 0], local[:, 1], local[:, 2] - self._d[0]
        return x, y, z, x * x + y * y + z * z

    def _trig_coefficients(self, r: FloatArray, z: FloatArray) -> FloatArray:
        """``(n, 5)`` coefficients of E(theta3) for targets at ``r``, ``z`` (see below)."""
        e_rr, e_zz, e_r, e_z, e_0 = self._model
        coef = r[:, None] * e_r + z[:, None] * e_z + e_0
        coef[:, 0] += e_rr * r * r + e_zz * z * z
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
        a0, a1, b1, a2, b2 = self._trig_coefficients(r, z).T
        if self._a1_zero or self._s1_zero:
            zero = np.zeros_like(a0)
            return np.stack([zero, zero, a0 - a1, 2 * b1, a0 + a1], axis=1)
        return np.stack(
            [a0 - a1 + a2, 2 * b1 - 4 * b2, 2 * a0 - 6 * a2, 2 * b1 + 4 * b2, a0 + a1 + a2],
            axis=1,
        )

    @staticmethod
    def _roots_degree2(coef: FloatArray) -> FloatArray:
        """Real roots theta ``(n, 4)`` (NaN-padded) of a degree-2 trigonometric polynomial.

        With ``theta = delta + phi`` and ``t = tan(phi / 2)`` the leading coefficient of the
        quartic in t is ``E(delta + pi)``; ``delta`` is chosen per target so that it is the
        largest of eight samples of ``|E|``, which keeps roots away from t = infinity
        (theta3 = pi is then an ordinary root) and the companion matrix well scaled.
        """
        psi = np.arange(8) * (np.pi / 4)
        basis = np.stack([np.ones(8), np.cos(psi), np.sin(psi), np.cos(2 * psi), np.sin(2 * psi)])
        best = np.argmax(np.abs(coef @ basis), axis=1)
        delta = psi[best] - np.pi
        cd, sd, c2d, s2d = np.cos(delta), np.sin(delta), np.cos(2 * delta), np.sin(2 * delta)
        a0, a1, b1, a2, b2 = coef.T
        a1, b1 = a1 * cd + b1 * sd, b1 * cd - a1 * sd
        a2, b2 = a2 * c2d + b2 * s2d, b2 * c2d - a2 * s2d
        lead = a0 - a1 + a2
        with np.errstate(divide="ignore", invalid="ignore"):
            lower = np.stack([2 * b1 - 4 * b2, 2 * a0 - 6 * a2, 2 * b1 + 4 * b2, a0 + a1 + a2])
            monic = (lower / lead).T
        ok = np.isfinite(monic).all(axis=1) & (lead != 0)
        companion = np.zeros((coef.shape[0], 4, 4))
        companion[:, 0, :] = -np.where(ok[:, None], monic, 0.0)
        companion[:, 1, 0] = companion[:, 2, 1] = companion[:, 3, 2] = 1.0
        t = np.linalg.eigvals(companion)
        real = ok[:, None] & (np.abs(t.imag) <= _IMAG_TOL * (1.0 + np.abs(t) ** 2))
        return np.where(real, delta[:, None] + 2.0 * np.arctan(t.real), np.nan)

    @staticmethod
    def _roots_degree1(coef: FloatArray) -> FloatArray:
        """Real roots theta ``(n, 2)`` of ``c0 + c_cos cos(theta) + c_sin sin(theta) = 0``:
        ``theta = phi +- acos(-c0 / R)`` with ``R cos(theta - phi)`` the first harmonic."""
        radius = np.hypot(coef[:, 1], coef[:, 2])
        phi = np.arctan2(coef[:, 2], coef[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = -coef[:, 0] / radius
        ok = np.abs(ratio) <= 1.0 + _ZERO_REL
        half = np.where(ok, np.arccos(np.clip(ratio, -1.0, 1.0)), np.nan)
        return np.stack([phi + half, phi - half], axis=1)

    def _candidates(self, points: FloatArray) -> FloatArray:
        """DH angles ``(n, 4, 3)`` of every root of E, back-substituted (NaN if none)."""
        x, y, z, r = self._target_coordinates(points)
        coef = self._trig_coefficients(r, z)
        reduced = self._a1_zero or self._s1_zero
        if reduced:  # two theta3 roots, each with two theta2 branches
            th3 = np.repeat(self._roots_degree1(coef), 2, axis=1)
        else:
            th3 = self._roots_degree2(coef)
        # f(theta3): the tool point in frame 2 (see _elimination_model)
        tx, ty, tz = self._tool3
        w = tz + self._d[2]
        d2, a1, a2 = self._d[1], self._a1, self._a2
        c1, s1 = math.cos(self._al1), math.sin(self._al1)
        c3, s3 = np.cos(th3), np.sin(th3)
        u = s3 * tx + c3 * ty
        f1 = a2 + c3 * tx - s3 * ty
        f2 = math.cos(self._al2) * u - math.sin(self._al2) * w
        f3 = math.sin(self._al2) * u + math.cos(self._al2) * w
        k3 = a2 * a2 + tx * tx + ty * ty + w * w + 2 * a2 * (c3 * tx - s3 * ty)
        k3 = k3 + a1 * a1 + d2 * d2 + 2 * d2 * f3
        k4 = c1 * (f3 + d2)
        rr, zz = r[:, None], z[:, None]
        # theta2 from  k1 c2 + k2 s2 = (r - k3) / (2 a1),  k1 s2 - k2 c2 = (z - k4) / s(alpha1)
        if reduced:
            # one relation: R cos(theta2 - phi) = X, or R sin(theta2 - phi) = Y; two branches
            phi = np.arctan2(-f2, f1)
            radius = np.hypot(f1, f2)
            with np.errstate(divide="ignore", invalid="ignore"):
                relation = (zz - k4) / s1 if self._a1_zero else (rr - k3) / (2 * a1)
                ratio = relation / radius
            # on axis 2 (radius 0) theta2 is free: keep one candidate, at phi
            ratio = np.where(radius > _ZERO_REL * self._scale, ratio, 0.0)
            ok = np.abs(ratio) <= 1.0 + _ZERO_REL
            ratio = np.clip(ratio, -1.0, 1.0)
            if self._a1_zero:
                branch = np.arcsin(ratio)
                turn = np.where(np.arange(4) % 2 == 0, branch, np.pi - branch)
            else:
                branch = np.arccos(ratio)
                turn = np.where(np.arange(4) % 2 == 0, branch, -branch)
            duplicate = (radius <= _ZERO_REL * self._scale) & (np.arange(4) % 2 == 1)
            th2 = np.where(ok & ~duplicate, phi + turn, np.nan)
        else:
            big_x = (rr - k3) / (2 * a1)
            big_y = (zz - k4) / s1
            th2 = np.arctan2(-f2 * big_x + f1 * big_y, f1 * big_x + f2 * big_y)
        c2, s2 = np.cos(th2), np.sin(th2)
        g1 = a1 + c2 * f1 - s2 * f2
        g2 = c1 * (s2 * f1 + c2 * f2) - s1 * (f3 + d2)
        # (x + i y) = exp(i theta1) (g1 + i g2). On axis 1 (x = y = g1 = g2 = 0) theta1 is
        # free: pick 0, so that both copies of the double root give one solution.
        on_axis = np.hypot(x, y) <= _ZERO_LENGTH_M * self._scale
        th1 = np.where(on_axis[:, None], 0.0, np.arctan2(y, x)[:, None] - np.arctan2(g2, g1))
        return np.stack([th1, th2, th3], axis=2)

    def _polish(self, q: FloatArray, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Newton steps ``q -= J^-1 (p(q) - target)`` on the finite rows of ``q`` ``(N, 3)``
        (pseudo-inverse near singularities), each kept only where it lowers the residual;
        returns the polished q and the residuals ``(N,)``, metres (inf for NaN rows)."""
        residual = np.full(q.shape[0], np.inf)
        live = np.isfinite(q).all(axis=1)
        qs, target = q[live], points[live]
        pos, jac = self._position_jacobian(qs)
        err = np.linalg.norm(pos - target, axis=1)
        for _ in range(_NEWTON_STEPS):
            singular = np.abs(np.linalg.det(jac)) <= 1e-6 * self._scale**3
            step = np.empty_like(qs)
            rhs = pos - target
            step[~singular] = np.linalg.solve(jac[~singular], rhs[~singular, :, None])[..., 0]
            step[singular] = np.einsum("nij,nj->ni", np.linalg.pinv(jac[singular]), rhs[singular])
            trial = qs - step
            pos_t, jac_t = self._position_jacobian(trial)
            err_t = np.linalg.norm(pos_t - target, axis=1)
            better = err_t < err
            qs[better], pos[better], jac[better], err[better] = (
                trial[better],
                pos_t[better],
                jac_t[better],
                err_t[better],
            )
        q = q.copy()
        q[live] = qs
        residual[live] = err
        return q, residual

    def _within_limits(self, q: FloatArray) -> tuple[FloatArray, BoolArray]:
        """The representative of each angle modulo 2 pi nearest the middle of its limits,
        and whether all three lie within the limits."""
        lower, upper = self._lower, self._upper
        turns = np.round(((lower + upper) / 2 - q) / (2 * np.pi))
        rep = q + 2 * np.pi * turns
        ok = ((rep >= lower - _LIMIT_TOL_RAD) & (rep <= upper + _LIMIT_TOL_RAD)).all(axis=-1)
        return np.clip(rep, lower, upper), ok

    def solve_ik(self, targets: IKTargets, seeds: FloatArray | None = None) -> IKSolutions:
        """Every IK solution of every target, in closed form (seeds are ignored).

        Parameters
        ----------
        targets:
            ``(n, 3)`` tool points in frame A, metres (rotations are ignored).
        seeds:
            Ignored (``accepts_seeds`` is False).

        Returns
        -------
        IKSolutions
            ``q`` ``(n, 4, 3)`` radians and ``valid`` ``(n, 4)``; valid solutions come first,
            reproduce the target to ``max(1e-9 m, 1e-13 reach)``, lie within the joint limits
            and are distinct modulo 2 pi (closer than 1e-7 rad counts as one); the other
            slots are NaN. Near a fold (double root), roots whose imaginary part is of the
            order of sqrt(machine epsilon) are taken as real, polished by Newton steps on the
            forward kinematics, and kept only if their residual passes.
        """
        self._ready()
        points = np.asarray(targets.points, dtype=np.float64).reshape(-1, 3)
        n = points.shape[0]
        theta = self._candidates(points)
        q = (theta - self._offset).reshape(-1, 3)
        q, residual = self._polish(q, np.repeat(points, 4, axis=0))
        q, in_limits = self._within_limits(q)
        q = q.reshape(n, 4, 3)
        tol = max(1e-9, 1e-13 * self._reach)
        valid = (residual <= tol).reshape(n, 4) & in_limits.reshape(n, 4)
        # representatives lie within pi of the middle of the limits: |difference| <= 2 pi
        for j in range(1, 4):
            for i in range(j):
                gap = np.abs(q[:, i] - q[:, j])
                same = (np.minimum(gap, 2 * np.pi - gap) < _DISTINCT_RAD).all(axis=1)
                valid[:, j] &= ~(valid[:, i] & same)
        q[~valid] = np.nan
        order = np.argsort(~valid, axis=1, kind="stable")
        q = np.take_along_axis(q, order[:, :, None], axis=1)
        valid = np.take_along_axis(valid, order, axis=1)
        return IKSolutions(q=q, valid=valid)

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
        ``link_frames``), revolute joints ``joint1``..``joint3`` whose angle is q (theta
        offsets folded into the fixed origins), a fixed ``tool`` frame at the tool point
        with the rotation of ``forward``, joint limits and aluminium-rod inertias.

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
            kind = "revolute" if i < 3 else "fixed"
            lines += [
                f'  <joint name="{name}" type="{kind}">',
                f'    <parent link="link{i}"/>',
                f'    <child link="{child}"/>',
                f"    {self._origin(transform, roll, yaw)}",
            ]
            if i < 3:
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
