"""Domain data exchanged between the framework and its plugins.

Conventions used throughout baseloc
-----------------------------------
* Lengths are in metres, angles in radians, times in seconds.
* The **world frame** W is fixed: z points up, the floor is the plane z = 0.
* The **mobile-base frame** M sits on the floor at a base pose (x, y, yaw): origin at
  (x, y, 0) in W, z up, x along the heading ``yaw``.
* The **arm base frame** A is the root of the arm's kinematic chain. It is placed on the
  mobile base by the kinematic model's ``mount`` transform (M -> A). Inverse kinematics,
  forward kinematics and link frames are all expressed in A.
* Homogeneous transforms are ``(4, 4)`` float arrays; a batch of them is ``(..., 4, 4)``.
* Joint vectors are ``(dof,)``; batches are ``(m, dof)``.
* A revolute joint whose limits span a full turn (``upper - lower >= 2 pi``) is
  **continuous** (``continuous_joints``): it turns without stops, its angles are compared
  modulo 2 pi, and a joint path unwrapped along a task may leave ``[lower, upper]``.
  Joints with a narrower range are limited: every angle of a plan stays within them.

Everything here is plain data: no plugin, no Pinocchio, no heavy import.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]
UIntArray = NDArray[np.uint64]


def continuous_joints(lower: FloatArray, upper: FloatArray) -> BoolArray:
    """Per joint: True when its limits ``(dof,)`` (radians) span a full turn, so that the
    joint is continuous (see the conventions above); 1e-9 rad of rounding is allowed."""
    return np.asarray(np.asarray(upper) - np.asarray(lower) >= 2.0 * np.pi - 1e-9)


def rot_z(angle: float) -> FloatArray:
    """Rotation matrix (3, 3) about the z axis by ``angle`` radians."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_matrix(rpy: tuple[float, float, float] | list[float] | FloatArray) -> FloatArray:
    """Rotation matrix (3, 3) of roll-pitch-yaw angles (radians), R = Rz(yaw) Ry(pitch) Rx(roll).

    This is the URDF convention: fixed-axis rotations about x, then y, then z.
    """
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def make_transform(
    rotation: FloatArray, translation: FloatArray | list[float] | tuple[float, ...]
) -> FloatArray:
    """Homogeneous transform (4, 4) from a rotation (3, 3) and a translation (3,) in metres."""
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = np.asarray(translation, dtype=float)
    return out


def invert_transform(transform: FloatArray) -> FloatArray:
    """Inverse of a rigid homogeneous transform (4, 4) or a batch (..., 4, 4)."""
    rot = transform[..., :3, :3]
    rot_t = np.swapaxes(rot, -1, -2)
    out = np.zeros_like(transform)
    out[..., :3, :3] = rot_t
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", rot_t, transform[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


@dataclass(frozen=True)
class BasePose:
    """Pose of the mobile base on the floor, in the world frame.

    Attributes
    ----------
    x, y:
        Position of the mobile-base frame origin on the floor, in metres (world frame).
    yaw:
        Heading of the mobile base about the world z axis, in radians.
    """

    x: float
    y: float
    yaw: float = 0.0

    def transform(self) -> FloatArray:
        """World <- mobile-base transform (4, 4)."""
        return make_transform(rot_z(self.yaw), [self.x, self.y, 0.0])

    def as_tuple(self) -> tuple[float, float, float]:
        """``(x, y, yaw)`` in metres and radians."""
        return (self.x, self.y, self.yaw)


@dataclass(frozen=True)
class IKTargets:
    """Targets for inverse kinematics, in the arm base frame.

    Attributes
    ----------
    points:
        ``(n, 3)`` positions of the tool point, in metres, arm base frame.
    rotations:
        ``(n, 3, 3)`` tool orientations in the arm base frame, or ``None`` for a
        position-only task.
    path_ordered:
        True when consecutive targets are neighbours along a continuous path; numerical
        models may then continue solution branches from one target to the next.
    """

    points: FloatArray
    rotations: FloatArray | None = None
    path_ordered: bool = False

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @classmethod
    def of(cls, targets: IKTargets | ArrayLike) -> IKTargets:
        """``targets`` itself, or position targets made of a plain ``(n, 3)`` array of tool
        points (metres, arm base frame).

        Raises
        ------
        ValueError
            When the array is not of shape ``(n, 3)``.
        """
        if isinstance(targets, IKTargets):
            return targets
        points = np.asarray(targets, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(
                f"IK targets must be an IKTargets or an (n, 3) array of tool points, not an "
                f"array of shape {points.shape}; write one point as [[x, y, z]]"
            )
        return cls(points)


@dataclass(frozen=True)
class IKSolutions:
    """Every inverse-kinematics solution of a batch of targets.

    Attributes
    ----------
    q:
        ``(n, k, dof)`` joint vectors in radians; ``k`` is the model's ``max_solutions``.
        Entries where ``valid`` is False are undefined (usually NaN) and must be ignored.
    valid:
        ``(n, k)`` True where ``q[i, j]`` is a true solution of target ``i`` within the
        joint limits. Valid solutions of one target are distinct modulo 2 pi.
    """

    q: FloatArray
    valid: BoolArray

    @property
    def n_targets(self) -> int:
        return int(self.q.shape[0])

    @property
    def max_solutions(self) -> int:
        return int(self.q.shape[1])

    @property
    def counts(self) -> IntArray:
        """``(n,)`` number of valid solutions per target."""
        return np.asarray(self.valid.sum(axis=1), dtype=np.int64)


class ShapeKind(enum.StrEnum):
    """Kinds of link and obstacle shapes understood by the collision backends."""

    CAPSULE = "capsule"
    SPHERE = "sphere"
    BOX = "box"
    CYLINDER = "cylinder"
    MESH = "mesh"


@dataclass(frozen=True)
class LinkShape:
    """One collision shape rigidly attached to a link frame of the arm.

    Attributes
    ----------
    name:
        Unique name of the shape (e.g. ``"link2_0"``).
    frame:
        Index into the frames returned by ``KinematicModel.link_frames``.
    kind:
        Shape kind. Capsule: the segment ``p0 -> p1`` swept by a ball of ``radius``.
        Sphere: ``p0`` and ``radius``. Box: ``size`` (full edge lengths) about
        ``placement``. Cylinder: ``radius`` and ``length`` along the z axis of
        ``placement``. Mesh: ``mesh_path`` scaled by ``mesh_scale`` at ``placement``.
    p0, p1:
        Capsule end points / sphere centre in the link frame, metres.
    radius:
        Capsule, sphere or cylinder radius in metres.
    size:
        Box edge lengths ``(3,)`` in metres.
    length:
        Cylinder length in metres.
    placement:
        ``(4, 4)`` placement of the shape in the link frame (box, cylinder, mesh).
    mesh_path, mesh_scale:
        Mesh file (absolute path) and per-axis scale.
    """

    name: str
    frame: int
    kind: ShapeKind
    p0: tuple[float, float, float] = (0.0, 0.0, 0.0)
    p1: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.0
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    length: float = 0.0
    placement: tuple[tuple[float, ...], ...] = tuple(tuple(r) for r in np.eye(4).tolist())
    mesh_path: str | None = None
    mesh_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def placement_matrix(self) -> FloatArray:
        """The shape placement as a ``(4, 4)`` array."""
        return np.array(self.placement, dtype=float)


@dataclass(frozen=True)
class RobotGeometry:
    """Collision geometry of an arm, neutral to any collision library.

    Attributes
    ----------
    shapes:
        Link shapes, attached to frames of ``KinematicModel.link_frames``.
    self_collision_pairs:
        Pairs of indices into ``shapes`` that must be checked against each other
        (non-adjacent links, filtered like an SRDF would).
    base_shapes:
        Indices of shapes fixed to the arm base (frame 0 of ``link_frames``); they are not
        checked against the mobile base footprint, on which they stand.
    """

    shapes: tuple[LinkShape, ...]
    self_collision_pairs: tuple[tuple[int, int], ...] = ()
    base_shapes: tuple[int, ...] = ()


@dataclass(frozen=True)
class UrdfDescription:
    """A kinematic model described as URDF, for collision libraries that need one.

    Attributes
    ----------
    urdf_xml:
        The URDF document.
    srdf_xml:
        An SRDF document whose ``disable_collisions`` entries filter self-collision
        pairs, or ``None``.
    package_dirs:
        Folders against which ``package://`` mesh URIs are resolved.
    joint_names:
        URDF joint names in the order of the model's joint vector ``q``.
    tool_frame:
        Name of the URDF frame of the tool point.
    """

    urdf_xml: str
    srdf_xml: str | None
    package_dirs: tuple[str, ...]
    joint_names: tuple[str, ...]
    tool_frame: str


@dataclass(frozen=True)
class TaskPath:
    """A continuous task path in the world frame, parametrised by arc length.

    Attributes
    ----------
    points:
        ``(p, 3)`` polyline vertices in metres (world frame); consecutive vertices differ.
    rotations:
        ``None`` for a position task, or ``(p, 3, 3)`` tool orientations in the world
        frame at the vertices (the orientation of a point between two vertices is the one
        of the vertex at or before it; a fixed orientation repeats one matrix).
    """

    points: FloatArray
    rotations: FloatArray | None = None

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2 or not np.isfinite(pts).all():
            raise ValueError(
                f"a task path needs at least two finite (x, y, z) vertices, not an array of "
                f"shape {pts.shape}"
            )
        if self.rotations is not None and np.shape(self.rotations) != (len(pts), 3, 3):
            raise ValueError(
                f"task path rotations must have shape ({len(pts)}, 3, 3), not "
                f"{np.shape(self.rotations)}"
            )

    @property
    def arc_lengths(self) -> FloatArray:
        """``(p,)`` arc length t of every vertex, in metres (t = 0 at the first)."""
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        return np.concatenate([[0.0], np.cumsum(seg)])

    @property
    def length(self) -> float:
        """Total arc length L in metres."""
        return float(self.arc_lengths[-1])

    def point_at(self, t: FloatArray) -> FloatArray:
        """Positions ``(n, 3)`` at arc lengths ``t`` (n,), metres; t is clipped to [0, L]."""
        s = self.arc_lengths
        t = np.clip(np.asarray(t, dtype=float), 0.0, s[-1])
        seg = np.clip(np.searchsorted(s, t, side="right") - 1, 0, len(s) - 2)
        span = s[seg + 1] - s[seg]
        frac = (t - s[seg]) / span
        return self.points[seg] + frac[:, None] * (self.points[seg + 1] - self.points[seg])

    def rotation_at(self, t: FloatArray) -> FloatArray | None:
        """Tool orientations ``(n, 3, 3)`` at arc lengths ``t``, or ``None``."""
        if self.rotations is None:
            return None
        s = self.arc_lengths
        t = np.clip(np.asarray(t, dtype=float), 0.0, s[-1])
        seg = np.clip(np.searchsorted(s, t, side="right") - 1, 0, len(s) - 1)
        return np.asarray(self.rotations[seg])


@dataclass(frozen=True)
class TaskCells:
    """The task path encoded as cells of space, ordered by arc length.

    Cell ``i`` covers the path stretch ``[t_lo[i], t_hi[i]]``; the stretches of
    consecutive cells meet (``t_hi[i] == t_lo[i + 1]`` for an octree encoding), start at
    0 and end at the path length.

    Attributes
    ----------
    codes:
        ``(n,)`` uint64 Morton (Z-order) codes of the cells (21 bits per axis, x in bit 0);
        unique for the octree encoder.
    centres:
        ``(n, 3)`` cell centres in metres, world frame.
    sizes:
        ``(n,)`` cell edge lengths in metres.
    volumes:
        ``(n,)`` cell volumes in cubic metres.
    t_lo, t_hi:
        ``(n,)`` arc-length range of the path inside the cell, metres.
    points:
        ``(n, 3)`` the representative path point of each cell (on the path, inside the
        cell, at ``t_ref``), metres, world frame. IK is solved at these points.
    t_ref:
        ``(n,)`` arc length of ``points``, metres.
    rotations:
        ``(n, 3, 3)`` tool orientation at ``points`` (world frame), or ``None``.
    adjacency:
        ``(e, 2)`` index pairs ``(i, j)``, ``i < j``, of cells that share a face.
    path_length:
        Total arc length L of the encoded path, metres.
    """

    codes: UIntArray
    centres: FloatArray
    sizes: FloatArray
    volumes: FloatArray
    t_lo: FloatArray
    t_hi: FloatArray
    points: FloatArray
    t_ref: FloatArray
    adjacency: IntArray
    path_length: float
    rotations: FloatArray | None = None

    def __len__(self) -> int:
        return int(self.codes.shape[0])

    def cell_at(self, t: float) -> int:
        """Index of the cell whose stretch contains arc length ``t`` (metres)."""
        i = int(np.searchsorted(self.t_hi, t, side="left"))
        return min(max(i, 0), len(self) - 1)


class NodeStatus(enum.IntEnum):
    """Why a (cell, IK solution) node is or is not usable, and why a cell is not covered."""

    FREE = 0
    OUT_OF_REACH = 1
    COLLISION = 2
    BRANCH_BREAK = 3
    BASE_INFEASIBLE = 4
    SEARCH_MISSED = 5
    """Gaps only: some base covers the stretch, but the plan's stages do not."""

    @property
    def label(self) -> str:
        return self.name.lower()


@dataclass(frozen=True)
class CapabilityMap:
    """Task capability of one base pose (paper eq. 1): the t-connected portions.

    Nodes are (cell, IK solution) pairs of the cells ``cells_start .. cells_stop - 1``.

    Attributes
    ----------
    base:
        The base pose evaluated.
    cells_start, cells_stop:
        Range of task cells evaluated (others were not looked at).
    q:
        ``(c, k, dof)`` joint vectors of the nodes, radians.
    free:
        ``(c, k)`` True where the node is a valid, collision-free IK solution.
    cell_status:
        ``(c,)`` per cell: FREE if some node is free, else OUT_OF_REACH (no IK solution
        within joint limits) or COLLISION (all solutions collide); BASE_INFEASIBLE for all
        cells when the base footprint collides or leaves the floor region.
    next_node:
        ``(c - 1, k)`` index of the node of cell ``i + 1`` joined to node ``(i, j)`` by a
        continuity edge, or -1.
    run_end:
        ``(c, k)`` index (relative to ``cells_start``) of the last cell reached by
        following continuity edges from node ``(i, j)``; -1 for nodes that are not free.
    cum_volume:
        ``(c + 1,)`` cumulative cell volume, so that the volume of cells ``i..j`` is
        ``cum_volume[j + 1] - cum_volume[i]``.
    """

    base: BasePose
    cells_start: int
    cells_stop: int
    q: FloatArray
    free: BoolArray
    cell_status: NDArray[np.int8]
    next_node: IntArray
    run_end: IntArray
    cum_volume: FloatArray

    @property
    def n_cells(self) -> int:
        return self.cells_stop - self.cells_start

    def run_volume(self, first: int, last: int) -> float:
        """Volume (m^3) of the relative cell range ``first..last`` (inclusive)."""
        return float(self.cum_volume[last + 1] - self.cum_volume[first])

    def best_run(self) -> tuple[int, int, int] | None:
        """The largest t-connected portion: ``(first_cell, last_cell, node)``, relative
        indices, or ``None`` if no node is free. This is F(b) of paper eq. 2."""
        if not self.free.any():
            return None
        starts = self.free.copy()
        if self.n_cells > 1:
            has_pred = np.zeros_like(starts)
            nxt = self.next_node
            rows, cols = np.nonzero(nxt >= 0)
            has_pred[rows + 1, nxt[rows, cols]] = True
            starts &= ~has_pred
        rows, cols = np.nonzero(starts)
        ends = self.run_end[rows, cols]
        vols = self.cum_volume[ends + 1] - self.cum_volume[rows]
        best = int(np.argmax(vols))
        return int(rows[best]), int(ends[best]), int(cols[best])

    def value(self) -> float:
        """F(b) of paper eq. 2: the volume of the largest t-connected portion, m^3."""
        best = self.best_run()
        return 0.0 if best is None else self.run_volume(best[0], best[1])

    def follow(self, first: int, node: int, last: int) -> IntArray:
        """Node index per cell of the chain from ``(first, node)`` to cell ``last``."""
        out = np.empty(last - first + 1, dtype=np.int64)
        j = node
        for i in range(first, last + 1):
            out[i - first] = j
            if i < last:
                j = int(self.next_node[i, j])
        return out


class OptimizationStatus(enum.StrEnum):
    """How a stage optimization ended."""

    CONVERGED = "converged"
    BUDGET_EXHAUSTED = "budget_exhausted"
    NO_FEASIBLE_POINT = "no_feasible_point"


@dataclass(frozen=True)
class OptimizationResult:
    """Result of ``StageOptimizer.maximize``.

    Attributes
    ----------
    x:
        ``(d,)`` best point found (for a base: x, y in metres, and yaw in radians if
        optimised).
    value:
        Objective value at ``x``.
    n_evals:
        Objective evaluations spent.
    status:
        Why the search stopped.
    history:
        ``(n_evals,)`` best value found after each evaluation.
    """

    x: FloatArray
    value: float
    n_evals: int
    status: OptimizationStatus
    history: FloatArray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class Stage:
    """One stop of the plan: a base pose and the path stretch the arm follows from it.

    Attributes
    ----------
    index:
        Stage number, from 1.
    base:
        Base pose (world frame).
    t_start, t_end:
        Covered arc-length interval [a_i, e_i], metres.
    cells:
        ``(c,)`` indices of the task cells followed, in t order.
    branch:
        ``(c,)`` IK solution index (column of the model's solutions) per cell.
    joint_path:
        ``(c, dof)`` joint vector at every cell's representative point, radians,
        unwrapped so that consecutive rows are close.
    volume:
        Covered task volume of the stage, m^3.
    motion_t, motion_q:
        The dense re-tracking of the stage by the motion check (``baseloc_core.motion``):
        ``(m,)`` arc lengths (metres, from ``t_start`` to ``t_end``) and ``(m, dof)`` joint
        vectors (radians) close enough for the arm to move between them; ``None`` when the
        plan was not checked.
    """

    index: int
    base: BasePose
    t_start: float
    t_end: float
    cells: IntArray
    branch: IntArray
    joint_path: FloatArray
    volume: float
    motion_t: FloatArray | None = None
    motion_q: FloatArray | None = None


@dataclass(frozen=True)
class Gap:
    """A stretch of the path that the plan does not cover, and why.

    Attributes
    ----------
    t_start, t_end:
        Uncovered arc-length interval, metres.
    reason:
        OUT_OF_REACH, COLLISION, BRANCH_BREAK or BASE_INFEASIBLE.
    detail:
        One sentence for the user.
    """

    t_start: float
    t_end: float
    reason: NodeStatus
    detail: str


@dataclass(frozen=True)
class DPEntry:
    """One row of the paper's "transient table": a state of a stage of the DP (eqs. 11-12).

    Attributes
    ----------
    stage:
        Stage number, from 1.
    state:
        Input state s_i: the end of the segment this stage optimises, metres of arc length.
    segment_start:
        Start of the segment (the predecessor's output state), metres.
    decision:
        d*: the optimal base pose for this state.
    value:
        f_i(s_i): the accumulated return (covered volume, m^3, minus penalties).
    stage_return:
        r_i: this stage's return alone (eq. 6 with the penalty of eq. 13), m^3, plus the
        planner's tie-break (less than one cell's volume over the whole path) that prefers,
        among equal volumes, the base reaching further along t.
    output_state:
        s~_i: the largest arc length reached continuously (eq. 7), metres.
    start_included:
        Whether the segment start is covered (the mandatory inclusion of eq. 13).
    back_pointer:
        Index of the predecessor state in the previous stage's rows, or -1.
    n_evals:
        Cost-function evaluations spent on this state.
    """

    stage: int
    state: float
    segment_start: float
    decision: BasePose
    value: float
    stage_return: float
    output_state: float
    start_included: bool
    back_pointer: int
    n_evals: int


@dataclass
class Plan:
    """A complete answer: the stops, what each covers, what is left and why.

    Attributes
    ----------
    stages:
        The stops in path order.
    gaps:
        Stretches not covered, with reasons (empty when ``complete``).
    path_length:
        L, metres.
    dp_table:
        The DP transient table (empty for planners that do not use one).
    statistics:
        Counters and timings: ``cost_evaluations``, ``wall_time_s`` per phase, ...
    planner:
        Name of the planner that produced it.
    """

    stages: list[Stage]
    gaps: list[Gap]
    path_length: float
    dp_table: list[DPEntry] = field(default_factory=list)
    statistics: dict[str, Any] = field(default_factory=dict)
    planner: str = ""

    @property
    def covered_length(self) -> float:
        """Arc length covered by the union of the stage intervals, metres."""
        spans = sorted((s.t_start, s.t_end) for s in self.stages)
        total, cur_lo, cur_hi = 0.0, None, None
        for lo, hi in spans:
            if cur_hi is None or lo > cur_hi:
                if cur_hi is not None and cur_lo is not None:
                    total += cur_hi - cur_lo
                cur_lo, cur_hi = lo, hi
            else:
                cur_hi = max(cur_hi, hi)
        if cur_hi is not None and cur_lo is not None:
            total += cur_hi - cur_lo
        return total

    @property
    def coverage(self) -> float:
        """Covered fraction of the path length, in [0, 1]."""
        return 0.0 if self.path_length <= 0 else min(1.0, self.covered_length / self.path_length)

    @property
    def complete(self) -> bool:
        """True when the whole path is covered and no gap remains."""
        return not self.gaps and self.coverage >= 1.0 - 1e-9
