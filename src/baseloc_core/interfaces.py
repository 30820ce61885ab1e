"""The plugin contracts of baseloc.

Every plugin kind is an abstract base class here; the docstrings of its abstract methods
carry the whole contract (shapes, units, frames). A plugin is a subclass that

* sets ``name`` to the entry-point name users type in scenario files (short snake_case),
* declares a nested pydantic model ``Params`` (``extra="forbid"``, units in every field's
  description) -- its constructor only stores a validated instance of it,
* does its heavy work (parsing, building models) in ``setup()``, once,
* declares what it can do through ``tags()`` (read by ``baseloc_core.testing`` to choose
  the contract checks that apply).

Plugins are registered as entry points of the group in ``group``; see
``baseloc_core.registry``. Frames and units are described in ``baseloc_core.types``.
"""

from __future__ import annotations

import abc
import concurrent.futures
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

from baseloc_core.environment import Environment, Footprint
from baseloc_core.types import (
    BasePose,
    BoolArray,
    FloatArray,
    IKSolutions,
    IKTargets,
    OptimizationResult,
    RobotGeometry,
    TaskCells,
    TaskPath,
    UrdfDescription,
    continuous_joints,
)


class NoParams(BaseModel):
    """Params model of a plugin that takes no parameters."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class Plugin(abc.ABC):
    """Common base of every plugin.

    Subclasses set ``name`` and ``Params`` and may override ``setup`` and ``tags``.
    ``baseloc_core.load_plugin`` validates the class, constructs it with validated params
    and calls ``setup()`` before handing it out.
    """

    #: Entry-point group of the plugin kind (set by each interface).
    group: ClassVar[str]
    #: Name under which the plugin is registered (set by each plugin).
    name: ClassVar[str]
    #: Pydantic model of the plugin's parameters (set by each plugin).
    Params: ClassVar[type[BaseModel]] = NoParams
    #: Contract checks known to fail, ``{check_name: reason}`` (see baseloc_core.testing).
    contract_xfail: ClassVar[dict[str, str]] = {}

    def __init__(self, params: BaseModel | dict[str, Any] | None = None) -> None:
        """Store validated parameters; nothing else happens here.

        Parameters
        ----------
        params:
            An instance of ``Params``, a mapping validated against it, or ``None`` for
            the defaults.
        """
        if params is None:
            params = {}
        if not isinstance(params, self.Params):
            params = self.Params.model_validate(params)
        self.params = params
        self._is_setup = False

    @classmethod
    def example_params(cls) -> dict[str, Any]:
        """Params that make a usable instance, for the contract tests and documentation.

        The default is ``{}`` (every field has a default); override when it does not.
        """
        return {}

    def setup(self) -> None:
        """Do the heavy, one-time preparation (idempotent). The default does nothing."""
        self._is_setup = True

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r})"


# --------------------------------------------------------------------------- kinematics


@dataclass(frozen=True)
class KinematicTags:
    """What a kinematic model can do.

    Attributes
    ----------
    supports_orientation:
        ``solve_ik`` honours ``IKTargets.rotations`` (pose tasks).
    exact_ik:
        ``solve_ik`` returns every solution by construction (closed form); numerical models
        set this False and find solutions by multi-start search.
    accepts_seeds:
        ``solve_ik`` uses warm-start seeds (numerical continuation), keeping each seeded
        branch in its slot.
    singularity_sign:
        ``singularity_sign`` is implemented.
    exports_urdf:
        ``urdf`` is implemented.
    """

    supports_orientation: bool = False
    exact_ik: bool = True
    accepts_seeds: bool = False
    singularity_sign: bool = False
    exports_urdf: bool = False


class KinematicModel(Plugin):
    """Kinematics of the arm mounted on the mobile base.

    All poses and positions are in the arm base frame A (see ``baseloc_core.types``);
    joint vectors are in radians. Batched methods accept ``(m, dof)`` arrays.
    """

    group: ClassVar[str] = "baseloc.kinematic_models"

    def tags(self) -> KinematicTags:
        """Capability flags of this model (may depend on its params)."""
        return KinematicTags()

    @property
    @abc.abstractmethod
    def dof(self) -> int:
        """Number of joints."""

    @property
    @abc.abstractmethod
    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        """``(lower, upper)`` joint limits, each ``(dof,)``, radians.

        A joint whose range spans a full turn (``upper - lower >= 2 pi``) is compared
        modulo 2 pi and unwrapped along joint paths. Whether its limits are real is
        ``continuous_joints``: a continuous joint turns without stops (its joint path may
        leave ``[lower, upper]``); otherwise (e.g. a UR joint limited to +-2 pi) the
        motion check shifts each stage's path by whole turns into the limits and cuts it
        where it cannot fit. Narrower ranges are hard limits.
        """

    @property
    def continuous_joints(self) -> BoolArray:
        """``(dof,)`` True for joints without stops. Default: the joints whose range spans
        a full turn (``baseloc_core.types.continuous_joints``); models that know their
        joint types (a URDF's ``continuous`` versus ``revolute``) override it."""
        lower, upper = self.joint_limits
        return continuous_joints(lower, upper)

    @property
    @abc.abstractmethod
    def max_solutions(self) -> int:
        """``k``: the number of solution slots ``solve_ik`` returns per target."""

    @property
    @abc.abstractmethod
    def reach_m(self) -> float:
        """An upper bound of the tool point's distance from the origin of A, metres.

        Targets farther than this are never reachable; the framework culls them before
        calling ``solve_ik``.
        """

    @property
    def extent_m(self) -> float | None:
        """An upper bound of the distance from the origin of A of every point of every
        shape of ``geometry()``, metres, or ``None`` when the model cannot bound it.

        Collision backends may skip obstacles farther than this from the arm base.
        """
        return None

    @property
    @abc.abstractmethod
    def mount(self) -> FloatArray:
        """``(4, 4)`` placement of the arm base frame A in the mobile-base frame M."""

    @property
    def task_mode(self) -> Literal["position", "pose"]:
        """``"position"``: targets are tool points; ``"pose"``: points and orientations."""
        return "position"

    @abc.abstractmethod
    def solve_ik(
        self, targets: IKTargets | FloatArray, seeds: FloatArray | None = None
    ) -> IKSolutions:
        """Every inverse-kinematics solution of every target.

        Parameters
        ----------
        targets:
            ``n`` targets in the arm base frame. ``targets.rotations`` is given when
            ``task_mode == "pose"``. When ``targets.path_ordered`` is True consecutive
            targets are neighbours on a continuous path. A plain ``(n, 3)`` array is ``n``
            position targets (tool points, metres); implementations accept both through
            ``IKTargets.of(targets)``.
        seeds:
            Optional ``(n, s, dof)`` joint vectors near which solutions are expected (for
            instance the solutions found at a nearby base pose); NaN rows are ignored.
            Models whose ``tags().accepts_seeds`` is False ignore them; the others keep
            branches in their slots: a solution reached from seed column ``j <
            max_solutions`` is returned in slot ``j`` (so a seed that is already a
            solution comes back where it was).

        Returns
        -------
        IKSolutions
            ``q`` of shape ``(n, max_solutions, dof)`` and ``valid`` of shape
            ``(n, max_solutions)``: valid entries are true solutions (the tool point is
            reproduced by ``forward`` to 1e-9 m for exact models, 1e-6 m otherwise) within
            the joint limits, pairwise distinct modulo 2 pi.
        """

    @abc.abstractmethod
    def forward(self, q: FloatArray) -> FloatArray:
        """Tool poses ``(m, 4, 4)`` in frame A for joint vectors ``q`` of shape ``(m, dof)``."""

    @abc.abstractmethod
    def link_frames(self, q: FloatArray) -> FloatArray:
        """Placements ``(m, F, 4, 4)`` in frame A of the frames that carry link shapes."""

    @abc.abstractmethod
    def geometry(self) -> RobotGeometry:
        """Collision shapes of the arm, attached to the frames of ``link_frames``."""

    def singularity_sign(self, q: FloatArray) -> np.ndarray:
        """Sign (-1, 0, +1) of the task Jacobian determinant, ``(m,)`` int8.

        A change of sign between two configurations means a singularity lies between
        them. It is *not* a posture label: on cuspidal arms one IK solution branch can
        pass into another without meeting a singularity.
        """
        raise NotImplementedError(f"{self.name} does not report a singularity sign")

    def urdf(self) -> UrdfDescription:
        """The model as URDF (for collision backends that build their own model)."""
        raise NotImplementedError(f"{self.name} cannot describe itself as URDF")


# ---------------------------------------------------------------------------- collision


@dataclass(frozen=True)
class CollisionTags:
    """What a collision backend can do.

    Attributes
    ----------
    obstacle_kinds:
        Obstacle ``kind`` values of the environment spec it handles.
    link_shape_kinds:
        ``ShapeKind`` values of robot link shapes it handles.
    exact:
        Results agree with an exact narrow phase up to numerical tolerance; False when the
        backend is conservative (may report collisions that are not there, never misses
        one).
    needs_urdf:
        ``prepare`` requires a kinematic model with ``tags().exports_urdf``.
    """

    obstacle_kinds: frozenset[str] = frozenset({"box", "cylinder", "sphere", "capsule"})
    link_shape_kinds: frozenset[str] = frozenset({"capsule", "sphere"})
    exact: bool = True
    needs_urdf: bool = False


class CollisionBackend(Plugin):
    """Collision checking of the robot (arm and mobile base) against the environment."""

    group: ClassVar[str] = "baseloc.collision_backends"

    def tags(self) -> CollisionTags:
        """Capability flags of this backend."""
        return CollisionTags()

    @abc.abstractmethod
    def prepare(
        self, robot: KinematicModel, footprint: Footprint, environment: Environment
    ) -> None:
        """Build the collision world once, before any query.

        Parameters
        ----------
        robot:
            A set-up kinematic model (its ``geometry``, ``link_frames`` and ``mount``).
        footprint:
            The mobile base body.
        environment:
            Obstacles (world frame) and whether the floor is an obstacle.

        Raises
        ------
        baseloc_core.errors.ConfigError
            When an obstacle kind or link shape kind is not supported, naming it.
        """

    @abc.abstractmethod
    def in_collision(self, q: FloatArray, base: BasePose) -> BoolArray:
        """Whether each arm configuration collides, with the base at ``base``.

        Checks the arm's link shapes against every obstacle, against the floor (when the
        environment says so), against the mobile base body (except the shapes standing on
        it), and the model's self-collision pairs.

        Parameters
        ----------
        q:
            ``(m, dof)`` joint vectors, radians.
        base:
            Base pose, world frame.

        Returns
        -------
        numpy.ndarray
            ``(m,)`` bool, True where configuration ``i`` is in collision.
        """

    @abc.abstractmethod
    def footprint_free(self, base: BasePose) -> bool:
        """Whether the mobile base body at ``base`` is clear of every obstacle."""


# ------------------------------------------------------------------------------ encoders


@dataclass(frozen=True)
class EncoderTags:
    """What a space encoder produces.

    Attributes
    ----------
    unique_codes:
        No two cells share a Morton code.
    contiguous:
        Consecutive cells' t-ranges meet exactly (``t_hi[i] == t_lo[i+1]``).
    """

    unique_codes: bool = True
    contiguous: bool = True


class SpaceEncoder(Plugin):
    """Turns a continuous task path into an ordered set of cells (paper section 2.1)."""

    group: ClassVar[str] = "baseloc.space_encoders"

    def tags(self) -> EncoderTags:
        """Capability flags of this encoder."""
        return EncoderTags()

    @abc.abstractmethod
    def encode(self, path: TaskPath) -> TaskCells:
        """Encode ``path`` (world frame, metres) as cells ordered by arc length.

        Returns
        -------
        TaskCells
            Cells whose t-ranges start at 0, end at ``path.length`` and are ordered;
            representative points lie on the path inside their cells; ``adjacency`` lists
            the face-neighbour pairs. Raises ``baseloc_core.errors.ConfigError`` when the
            path cannot be encoded at the requested resolution, saying why.
        """


# ---------------------------------------------------------------------------- optimizers


@dataclass(frozen=True)
class OptimizerTags:
    """What a stage optimizer does.

    Attributes
    ----------
    uses_x0:
        Starting points are used (local searches); global searches may ignore them.
    stochastic:
        Uses the seed (results still depend only on the seed).
    """

    uses_x0: bool = True
    stochastic: bool = False


Objective = Callable[[FloatArray], float]


class StageOptimizer(Plugin):
    """Maximises a single-stage cost over base poses (paper eq. 2 or eq. 13)."""

    group: ClassVar[str] = "baseloc.stage_optimizers"

    def tags(self) -> OptimizerTags:
        """Capability flags of this optimizer."""
        return OptimizerTags()

    @abc.abstractmethod
    def maximize(
        self,
        objective: Objective,
        bounds: FloatArray,
        x0: Sequence[FloatArray],
        budget: int,
        seed: int,
    ) -> OptimizationResult:
        """Find ``x`` within ``bounds`` maximising ``objective(x)``.

        Parameters
        ----------
        objective:
            Maps a ``(d,)`` point to a float (``-inf`` marks an infeasible point).
        bounds:
            ``(d, 2)`` lower and upper bounds; every evaluated point lies within them.
        x0:
            Starting points (each ``(d,)``), best first; at least one.
        budget:
            Maximum number of objective evaluations (>= 1); never exceeded.
        seed:
            Seed of any randomness. Same inputs and seed give the same result.

        Returns
        -------
        OptimizationResult
            The best point evaluated, with its value, the evaluation count, the status and
            the best-so-far history.
        """


# ----------------------------------------------------------------------------- executors


@dataclass(frozen=True)
class ExecutorTags:
    """Where an executor runs jobs.

    Attributes
    ----------
    parallel:
        Jobs may run at the same time (False: one after the other, in the caller).
    separate_processes:
        Jobs run in other processes, so arguments and results are pickled.
    multi_machine:
        Jobs may run on other machines.
    """

    parallel: bool = False
    separate_processes: bool = False
    multi_machine: bool = False


class ExecutorFactory(Plugin):
    """Creates the ``concurrent.futures.Executor`` that runs independent jobs.

    Jobs are module-level functions with picklable arguments, so that process pools and
    Dask clusters can run them.
    """

    group: ClassVar[str] = "baseloc.executors"

    def tags(self) -> ExecutorTags:
        """Capability flags of this executor."""
        return ExecutorTags()

    @abc.abstractmethod
    def create(self) -> concurrent.futures.Executor:
        """A new executor; the caller shuts it down (use it as a context manager)."""


INTERFACES: dict[str, type[Plugin]] = {
    cls.group: cls
    for cls in (KinematicModel, CollisionBackend, SpaceEncoder, StageOptimizer, ExecutorFactory)
}
"""Every entry-point group and the interface its plugins implement."""
