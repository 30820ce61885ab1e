"""The ``coal`` collision backend: the robot's URDF collision geometry against any obstacle.

The robot and its world are one Pinocchio model, checked by Coal (formerly HPP-FCL) in
batches of configurations through Pinocchio's broad-phase pool, so that no Python loop
runs per configuration or per pair.

World model
-----------
``universe -> baseloc_base`` (a planar joint: the mobile base's x, y, yaw on the floor;
configuration ``x, y, cos yaw, sin yaw``) ``-> baseloc_mount`` (a frame at
``robot.mount``, M -> A) ``->`` the arm of ``robot.urdf()``, appended with
``pinocchio.appendModel`` together with its COLLISION geometry model. Attached to the
planar joint: the footprint box (``Footprint``: length x width x height, centred on the
base pose, bottom on the floor) and, when ``environment.floor_collision``, the floor (see
below). Attached to the universe, at their world placements: the obstacles
(``_coal_shapes``).

Collision pairs: every arm geometry against every obstacle and the floor; every arm
geometry except those of the arm's root link (rigidly fixed to A, standing on the base)
against the footprint; the self-collision pairs of ``_coal_robot`` (all pairs of
geometries on different moving bodies minus the SRDF's ``disable_collisions``, or minus
adjacent bodies when the model gives no SRDF).

Exactness
---------
Coal's narrow phase is exact for its primitives (boxes, cylinders, spheres, capsules) and
for triangle meshes, up to its GJK/EPA tolerance (1e-6 relative) near contact: a pair
collides when its distance is below ``margin_m`` (touching counts at ``margin_m = 0``).
Meshes are triangle soups: a geometry wholly inside a closed mesh without touching a
triangle is not reported. Point clouds are OcTrees: every leaf of edge ``resolution_m``
(world-axis aligned) holding a point is an occupied box. The floor ``z <= 0`` is a box
attached under the base whose top face is the floor, reaching farther (sideways and
down) than any point of the arm can be from the base, so within the arm's reach it is
the half-space exactly (a Coal ``Halfspace`` has an infinite bounding box, which the
broad phase cannot cull, and a triangle mesh against it tests every triangle).

Batching and culling
--------------------
``in_collision`` turns the joint vectors into a ``(nq, m)`` configuration matrix and
runs ``pinocchio.computeCollisionsInParallel`` on a
``BroadPhaseManagerPool_DynamicAABBTreeCollisionManager`` (a dynamic AABB tree per
configuration, so only pairs whose bounding boxes meet reach the narrow phase), stopping
at the first collision of each configuration. Per base pose, obstacles whose bounding
ball is farther from the arm base origin than the arm's extent (a rigorous bound of the
distance of any arm geometry from A, see ``_coal_robot``) plus ``margin_m`` cannot be hit
and are left out of the pool's geometry model altogether (Pinocchio's broad phase walks
every collision pair of its model per configuration, even of disabled geometries); the
pool for the last set of obstacles in reach is kept for the next call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import coal
import numpy as np
import pinocchio as pin
from pydantic import BaseModel, ConfigDict, Field

from baseloc_core.environment import Environment, Footprint
from baseloc_core.errors import ConfigError
from baseloc_core.interfaces import CollisionBackend, CollisionTags, KinematicModel
from baseloc_core.types import BasePose, BoolArray, FloatArray, IntArray, make_transform
from baseloc_plugins.collision._coal_robot import load_arm
from baseloc_plugins.collision._coal_shapes import PlacedGeometry, obstacle_geometries, place

_BASE_JOINT = "baseloc_base"
_MOUNT_FRAME = "baseloc_mount"
_CULL_SLACK_M = 1e-6
"""Added to the culling distance so that rounding cannot drop an obstacle that touches."""
_FLOOR_SLACK_M = 1.0
"""How much farther than the arm's extent the floor box reaches, metres."""


@dataclass(frozen=True)
class _World:
    """The prepared collision world (see the module docstring).

    ``neutral``: the world configuration of joints not in ``joint_names``
    (``_rest_configuration``). ``single_rows``/``single_cols``: rows of the world
    configuration and columns of the model's ``q`` of the one-coordinate joints (revolute,
    prismatic); ``circle_rows``/``circle_cols``: the same for continuous joints, stored as
    ``cos, sin`` in rows ``r, r + 1``. ``robot_geometry``: the geometry model without
    obstacles (arm, footprint, floor, their pairs); ``arm_ids``: its arm geometries;
    ``obstacle_objects``: the obstacles as Pinocchio geometry objects on the universe.
    """

    model: Any
    robot_geometry: Any
    arm_ids: list[int]
    obstacle_objects: list[Any]
    neutral: FloatArray
    dof: int
    single_rows: IntArray
    single_cols: IntArray
    circle_rows: IntArray
    circle_cols: IntArray
    mount: FloatArray
    extent_m: float
    obstacles: list[PlacedGeometry]
    obstacle_centres: FloatArray
    obstacle_radii: FloatArray
    footprint: PlacedGeometry


class CoalBackend(CollisionBackend):
    """Exact collision checks of the robot's URDF collision geometry (meshes, boxes,
    cylinders, spheres, capsules) against boxes, cylinders, spheres, capsules, meshes and
    point clouds (OctoMaps), the floor and the base footprint, with Coal and Pinocchio.

    Needs a kinematic model that exports URDF (``analytic_3r``, ``pinocchio``). The
    module docstring describes the world model, the collision pairs, exactness and
    culling.
    """

    name: ClassVar[str] = "coal"

    class Params(BaseModel):
        """Parameters of the ``coal`` backend."""

        model_config = ConfigDict(extra="forbid", frozen=True)

        margin_m: float = Field(
            0.0,
            ge=0.0,
            description="Security margin around the arm's collision geometries, metres: a "
            "geometry collides with an obstacle, the floor, the base footprint or another "
            "link when closer than this. Default 0 (only contact counts).",
        )
        num_threads: int = Field(
            1,
            ge=1,
            description="OpenMP threads over the configurations of one in_collision call "
            "(count). Default 1: one core, and the results do not depend on it.",
        )

    params: Params

    def tags(self) -> CollisionTags:
        """URDF geometry of any kind; every obstacle kind (point clouds when Coal has
        OctoMap); exact; needs a URDF."""
        kinds = {"box", "cylinder", "sphere", "capsule", "mesh"}
        if coal.WITH_OCTOMAP:
            kinds.add("point_cloud")
        return CollisionTags(
            obstacle_kinds=frozenset(kinds),
            link_shape_kinds=frozenset({"capsule", "sphere", "box", "cylinder", "mesh"}),
            exact=True,
            needs_urdf=True,
        )

    # ------------------------------------------------------------------------- prepare

    def prepare(
        self, robot: KinematicModel, footprint: Footprint, environment: Environment
    ) -> None:
        """Build the world model, its collision pairs and the obstacle geometries.

        Raises
        ------
        baseloc_core.errors.ConfigError
            When the robot does not export URDF, its URDF, SRDF or meshes cannot be read,
            or a mesh or point-cloud obstacle file is missing or unreadable (naming the
            obstacle and the file).
        """
        if not robot.tags().exports_urdf:
            raise ConfigError(
                f"The coal collision backend needs a kinematic model that exports URDF, "
                f"e.g. analytic_3r or pinocchio; '{robot.name}' does not. Use "
                f"'collision: {{plugin: primitives}}' with it."
            )
        missing = [f for f in ("WITH_COLLISION", "WITH_OPENMP") if not getattr(pin, f, False)]
        if missing:
            raise ConfigError(
                f"The coal collision backend needs Pinocchio built with collision and OpenMP "
                f"support; this one lacks {', '.join(missing)}. Install the PyPI 'pin' or the "
                f"conda-forge 'pinocchio' package."
            )
        desc = robot.urdf()
        if len(desc.joint_names) != robot.dof:
            raise ConfigError(
                f"The URDF description of {robot.name} lists {len(desc.joint_names)} joint "
                f"names for a model of {robot.dof} joints."
            )
        arm = load_arm(desc, robot.name)
        mount = np.asarray(robot.mount, dtype=float)

        base = pin.Model()
        planar = base.addJoint(0, pin.JointModelPlanar(), pin.SE3.Identity(), _BASE_JOINT)
        planar_frame = base.addJointFrame(planar)
        mount_frame = base.addFrame(
            pin.Frame(_MOUNT_FRAME, planar, planar_frame, pin.SE3(mount), pin.FrameType.OP_FRAME)
        )
        model, geometry = pin.appendModel(
            base, arm.model, pin.GeometryModel(), arm.geometry, mount_frame, pin.SE3.Identity()
        )

        arm_objects = arm.geometry.geometryObjects
        arm_ids = [geometry.getGeometryId(obj.name) for obj in arm_objects]
        standing = {arm_ids[i] for i, obj in enumerate(arm_objects) if obj.parentJoint == 0}
        geometry.removeAllCollisionPairs()
        for pair in arm.geometry.collisionPairs:
            geometry.addCollisionPair(pin.CollisionPair(arm_ids[pair.first], arm_ids[pair.second]))

        def attach(item: PlacedGeometry, joint: int, frame: int, with_standing: bool) -> None:
            gid = geometry.addGeometryObject(_geometry_object(item, joint, frame))
            for a in arm_ids:
                if with_standing or a not in standing:
                    geometry.addCollisionPair(pin.CollisionPair(a, gid))

        fp = place(
            "baseloc_footprint", coal.Box(*footprint.size), footprint.box_transform(np.eye(4))
        )
        attach(fp, planar, planar_frame, with_standing=False)
        if environment.floor_collision:
            half = float(np.linalg.norm(mount[:3, 3])) + arm.extent_m
            half += self.params.margin_m + _FLOOR_SLACK_M
            below = make_transform(np.eye(3), [0.0, 0.0, -half])  # top face on z = 0
            floor = place("baseloc_floor", coal.Box(2 * half, 2 * half, 2 * half), below)
            attach(floor, planar, planar_frame, with_standing=True)
        obstacles = obstacle_geometries(environment)

        self._world = _World(
            model=model,
            robot_geometry=geometry,
            arm_ids=arm_ids,
            obstacle_objects=[_geometry_object(ob, 0, 0) for ob in obstacles],
            neutral=_rest_configuration(model),
            dof=robot.dof,
            mount=mount,
            extent_m=arm.extent_m,
            obstacles=obstacles,
            obstacle_centres=np.array([ob.centre for ob in obstacles]).reshape(-1, 3),
            obstacle_radii=np.array([ob.radius for ob in obstacles], dtype=float),
            footprint=fp,
            **_joint_map(model, desc.joint_names, robot.name),
        )
        self._pool: Any = None
        self._pool_key = b""

    def _require(self) -> _World:
        world: _World | None = getattr(self, "_world", None)
        if world is None:
            raise RuntimeError("CoalBackend.prepare must be called before queries")
        return world

    # ---------------------------------------------------------------------- in_collision

    def in_collision(self, q: FloatArray, base: BasePose) -> BoolArray:
        """Whether each arm configuration collides, with the base at ``base``.

        Parameters
        ----------
        q:
            ``(m, dof)`` joint vectors of the kinematic model, radians (metres for
            prismatic joints), in the order of its ``urdf().joint_names``.
        base:
            Base pose, world frame.

        Returns
        -------
        numpy.ndarray
            ``(m,)`` bool, True where configuration ``i`` is in collision.
        """
        world = self._require()
        q = np.asarray(q, dtype=float)
        if q.ndim != 2 or q.shape[1] != world.dof:
            raise ValueError(f"q must have shape (m, {world.dof}), got {q.shape}")
        if q.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        pool = self._pool_at(world, base)
        batch = self._configurations(world, q, base)
        hit = pin.computeCollisionsInParallel(self.params.num_threads, pool, batch, True)
        return np.asarray(hit, dtype=bool).reshape(q.shape[0])

    @staticmethod
    def _configurations(world: _World, q: FloatArray, base: BasePose) -> FloatArray:
        """The ``(nq, m)`` world configurations (column-major) of ``q`` at ``base``."""
        batch = np.empty((world.neutral.size, q.shape[0]), order="F")
        batch[:] = world.neutral[:, None]
        batch[:4] = np.array([base.x, base.y, np.cos(base.yaw), np.sin(base.yaw)])[:, None]
        batch[world.single_rows] = q[:, world.single_cols].T
        angles = q[:, world.circle_cols].T
        batch[world.circle_rows] = np.cos(angles)
        batch[world.circle_rows + 1] = np.sin(angles)
        return batch

    def _pool_at(self, world: _World, base: BasePose) -> Any:
        """The broad-phase pool holding the obstacles within reach of the arm at ``base``."""
        origin = (base.transform() @ world.mount)[:3, 3]
        gap = np.linalg.norm(world.obstacle_centres - origin, axis=1) - world.obstacle_radii
        reach = world.extent_m + self.params.margin_m + _CULL_SLACK_M
        in_reach = gap <= reach
        key = in_reach.tobytes()
        if self._pool is None or key != self._pool_key:
            geometry = world.robot_geometry.copy()
            for i in np.flatnonzero(in_reach):
                gid = geometry.addGeometryObject(world.obstacle_objects[int(i)])
                for a in world.arm_ids:
                    geometry.addCollisionPair(pin.CollisionPair(a, gid))
            pool = pin.BroadPhaseManagerPool_DynamicAABBTreeCollisionManager(
                world.model, geometry, self.params.num_threads
            )
            if self.params.margin_m > 0:
                margins = np.full((geometry.ngeoms, geometry.ngeoms), self.params.margin_m)
                for data in pool.getGeometryDatas():
                    data.setSecurityMargins(geometry, margins, True, True)
            self._pool, self._pool_key = pool, key
        return self._pool

    # --------------------------------------------------------------------- footprint

    def footprint_free(self, base: BasePose) -> bool:
        """Whether the mobile base body at ``base`` is clear of every obstacle.

        The body is the footprint box (standing on the floor, centred on and yawed with
        the base pose); touching an obstacle counts as a collision; no margin (it is the
        body itself). Exact as ``in_collision``.
        """
        world = self._require()
        fp = world.footprint
        world_from_base = base.transform()
        box = world_from_base @ fp.placement
        centre = world_from_base[:3, :3] @ fp.centre + world_from_base[:3, 3]
        near = np.linalg.norm(world.obstacle_centres - centre, axis=1)
        near -= world.obstacle_radii + fp.radius + _CULL_SLACK_M
        box_tf = coal.Transform3s(box[:3, :3], box[:3, 3])
        request = coal.CollisionRequest()
        for i in np.flatnonzero(near <= 0.0):
            ob = world.obstacles[int(i)]
            result = coal.CollisionResult()
            tf = coal.Transform3s(ob.placement[:3, :3], ob.placement[:3, 3])
            if coal.collide(fp.geometry, box_tf, ob.geometry, tf, request, result):
                return False
        return True


def _rest_configuration(model: Any) -> FloatArray:
    """Pinocchio's neutral configuration with one-coordinate joints moved into their limits.

    Joints of the URDF that the kinematic model does not list in ``joint_names`` keep
    these values: zero, or the nearest limit when zero lies outside the limits (how
    the ``pinocchio`` kinematic model locks them).
    """
    rest = np.asarray(pin.neutral(model), dtype=float)
    for joint in model.joints[2:]:  # the arm's joints, after the universe and the base
        if joint.nq == 1:
            i = joint.idx_q
            rest[i] = np.clip(rest[i], model.lowerPositionLimit[i], model.upperPositionLimit[i])
    return rest


def _geometry_object(item: PlacedGeometry, joint: int, frame: int) -> Any:
    return pin.GeometryObject(item.name, joint, frame, pin.SE3(item.placement), item.geometry)


def _joint_map(model: Any, joint_names: tuple[str, ...], robot_name: str) -> dict[str, IntArray]:
    """Where each joint of the model's ``q`` goes in the world configuration vector."""
    single_rows, single_cols, circle_rows, circle_cols = [], [], [], []
    for col, name in enumerate(joint_names):
        joint = model.joints[model.getJointId(name)]
        if joint.nq == 1:
            single_rows.append(joint.idx_q)
            single_cols.append(col)
        elif joint.nq == 2 and joint.nv == 1:
            circle_rows.append(joint.idx_q)
            circle_cols.append(col)
        else:
            raise ConfigError(
                f"The joint '{name}' of {robot_name} has {joint.nq} configuration "
                f"coordinates; the coal backend maps one-angle joints only."
            )

    def ints(values: list[int]) -> IntArray:
        return np.array(values, dtype=np.int64)

    return {
        "single_rows": ints(single_rows),
        "single_cols": ints(single_cols),
        "circle_rows": ints(circle_rows),
        "circle_cols": ints(circle_cols),
    }
