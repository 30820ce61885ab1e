"""Batched numpy kinematics of a serial chain taken from a Pinocchio model.

Pinocchio places joint ``i`` in the frame of its parent joint by a fixed transform ``M_i``
and moves it about (revolute, continuous) or along (prismatic) a constant unit axis ``a_i``
of its own frame. Here every joint frame is turned once by a constant rotation ``Q_i``
taking ``z`` onto ``a_i`` (``Q_i = I`` when the axis already is ``+z``), so that the chain
reads like a generalised DH product of constant transforms and unit screws about ``z``::

    A_T_tool(q) = C_1 S(q_1) C_2 S(q_2) ... C_n S(q_n) C_tool
    C_i = Q_{i-1}^T M_i Q_i,  C_tool = Q_n^T M_tool,  S = Rz (revolute) or Tz (prismatic)

and the z-turned frame ``Z_i = C_1 S(q_1) ... C_i S(q_i)`` relates to Pinocchio's joint
frame ``oMi`` by ``oMi = Z_i Q_i^T``. Batches of frames are stored column-major with the
batch last, ``(4, 3, m)`` (x, y, z axes and origin, each ``(3, m)``): a product with a
constant is then one ``(4, 4) x (4, 3 m)`` matrix product, and a screw about ``z`` mixes
two contiguous blocks.

The geometric Jacobian of the tool point, in the axes of A (Pinocchio's
``LOCAL_WORLD_ALIGNED``), has for a revolute joint the column ``[z_i x (p - o_i); z_i]`` and
for a prismatic one ``[z_i; 0]``, with ``z_i`` and ``o_i`` the axis and origin of ``Z_i``
(R. M. Murray, Z. Li, S. S. Sastry, "A Mathematical Introduction to Robotic
Manipulation", 1994, section 3.4).
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass

import numpy as np

from baseloc_core.types import BoolArray, FloatArray, continuous_joints

TWO_PI = 2.0 * math.pi


class JointKind(enum.Enum):
    """How a joint of the chain moves."""

    REVOLUTE = "revolute"
    CONTINUOUS = "continuous"
    PRISMATIC = "prismatic"


def z_onto(axis: FloatArray) -> FloatArray:
    """A rotation ``(3, 3)`` taking ``e_z`` onto the unit ``axis`` (identity for ``+z``)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    if a[2] > 1.0 - 1e-15:
        return np.eye(3)
    if a[2] < -1.0 + 1e-15:
        return np.diag([1.0, -1.0, -1.0])
    # Rodrigues' formula about e_z x a, normalised, by the angle between e_z and a
    k = np.array([-a[1], a[0], 0.0]) / math.hypot(a[0], a[1])
    c, s = a[2], math.hypot(a[0], a[1])
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.asarray(np.eye(3) + s * K + (1.0 - c) * (K @ K), dtype=float)


@dataclass(frozen=True)
class SerialChain:
    """The kinematic chain from the arm base frame A to the tool frame.

    Attributes
    ----------
    joint_names:
        Names of the ``n`` joints, base to tool (the order of ``q``).
    kinds:
        How each joint moves.
    constants:
        ``(n + 1, 4, 4)``: ``C_1 .. C_n`` and ``C_tool`` (lengths in metres).
    axis_turns:
        ``(n, 4, 4)``: ``Q_i`` as transforms; Pinocchio's joint frame ``i`` is ``Z_i Q_i^T``.
    lower, upper:
        ``(n,)`` joint limits, radians (metres for prismatic joints); continuous joints get
        ``[-pi, pi]``.
    """

    joint_names: tuple[str, ...]
    kinds: tuple[JointKind, ...]
    constants: FloatArray
    axis_turns: FloatArray
    lower: FloatArray
    upper: FloatArray

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    @property
    def revolute(self) -> BoolArray:
        """``(n,)`` bool: joints whose value is an angle (compared modulo 2 pi)."""
        return np.array([k is not JointKind.PRISMATIC for k in self.kinds])

    @property
    def wraps(self) -> BoolArray:
        """``(n,)`` bool: angle joints whose range spans a full turn (continuous joints, in
        the sense of ``baseloc_core.types.continuous_joints``)."""
        return np.asarray(self.revolute & continuous_joints(self.lower, self.upper))

    def reach_bound(self) -> float:
        """An upper bound of the tool point's distance from the origin of A, metres.

        Rotations keep lengths, so ``|p| <= sum |t(C_i)| + |t(C_tool)|`` plus the largest
        travel of every prismatic joint.
        """
        total = float(np.sum(np.linalg.norm(self.constants[:, :3, 3], axis=1)))
        for i, kind in enumerate(self.kinds):
            if kind is JointKind.PRISMATIC:
                total += max(abs(float(self.lower[i])), abs(float(self.upper[i])))
        return total

    def frames(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The z-turned joint frames and the tool frame of a batch of configurations.

        Frames are stored column-major with the batch last, ``(4, 3, m)``: the x, y and z
        axes and the origin, each a ``(3, m)`` block of vectors in A. Products with a
        constant are then one ``(4, 4) x (4, 3 m)`` matrix product, and the screw about z
        mixes two contiguous blocks.

        Parameters
        ----------
        q:
            ``(n, m)`` joint values (joint first, batch last), radians (metres for
            prismatic joints).

        Returns
        -------
        tuple
            ``Z`` of shape ``(n, 4, 3, m)`` (frame ``Z_i`` in A: its z axis ``Z[i, 2]`` is
            joint ``i``'s axis, its origin ``Z[i, 3]`` lies on that axis) and the tool
            frame ``(4, 3, m)``.
        """
        n, m = q.shape
        out = np.empty((n, 4, 3, m))
        left = self._left
        cos, sin = np.cos(q), np.sin(q)
        for i in range(n):
            cur = out[i]
            if i:
                np.matmul(left[i], out[i - 1].reshape(4, 3 * m), out=cur.reshape(4, 3 * m))
            else:
                cur[...] = self.constants[0, :3].T[:, :, None]
            if self.kinds[i] is JointKind.PRISMATIC:
                cur[3] += cur[2] * q[i]
            else:  # (x, y) <- (x cos + y sin, y cos - x sin)
                turned = cur[:2] * sin[i]
                cur[:2] *= cos[i]
                cur[0] += turned[1]
                cur[1] -= turned[0]
        tool = (left[n] @ out[n - 1].reshape(4, 3 * m)).reshape(4, 3, m)
        return out, tool

    @functools.cached_property
    def _left(self) -> FloatArray:
        """``C_i^T``: the right product ``F C`` of a column-major frame is ``C^T F``."""
        return np.ascontiguousarray(self.constants.transpose(0, 2, 1))

    @functools.cached_property
    def _prismatic(self) -> list[int]:
        return [i for i, k in enumerate(self.kinds) if k is JointKind.PRISMATIC]

    def forward(self, q: FloatArray) -> FloatArray:
        """Tool poses ``(m, 4, 4)`` in A for joint vectors ``(m, n)``."""
        return _homogeneous(self.frames(np.ascontiguousarray(q.T))[1])

    def link_frames(self, q: FloatArray) -> FloatArray:
        """``(m, n + 1, 4, 4)``: A itself, then the z-turned joint frames ``Z_1 .. Z_n``."""
        z, _ = self.frames(np.ascontiguousarray(q.T))
        out = np.empty((q.shape[0], self.dof + 1, 4, 4))
        out[:, 0] = np.eye(4)
        out[:, 1:, :3, :] = z.transpose(3, 0, 2, 1)
        out[:, 1:, 3, :3] = 0.0
        out[:, 1:, 3, 3] = 1.0
        return out

    def jacobian(
        self, frames: FloatArray, tool: FloatArray, pose: bool, out: FloatArray | None = None
    ) -> FloatArray:
        """Geometric Jacobian of the tool point in the axes of A.

        Parameters
        ----------
        frames, tool:
            From ``frames``.
        pose:
            Include the angular rows.
        out:
            Optional ``(d, n, m)`` array to write into.

        Returns
        -------
        numpy.ndarray
            ``(d, n, m)`` with ``d = 6`` (linear velocity of the tool point in m/s per unit
            joint rate, then angular velocity in rad/s) or ``d = 3`` (linear rows only).
        """
        n, _, _, m = frames.shape
        axes = frames[:, 2]
        arm = tool[3] - frames[:, 3]  # (n, 3, m)
        jac = np.empty((6 if pose else 3, n, m)) if out is None else out
        for r, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):
            np.multiply(axes[:, a], arm[:, b], out=jac[r])
            jac[r] -= axes[:, b] * arm[:, a]
        if pose:
            jac[3:] = axes.transpose(1, 0, 2)
        for i in self._prismatic:
            jac[:3, i] = axes[i]
            if pose:
                jac[3:, i] = 0.0
        return jac


def _homogeneous(frames: FloatArray) -> FloatArray:
    """``(..., 4, 3, m)`` column-major frames as ``(m, ..., 4, 4)`` homogeneous transforms."""
    moved = np.moveaxis(frames, -1, 0)  # (m, ..., 4 columns, 3 rows)
    out = np.empty((*moved.shape[:-2], 4, 4))
    out[..., :3, :] = np.swapaxes(moved, -1, -2)
    out[..., 3, :3] = 0.0
    out[..., 3, 3] = 1.0
    return out
