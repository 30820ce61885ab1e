"""The ``coal`` collision backend: the robot's URDF collision geometry against any obstacle.

The robot and its world are one Pinocchio model, checked by Coal (formerly HPP-FCL) in
batches of configurations through a Pinocchio geometry pool, after a numpy prefilter that
clears most pairs, so that no Python loop runs per configuration or per pair.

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
against the footprint; the self-collision pairs of ``_coal_robot`` (those of the
``pinocchio`` kinematic model: every pair of geometries on different rigid bodies, but
for links a URDF joint connects and the SRDF's ``disable_collisions``).

Exactness
---------
Coal's narrow phase is exact for its primitives (boxes, cylinders, spheres, capsules) and
for triangle meshes, up to its GJK/EPA tolerance (1e-6 relative) near contact: a pair
collides when its distance is below ``margin_m`` (touching counts at ``margin_m = 0``).
With the requests Pinocchio makes (no contact points, a cached GJK guess), Coal can miss
a mesh vertex that enters an obstacle by less than about 0.1 mm. Meshes are triangle
soups, in OBB hierarchies (``_coal_shapes.collision_mesh``): a geometry wholly inside a
closed mesh without touching a triangle is not reported. Point clouds are OcTrees: every
leaf of edge ``resolution_m`` (world-axis aligned) holding a point is an occupied box.
The floor ``z <= 0`` is a box attached under the base whose top face is the floor,
reaching farther (sideways and down) than any point of the arm can be from the base, so
within the arm's reach it is the half-space exactly (a triangle mesh against a Coal
``Halfspace`` tests every triangle).

Batching, prefilter and culling
-------------------------------
Per base pose, obstacles whose bounding ball is farther from the arm base origin than the
arm's extent (a rigorous bound of the distance of any arm geometry from A, see
``_coal_robot``) plus ``margin_m`` cannot be hit and are left out of the geometry model
altogether; the ``pinocchio.GeometryPool`` of the last set of obstacles in reach is kept
for the next call. ``in_collision`` then clears in numpy, from the kinematic model's
``link_frames`` of the whole batch, every (configuration, pair) that is free for sure
(``_coal_prefilter``: spheres holding each arm geometry, boxes holding the obstacles, the
floor and the footprint, all compared with ``margin_m`` plus ``_CULL_SLACK_M``; at
``prepare`` each geometry is matched to the link frame it moves with, from Pinocchio's
placements of the world model at sample configurations). A configuration with no pair
left is free. The others are grouped by their set of pairs left, and each group runs
``pinocchio.computeCollisionsInParallel`` with only those pairs active, stopping at the
first collision of each configuration (obstacle pairs before self pairs, the links
nearest the tool first, where collisions are most frequent). So only Coal reports
collisions, and a configuration's answer is Coal's on every pair that could collide (the
tests compare it with Pinocchio's broad phase over every pair). A broad phase is not
needed: updating its tree cost more per configuration than the narrow phase of the pairs
the prefilter leaves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import coal
import numpy as np
import pinocchio as pin
from pydantic import BaseModel, ConfigDict, Field

from baseloc_core.environment import Environment, Footprint
from baseloc_core.errors import ConfigError
from baseloc_core.interfaces import CollisionBackend, CollisionTags, KinematicModel
from baseloc_core.types import BasePose, BoolArray, FloatArray, IntArray, make_transform
from baseloc_plugins.collision._coal_prefilter import (
    ArmSpheres,
    Boxes,
    sphere_centres,
    undecided,
)
from baseloc_plugins.collision._coal_robot import load_arm
from baseloc_plugins.collision._coal_shapes import PlacedGeometry, obstacle_geometries, place
from baseloc_plugins.collision._coal_spheres import sphere_cover

_BASE_JOINT = "baseloc_base"
_MOUNT_FRAME = "baseloc_mount"
_CULL_SLACK_M = 1e-6
"""Added to culling and prefilter distances so that rounding and Coal's tolerance cannot
clear a pair that touches."""
_FLOOR_SLACK_M = 1.0
"""How much farther than the arm's extent the floor box reaches, metres."""
_SPHERES = 4
"""Spheres per arm geometry in the prefilter."""
_SAMPLES = 8
"""Configurations at which arm geometries are matched to link frames."""
_FRAME_TOLERANCE = 1e-9
"""Largest spread of a geometry's placement in its link frame over the samples (entries of
the 4 x 4 transform, metres for the translation)."""


@dataclass(frozen=True)
class _World:
    """The prepared collision world (see the module docstring).

    ``neutral``: the world configuration of joints not in ``joint_names``
    (``_rest_configuration``). ``single_rows``/``single_cols``: rows of the world
    configuration and columns of the model's ``q`` of the one-coordinate joints (revolute,
    prismatic); ``circle_rows``/``circle_cols``: the same for continuous joints, stored as
    ``cos, sin`` in rows ``r, r + 1``. ``robot_geometry``: the geometry model without
    obstacles (arm, then the ``fixed_ids`` bodies on the base: the floor if any, the
    footprint; their pairs); ``arm_ids``: its arm geometries, whose pairs ``self_pairs``
    index; ``standing``: the arm geometries on the arm's root link (not paired with the
    footprint). ``spheres``: the prefilter's covers of the arm geometries; ``fixed_boxes``:
    boxes in A holding the ``fixed_ids`` bodies; ``obstacle_boxes``: boxes in the world
    holding the obstacles, and ``obstacle_objects`` the obstacles as Pinocchio geometry
    objects on the universe.
    """

    model: Any
    robot_geometry: Any
    robot: KinematicModel
    spheres: ArmSpheres
    arm_ids: list[int]
    self_pairs: IntArray
    standing: BoolArray
    fixed_ids: list[int]
    fixed_boxes: Boxes
    obstacle_objects: list[Any]
    obstacle_boxes: Boxes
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


@dataclass(frozen=True)
class _Pool:
    """The geometry pool of one set of obstacles in reach (``key``: the in-reach mask as
    bytes; ``obstacles``: their indices), and how its pairs map to the prefilter's:
    ``paired`` ``(g, b)`` over the prefilter's boxes (those obstacles, then the fixed
    bodies); ``columns``: for each pair of the pool, its row in the prefilter's answers
    stacked ``(g * b + p, m)`` (box pairs geometry by geometry, then self pairs)."""

    pool: Any
    key: bytes
    obstacles: IntArray
    paired: BoolArray
    columns: IntArray


class CoalBackend(CollisionBackend):
    """Exact collision checks of the robot's URDF collision geometry (meshes, boxes,
    cylinders, spheres, capsules) against boxes, cylinders, spheres, capsules, meshes and
    point clouds (OctoMaps), the floor and the base footprint, with Coal and Pinocchio.

    Needs a kinematic model that exports URDF (``analytic_3r``, ``pinocchio``). The
    module docstring describes the world model, the collision pairs, exactness,
    the prefilter and culling.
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
        """Build the world model, its collision pairs, the obstacle geometries and the
        prefilter's spheres and boxes.

        Raises
        ------
        baseloc_core.errors.ConfigError
            When the robot does not export URDF, its URDF, SRDF or meshes cannot be read,
            a joint of its URDF has the name of the backend's base joint, a collision
            geometry of the URDF moves with none of the model's ``link_frames``, or a mesh
            or point-cloud obstacle file is missing or unreadable (naming the obstacle and
            the file).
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
        try:
            model, geometry = pin.appendModel(
                base, arm.model, pin.GeometryModel(), arm.geometry, mount_frame, pin.SE3.Identity()
            )
        except ValueError as err:  # a joint named like the base joint
            reason = str(err).rstrip(".")
            raise ConfigError(
                f"The coal collision backend cannot attach the {robot.name} URDF to the mobile "
                f"base ({reason}); the backend's own joint is named '{_BASE_JOINT}': rename "
                f"the joint of the URDF so named."
            ) from err
        arm_objects = arm.geometry.geometryObjects
        arm_ids = [geometry.getGeometryId(obj.name) for obj in arm_objects]
        standing = np.array([obj.parentJoint == 0 for obj in arm_objects], dtype=bool)
        self_pairs = np.array(
            [(p.first, p.second) for p in arm.geometry.collisionPairs], dtype=np.int64
        ).reshape(-1, 2)
        geometry.removeAllCollisionPairs()
        for first, second in self_pairs:
            geometry.addCollisionPair(pin.CollisionPair(arm_ids[first], arm_ids[second]))

        fixed = []
        if environment.floor_collision:
            half = float(np.linalg.norm(mount[:3, 3])) + arm.extent_m
            half += self.params.margin_m + _FLOOR_SLACK_M
            below = make_transform(np.eye(3), [0.0, 0.0, -half])  # top face on z = 0
            fixed.append(place("baseloc_floor", coal.Box(2 * half, 2 * half, 2 * half), below))
        fp = place(
            "baseloc_footprint", coal.Box(*footprint.size), footprint.box_transform(np.eye(4))
        )
        fixed.append(fp)  # last: the prefilter's boxes end with it
        fixed_ids = []
        for item in fixed:
            gid = geometry.addGeometryObject(_geometry_object(item, planar, planar_frame))
            for a, on_root in zip(arm_ids, standing, strict=True):
                if item is not fp or not on_root:
                    geometry.addCollisionPair(pin.CollisionPair(a, gid))
            fixed_ids.append(gid)
        obstacles = obstacle_geometries(environment)
        a_from_m = np.linalg.inv(mount)
        world = _World(
            model=model,
            robot_geometry=geometry,
            robot=robot,
            spheres=ArmSpheres.of([], []),
            arm_ids=arm_ids,
            self_pairs=self_pairs,
            standing=standing,
            fixed_ids=fixed_ids,
            fixed_boxes=_boxes(fixed).moved(a_from_m),
            obstacle_objects=[_geometry_object(ob, 0, 0) for ob in obstacles],
            obstacle_boxes=_boxes(obstacles),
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
        self._world = replace(world, spheres=_arm_spheres(world))
        self._pool: _Pool | None = None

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
        hit = np.zeros(q.shape[0], dtype=bool)
        if q.shape[0] == 0:
            return hit
        pool = self._pool_at(world, base)
        a_from_world = np.asarray(np.linalg.inv(base.transform() @ world.mount), dtype=float)
        boxes = world.obstacle_boxes[pool.obstacles].moved(a_from_world) + world.fixed_boxes
        box_open, self_open = undecided(
            world.spheres,
            sphere_centres(world.spheres, world.robot.link_frames, q),
            boxes,
            pool.paired,
            world.self_pairs,
            self.params.margin_m + _CULL_SLACK_M,
        )
        m = q.shape[0]
        open_pairs = np.vstack([box_open.reshape(-1, m), self_open.reshape(-1, m)])[pool.columns]
        rows = np.flatnonzero(open_pairs.any(axis=0))
        if rows.size:
            hit[rows] = self._collide(world, pool, q[rows], base, open_pairs[:, rows])
        return hit

    def _collide(
        self, world: _World, pool: _Pool, q: FloatArray, base: BasePose, open_pairs: BoolArray
    ) -> BoolArray:
        """Coal's answer for configurations ``q`` with only their ``open_pairs`` ``(pairs,
        m)`` active, one pool run per distinct set of open pairs."""
        columns = np.flatnonzero(open_pairs.any(axis=1))
        words = np.zeros(((len(columns) + 63) // 64, q.shape[0]), dtype=np.uint64)
        for k, column in enumerate(columns):
            words[k // 64] |= open_pairs[column].astype(np.uint64) << np.uint64(k % 64)
        order = np.lexsort(words)
        ordered = words[:, order]
        ends = np.flatnonzero(np.any(ordered[:, 1:] != ordered[:, :-1], axis=0)) + 1
        ends = np.append(ends, len(order))
        batch = self._configurations(world, q[order], base)
        datas = pool.pool.getGeometryDatas()
        hit = np.empty(len(order), dtype=bool)
        start = 0
        for end in ends.tolist():
            active = columns[open_pairs[columns, order[start]]]
            for data in datas:
                data.deactivateAllCollisionPairs()
                for pair in active:
                    data.activateCollisionPair(int(pair))
            hit[start:end] = pin.computeCollisionsInParallel(
                self.params.num_threads, pool.pool, batch[:, start:end], True
            )
            start = end
        out = np.empty_like(hit)
        out[order] = hit
        return out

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

    def _pool_at(self, world: _World, base: BasePose) -> _Pool:
        """The geometry pool holding the obstacles within reach of the arm at ``base``."""
        origin = (base.transform() @ world.mount)[:3, 3]
        gap = np.linalg.norm(world.obstacle_centres - origin, axis=1) - world.obstacle_radii
        reach = world.extent_m + self.params.margin_m + _CULL_SLACK_M
        in_reach = gap <= reach
        key = in_reach.tobytes()
        if self._pool is not None and self._pool.key == key:
            return self._pool
        obstacles = np.flatnonzero(in_reach)
        geometry = world.robot_geometry.copy()
        geometry.removeAllCollisionPairs()
        bodies = [geometry.addGeometryObject(world.obstacle_objects[i]) for i in obstacles]
        bodies += world.fixed_ids
        n_geom, n_body = len(world.arm_ids), len(bodies)
        paired = np.ones((n_geom, n_body), dtype=bool)
        paired[world.standing, -1] = False  # the footprint is the last fixed body
        columns: list[int] = []
        for g in reversed(range(n_geom)):  # links near the tool first
            for b in np.flatnonzero(paired[g]):
                geometry.addCollisionPair(pin.CollisionPair(world.arm_ids[g], bodies[b]))
                columns.append(g * n_body + int(b))
        for p, (g, h) in enumerate(world.self_pairs):
            geometry.addCollisionPair(pin.CollisionPair(world.arm_ids[g], world.arm_ids[h]))
            columns.append(n_geom * n_body + p)
        pool = pin.GeometryPool(world.model, geometry, self.params.num_threads)
        if self.params.margin_m > 0:
            margins = np.full((geometry.ngeoms, geometry.ngeoms), self.params.margin_m)
            for data in pool.getGeometryDatas():
                data.setSecurityMargins(geometry, margins, True, True)
        self._pool = _Pool(pool, key, obstacles, paired, np.array(columns, dtype=np.int64))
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


def _arm_spheres(world: _World) -> ArmSpheres:
    """Each arm geometry's sphere cover, on the link frame of ``world.robot`` it moves with.

    Pinocchio places the world model's geometries at sample configurations (base at the
    origin); the first link frame in which a geometry's placement stays the same (to
    ``_FRAME_TOLERANCE``) over the samples carries it.
    """
    robot, geometry = world.robot, world.robot_geometry
    low, high = robot.joint_limits
    rng = np.random.default_rng(0)
    q = rng.uniform(np.maximum(low, -math.pi), np.minimum(high, math.pi), (_SAMPLES, robot.dof))
    frames = robot.link_frames(q)
    batch = CoalBackend._configurations(world, q, BasePose(0.0, 0.0))
    data, gdata = world.model.createData(), geometry.createData()
    a_from_m = np.linalg.inv(world.mount)
    placed = np.empty((_SAMPLES, len(world.arm_ids), 4, 4))
    for s in range(_SAMPLES):
        pin.updateGeometryPlacements(world.model, data, geometry, gdata, batch[:, s])
        placed[s] = [a_from_m @ gdata.oMg[i].homogeneous for i in world.arm_ids]
    links, covers = [], []
    for k, gid in enumerate(world.arm_ids):
        in_frames = np.linalg.solve(frames, placed[:, None, k])  # (samples, F, 4, 4)
        spread = np.max(np.abs(in_frames - in_frames[:1]), axis=(0, 2, 3))
        still = np.flatnonzero(spread <= _FRAME_TOLERANCE)
        obj = geometry.geometryObjects[gid]
        if still.size == 0:
            raise ConfigError(
                f"The collision geometry '{obj.name}' of the {robot.name} URDF moves with "
                f"none of the model's link_frames; the coal backend needs the kinematic "
                f"model's link frames to carry the collision geometry of its URDF."
            )
        links.append(int(still[0]))
        covers.append(sphere_cover(obj.geometry, _SPHERES).moved(in_frames[0, still[0]]))
    return ArmSpheres.of(links, covers)


def _boxes(items: list[PlacedGeometry]) -> Boxes:
    """Boxes holding ``items``, in their parent frame: the local bounding box of each
    geometry (an OcTree's grown by one leaf, as OctoMap computes it in single precision)."""
    axes, centres, halves, reach = [], [], [], []
    for item in items:
        geometry = item.geometry
        geometry.computeLocalAABB()
        low = np.asarray(geometry.aabb_local.min_, dtype=float)
        high = np.asarray(geometry.aabb_local.max_, dtype=float)
        if geometry.getNodeType() == coal.NODE_TYPE.GEOM_OCTREE:
            low, high = low - geometry.getResolution(), high + geometry.getResolution()
        rot = item.placement[:3, :3]
        axes.append(rot)
        centres.append(rot @ ((low + high) / 2) + item.placement[:3, 3])
        halves.append((high - low) / 2)
        ball = geometry.radius if isinstance(geometry, coal.Sphere) else np.linalg.norm(halves[-1])
        reach.append(float(ball))
    return Boxes(
        np.array(axes).reshape(-1, 3, 3),
        np.array(centres).reshape(-1, 3),
        np.array(halves).reshape(-1, 3),
        np.array(reach, dtype=float),
    )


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
