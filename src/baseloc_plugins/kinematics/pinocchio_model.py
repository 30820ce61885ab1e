"""``pinocchio``: any serial arm given by URDF, with every IK branch found numerically.

The arm is read with Pinocchio (J. Carpentier et al., "The Pinocchio C++ library", SII
2019) from a URDF, or by name from the arms shipped by example-robot-data (table in
``_pin_robots``). Pinocchio is used once, in ``setup()``: the chain from the URDF root to the
tool frame becomes a product of constant transforms and joint screws evaluated with
batched numpy (``_pin_chain``), so forward kinematics, Jacobians and Newton iterations run
over thousands of (target, start) pairs at once.

Frames
------
A is the URDF root link's frame. ``forward`` gives the tool frame (``tool_frame``) in A.
``link_frames`` returns frame 0 = A and frame i = joint i's frame turned so that its z axis
is the joint axis (equal to the URDF joint frame when the axis is +z, as on the Panda);
``geometry()`` places every collision shape in those frames.

Inverse kinematics
------------------
``_pin_branches`` (multi-start, deduplication modulo 2 pi, continuation along the path)
on top of ``_pin_newton`` (batched Levenberg-Marquardt with joint limits). In ``pose`` mode
a 6-joint arm has finitely many solutions (8 for a UR arm): they are returned all, as far
as the multi-start finds them. Where the chain has more joints than the task has
dimensions (the Panda in ``pose`` mode, any 6-joint arm in ``position`` mode) the solutions
form a continuum, and the slots hold a sample of it: multi-start solutions at least
``sample_spacing_rad`` from each other, and along a path each sample continued from its
neighbour. Such a sample cannot contain every configuration, so the contract check
``ik_contains_fk_configuration`` does not apply to redundant arms.

Near a wrist singularity the multi-start can miss solutions of a finite set. Where the
wrist of a 6-joint arm nearly degenerates (joint 5 of a UR arm near 0 or pi, axes 4 and 6
almost aligned), a solution and its wrist-flipped partner lie at the bottom of a shallow
valley of the pose error, and Newton runs from the start set stall in that valley (errors
about 1e-6) rather than reach the partner. Measured on single UR poses (joint 5 at 0 or pi
plus or minus d, the other joints uniform in [-pi, pi], 400 poses per d), the share of poses
with at least one of the 8 solutions missing is, for the UR5 (UR10): 91 % (88 %) at
d = 1e-4 rad, 43 % (38 %) at 1e-3, 19 % (16 %) at 3e-3, 6 % (3 %) at 1e-2 and 0.5 % (0.5 %)
at 3e-2. What is returned stays verified; only the count falls short (typically 4 to 7 of 8).

Reach
-----
``reach_m`` and the workspace test of ``solve_ik`` are certified by branch and bound
(``_pin_reach``): no configuration within the joint limits puts the tool point farther
from the origin of A than ``reach_m``, nor the tool point (pose mode: nor the point of
the last joint axis nearest the axis before it, which a pose fixes) farther from the
first joint axis's point nearest the second axis than their radii. Targets outside are
dropped without a Newton run: they have no solution. A bound exceeds the true farthest
distance by at most 1 mm when its search finishes within its box budget, and stays a
bound when it does not. ``reach_m`` is that tight for every shipped arm (where the search
about the origin of A runs out, Panda and xArm7, the first-axis point's distance plus
the tool radius is), the spheres too but for the Kinova's tool sphere (9 mm). It costs
0.02 to 0.1 s of ``setup()``, once per URDF. Chains with a prismatic joint keep the sum
of link offsets plus travels, and no workspace test.

Speed
-----
Along ``path_ordered`` targets a full multi-start runs only every ``multistart_every``
targets. With the caller's ``seeds`` everywhere (the framework passes the solutions
found at the previous base), an evaluation is two batched Newton runs (``_pin_branches``,
the warm case): the seeds of every 8th target (of every target on paths of fewer than
256 reachable ones), with continuation into targets short of slots; then the other
targets from their seeds moved by the change the first run made nearby (interpolated
along the path: the base moved as a rigid body, so the change is smooth), where Newton
needs about one step instead of three or four. Probes run only where seeds failed, and
sweeps only where a branch's region moved. For 1,000 UR5 pose targets with 8 branches,
about 18 ms at the same base and 40 ms at a base 1 to 2 cm away, on one core.
"""

from __future__ import annotations

from pathlib import Path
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
    RobotGeometry,
    UrdfDescription,
)
from baseloc_plugins.kinematics import _pin_robots
from baseloc_plugins.kinematics._pin_branches import BranchSettings, BranchSolver
from baseloc_plugins.kinematics._pin_chain import JointKind, SerialChain
from baseloc_plugins.kinematics._pin_load import LoadedArm, load_arm

_DISTINCT_RAD = 1e-4  # finite solution sets: closer solutions are one (radians, max joint)


class PinocchioModel(KinematicModel):
    """A serial arm from URDF (or an example-robot-data arm by name), numerical IK branches.

    ``solve_ik`` returns up to ``max_solutions`` solutions per target, each verified by
    forward kinematics (tool position within 1e-9 m, orientation within 1e-9 rad in
    ``pose`` mode), within the joint limits and distinct modulo 2 pi. It accepts seeds
    (e.g. the solutions at a neighbouring base) and, on ``path_ordered`` targets, follows
    every branch from target to target, keeping its slot where it can.
    """

    name: ClassVar[str] = "pinocchio"

    class Params(BaseModel):
        """Parameters of ``pinocchio``: give ``robot`` or ``urdf``."""

        model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

        robot: str | None = Field(
            None,
            description="Name of an arm shipped by example-robot-data (ur3, ur5, ur10, "
            "panda, kinova, xarm7, z1, so100, so101, ...; see baseloc_plugins.kinematics."
            "_pin_robots). Incompatible with 'urdf'.",
        )
        urdf: Path | None = Field(
            None, description="URDF file of the arm (relative to the scenario folder)."
        )
        srdf: Path | None = Field(
            None,
            description="SRDF file whose disable_collisions entries filter the "
            "self-collision pairs (only with 'urdf').",
        )
        package_dirs: tuple[Path, ...] = Field(
            (),
            description="Folders where package:// and relative mesh names of the URDF are "
            "looked up (only with 'urdf'; the URDF's folder is searched last).",
        )
        tool_frame: str | None = Field(
            None,
            description="URDF link (or joint) of the tool point; default: the robot's "
            "tool frame (required with 'urdf').",
        )
        mount: Mount = Field(
            default_factory=Mount,
            description="Placement of the arm base (URDF root) on the mobile base; "
            "default 1 m above the floor, no rotation.",
        )
        task: Literal["position", "pose"] = Field(
            description="'position': targets are tool points; 'pose': tool points and "
            "orientations (fixed in the world frame, or one per path point)."
        )
        max_solutions: int = Field(
            8, ge=1, le=64, description="k: solution slots per target (a count)."
        )
        n_starts: int = Field(
            32,
            ge=1,
            description="Start configurations of a multi-start (a count; a Halton set "
            "within the joint limits).",
        )
        multistart_every: int = Field(
            16,
            ge=1,
            description="On path-ordered targets, a full multi-start every this many "
            "targets (a count); 1 multi-starts every target. With seeds at every target "
            "(a warm evaluation) these targets get the shorter probe where slots are free.",
        )
        sample_spacing_rad: float = Field(
            0.5,
            gt=0.0,
            description="Redundant chains only: least distance between two returned "
            "solutions of one target (largest joint difference, radians).",
        )

        @model_validator(mode="after")
        def _one_source(self) -> Self:
            if (self.robot is None) == (self.urdf is None):
                raise ValueError("give exactly one of 'robot' and 'urdf'")
            if self.robot is not None and (self.srdf is not None or self.package_dirs):
                raise ValueError("'srdf' and 'package_dirs' go with 'urdf', not 'robot'")
            if self.urdf is not None and self.tool_frame is None:
                raise ValueError("'tool_frame' is required with 'urdf'")
            return self

    @classmethod
    def example_params(cls) -> dict[str, object]:
        return {"robot": "ur5", "task": "pose"}

    # ------------------------------------------------------------------------ set-up

    @property
    def _p(self) -> PinocchioModel.Params:
        assert isinstance(self.params, PinocchioModel.Params)
        return self.params

    def setup(self) -> None:
        """Load the URDF, build the chain and the branch solver (idempotent)."""
        if self._is_setup:
            return
        p = self._p
        if p.robot is not None:
            entry = _pin_robots.lookup(p.robot)
            share = _pin_robots.share_folder()
            robots = share / "example-robot-data" / "robots"
            arm = load_arm(
                robots / entry.urdf,
                None if entry.srdf is None else robots / entry.srdf,
                (share,),
                p.tool_frame or entry.tool_frame,
            )
        else:
            assert p.urdf is not None and p.tool_frame is not None
            arm = load_arm(p.urdf, p.srdf, p.package_dirs, p.tool_frame)
        self._arm: LoadedArm = arm
        chain = arm.chain
        task_dim = 6 if p.task == "pose" else 3
        if p.task == "pose" and chain.dof < task_dim:
            which = f"robot '{p.robot}'" if p.robot else f"the URDF '{p.urdf}'"
            tool = arm.description.tool_frame
            raise ConfigError(
                f"task: {which} has {chain.dof} joints from its base to '{tool}', "
                f"fewer than the 6 a pose task needs (a pose fixes 3 positions and 3 "
                f"angles); use task: position, or an arm with 6 or more joints."
            )
        redundant = chain.dof > task_dim
        space = arm.workspace
        self._solver = BranchSolver(
            chain,
            workspace=space,
            pose=p.task == "pose",
            settings=BranchSettings(
                max_solutions=p.max_solutions,
                n_starts=p.n_starts,
                multistart_every=p.multistart_every,
                distinct_rad=_DISTINCT_RAD,
                spacing_rad=p.sample_spacing_rad if redundant else None,
            ),
        )
        self._reach = chain.reach_bound() if space is None else space.reach_m
        self._is_setup = True

    def _ready(self) -> SerialChain:
        self.setup()
        return self._arm.chain

    # -------------------------------------------------------------------- properties

    def tags(self) -> KinematicTags:
        """Capability flags; ``singularity_sign`` needs the arm's joint count, so this sets
        the model up when it is not yet."""
        self.setup()
        square = self._arm.chain.dof == (6 if self._p.task == "pose" else 3)
        return KinematicTags(
            supports_orientation=True,
            exact_ik=False,
            accepts_seeds=True,
            singularity_sign=square,
            exports_urdf=True,
        )

    @property
    def dof(self) -> int:
        return self._ready().dof

    @property
    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        """``(lower, upper)`` from the URDF, radians (metres for prismatic joints);
        continuous joints get ``[-pi, pi]`` (compared modulo 2 pi)."""
        chain = self._ready()
        return np.array(chain.lower), np.array(chain.upper)

    @property
    def continuous_joints(self) -> BoolArray:
        """``(dof,)`` True for the URDF's ``continuous`` joints only. A ``revolute`` joint
        has stops even when its range spans a full turn (a UR joint's +-2 pi): the planner
        compares it modulo 2 pi, and the motion check keeps each stage within its limits."""
        chain = self._ready()
        return np.array([k is JointKind.CONTINUOUS for k in chain.kinds])

    @property
    def max_solutions(self) -> int:
        return self._p.max_solutions

    @property
    def reach_m(self) -> float:
        """A certified upper bound of the tool point's distance from the origin of A over
        the joint limits, at most 1 mm above the true farthest distance for every shipped
        arm (see the module docstring), metres."""
        self._ready()
        return self._reach

    @property
    def mount(self) -> FloatArray:
        return self._p.mount.transform()

    @property
    def task_mode(self) -> Literal["position", "pose"]:
        return self._p.task

    @property
    def locked_joints(self) -> tuple[str, ...]:
        """URDF joints off the chain to the tool frame, held at zero (or their nearest
        limit)."""
        self._ready()
        return self._arm.locked_joints

    @property
    def joint_frame_turns(self) -> FloatArray:
        """``(dof, 4, 4)`` constant rotations ``Q_i``: the URDF (Pinocchio) frame of joint
        ``i`` is ``link_frames(q)[:, i + 1] @ Q_i^T``."""
        return np.array(self._ready().axis_turns)

    # -------------------------------------------------------------------- kinematics

    def forward(self, q: FloatArray) -> FloatArray:
        """Tool poses ``(m, 4, 4)`` in A for joint vectors ``q`` ``(m, dof)``, radians."""
        return self._ready().forward(np.asarray(q, dtype=float).reshape(-1, self.dof))

    def link_frames(self, q: FloatArray) -> FloatArray:
        """``(m, dof + 1, 4, 4)``: A, then the axis-aligned frame of every joint, in A."""
        return self._ready().link_frames(np.asarray(q, dtype=float).reshape(-1, self.dof))

    def jacobian(self, q: FloatArray) -> FloatArray:
        """Geometric Jacobians ``(m, d, dof)`` of the tool point in the axes of A.

        Rows: tool point velocity (m/s per rad/s or m/s), then in ``pose`` mode the angular
        velocity (rad/s); Pinocchio's ``LOCAL_WORLD_ALIGNED`` convention.
        """
        chain = self._ready()
        qt = np.ascontiguousarray(np.asarray(q, dtype=float).reshape(-1, self.dof).T)
        jac = chain.jacobian(*chain.frames(qt), self._p.task == "pose")
        return np.ascontiguousarray(jac.transpose(2, 0, 1))

    def singularity_sign(self, q: FloatArray) -> np.ndarray:
        """Sign of ``det J`` ``(m,)`` int8, for arms whose task Jacobian is square."""
        if not self.tags().singularity_sign:
            raise NotImplementedError(
                f"{self.name}: the task Jacobian of this arm is not square "
                f"({self.dof} joints, task '{self._p.task}'), so it has no determinant"
            )
        return np.asarray(np.sign(np.linalg.det(self.jacobian(q))), dtype=np.int8)

    def solve_ik(
        self, targets: IKTargets | FloatArray, seeds: FloatArray | None = None
    ) -> IKSolutions:
        """Every solution (a sample of them for redundant arms) of targets in frame A.

        Parameters
        ----------
        targets:
            Tool points ``(n, 3)`` in metres (and orientations ``(n, 3, 3)`` in ``pose``
            mode) in A. ``path_ordered`` targets are solved by continuation. A plain
            ``(n, 3)`` array is position targets (a ``pose`` model then asks for
            orientations).
        seeds:
            ``(n, s, dof)`` joint vectors in radians near expected solutions (NaN rows
            ignored); a solution found from seed column ``j < k`` keeps slot ``j``.

        Returns
        -------
        IKSolutions
            ``q`` ``(n, k, dof)`` (NaN where not valid) and ``valid`` ``(n, k)``.
        """
        chain = self._ready()
        targets = IKTargets.of(targets)
        points = np.asarray(targets.points, dtype=float).reshape(-1, 3)
        rotations = None
        if self._p.task == "pose":
            if targets.rotations is None:
                raise ConfigError(
                    f"{self.name}: the model is in 'pose' mode but the targets have no "
                    f"tool orientation; give the task an orientation or use task: position."
                )
            rotations = np.asarray(targets.rotations, dtype=float).reshape(-1, 3, 3)
        if seeds is not None:
            seeds = np.asarray(seeds, dtype=float).reshape(len(points), -1, chain.dof)
        q, valid = self._solver.solve(points, rotations, targets.path_ordered, seeds)
        return IKSolutions(q=q, valid=valid)

    # ---------------------------------------------------------------------- geometry

    def geometry(self) -> RobotGeometry:
        """Collision shapes of the URDF on the frames of ``link_frames``; self-collision
        pairs are every pair of shapes on different frames, except links joined by a joint
        and pairs disabled in the SRDF."""
        self._ready()
        return self._arm.geometry

    def urdf(self) -> UrdfDescription:
        """The URDF and SRDF text, mesh folders, chain joints in ``q`` order and tool
        frame. Joints of the URDF not in ``joint_names`` are locked (``locked_joints``)."""
        self._ready()
        return self._arm.description
