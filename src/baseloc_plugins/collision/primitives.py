"""The ``primitives`` collision backend: capsule and sphere links against simple solids.

Everything is numpy, vectorised over arm configurations x link shapes; the distance
kernels are in ``_distance`` (their plain scalar references in ``_distance_reference``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from baseloc_core.environment import (
    BoxObstacle,
    CapsuleObstacle,
    CylinderObstacle,
    Environment,
    Footprint,
    SphereObstacle,
)
from baseloc_core.errors import ConfigError
from baseloc_core.interfaces import CollisionBackend, CollisionTags, KinematicModel
from baseloc_core.types import (
    BasePose,
    BoolArray,
    FloatArray,
    IntArray,
    ShapeKind,
    invert_transform,
    make_transform,
)
from baseloc_plugins.collision import _distance as K

_BROAD_SLACK_M2 = 1e-9
"""Slack (m^2) of the bounding-sphere test ``|c - o|^2 - (rho + rho_o)^2 <= slack``; it
only lets more pairs through to the exact tests, which absorbs rounding of the test."""

_CULL_SLACK_M = 1e-6
"""Inflation (metres) of the 'certainly free' slab tests, so rounding cannot cull a pair
that touches; the pairs it lets through are decided by the exact kernels."""

_SUPPORTED = "box, cylinder, sphere and capsule"
_USE_COAL = "use 'collision: {plugin: coal}' for it"


@dataclass(frozen=True)
class _Links:
    """The arm's link shapes as segments (a sphere is a zero-length segment).

    ``p0, p1`` (S, 3): end points in their link frames, metres; ``frame`` (S,): index into
    ``link_frames``; ``radius`` (S,): metres; ``on_base`` (S,): shape stands on the
    mobile base (not checked against the footprint); ``pairs`` (P, 2): self-collision
    pairs of shape indices.
    """

    p0: FloatArray
    p1: FloatArray
    frame: IntArray
    radius: FloatArray
    on_base: BoolArray
    pairs: IntArray


@dataclass(frozen=True)
class _Solids:
    """Obstacles of one kind, world frame, as arrays (unused fields are empty).

    ``centre`` (k, 3) metres; ``rot`` (k, 3, 3) axes as columns (box edges, cylinder axis
    on z); ``half`` (k, 3) box half edges or (r, r, h) for a cylinder; ``a, b`` (k, 3)
    capsule axis end points; ``radius`` (k,) metres; ``bound`` (k,) radius of a sphere
    about ``centre`` that holds the solid, metres.
    """

    centre: FloatArray
    rot: FloatArray
    half: FloatArray
    a: FloatArray
    b: FloatArray
    radius: FloatArray
    bound: FloatArray

    def __len__(self) -> int:
        return int(self.centre.shape[0])

    def moved(self, transform: FloatArray) -> _Solids:
        """The same solids expressed in another frame (``transform``: new <- world)."""
        rot, shift = transform[:3, :3], transform[:3, 3]
        return _Solids(
            centre=self.centre @ rot.T + shift,
            rot=np.einsum("ij,kjl->kil", rot, self.rot),
            half=self.half,
            a=self.a @ rot.T + shift,
            b=self.b @ rot.T + shift,
            radius=self.radius,
            bound=self.bound,
        )


def _solids(
    centre: list[FloatArray],
    rot: list[FloatArray] | None = None,
    half: list[FloatArray] | None = None,
    a: list[FloatArray] | None = None,
    b: list[FloatArray] | None = None,
    radius: list[float] | None = None,
    bound: list[float] | None = None,
) -> _Solids:
    k = len(centre)

    def stack(values: list[FloatArray] | None, shape: tuple[int, ...]) -> FloatArray:
        if values is None or k == 0:
            return np.zeros((k, *shape)) if values is None else np.zeros((0, *shape))
        return np.array(values, dtype=float).reshape(k, *shape)

    return _Solids(
        centre=stack(centre, (3,)),
        rot=stack(rot, (3, 3)) if rot is not None else np.broadcast_to(np.eye(3), (k, 3, 3)),
        half=stack(half, (3,)),
        a=stack(a, (3,)),
        b=stack(b, (3,)),
        radius=np.array(radius if radius is not None else [0.0] * k, dtype=float),
        bound=np.array(bound if bound is not None else [0.0] * k, dtype=float),
    )


@dataclass(frozen=True)
class _World:
    links: _Links
    mount: FloatArray  # M <- A
    floor_row: FloatArray | None  # (4,) world height of an A-frame point is floor_row @ [p, 1]
    footprint: _Solids  # the base body box, arm base frame A (constant)
    footprint_world: Footprint
    boxes: _Solids
    cylinders: _Solids
    spheres: _Solids
    capsules: _Solids


@dataclass
class _Batch:
    """Link segments of one query, arm base frame A, flattened shape-major (n = S * m)."""

    a: FloatArray  # (n, 3) segment starts, metres
    b: FloatArray  # (n, 3) segment ends, metres
    reach: FloatArray  # (n,) link radius + margin, metres
    config: IntArray  # (n,) configuration index
    shape: IntArray  # (n,) link shape index
    sphere: FloatArray  # (n, 6) [c, rho, |c|^2 - rho^2, 1] of the bounding spheres
    extent: float  # max over segments of |c| + rho, metres


class PrimitivesBackend(CollisionBackend):
    """Exact collision checks of capsule and sphere links against boxes, cylinders,
    spheres, capsules, the floor and the base footprint, vectorised with numpy.

    A capsule link is a segment swept by a ball of its radius r (a sphere link is a
    zero-length segment). A link shape collides with a solid when
    ``distance(segment, solid) <= r + margin_m`` -- touching counts, as it does in Coal --
    and two link shapes collide when their segments are within ``r1 + r2 + margin_m``.
    Shapes are checked against every obstacle, the floor half-space ``z <= 0`` (when
    ``environment.floor_collision``), the footprint box (except the shapes in
    ``geometry().base_shapes``) and the ``self_collision_pairs``. Boxes and cylinders may
    have any orientation (``rpy``). ``footprint_free`` tests the footprint box against
    the obstacles (no margin: it is the body itself).

    How exact it is
    ---------------
    Every test is exact up to floating-point rounding (about 1e-12 m at the scale of a
    few metres): segment-segment, segment-point and segment-box distances are closed
    form; box-box overlap is the separating-axis test; box-cylinder overlap clips the box
    to the cylinder's slab. The one exception is the distance from a segment to a
    cylinder, which is bracketed by a golden-section search with a rigorous bound: the
    backend may report a collision when the true clearance ``distance - (r + margin_m)``
    is positive but below ``_distance.CYLINDER_TOL_M + _distance.ROUNDING_M`` (1.001e-9
    m), and never reports "free" for a true collision. So it never says "free" where
    an exact checker finds contact, and says "collision" where there is none only within
    that nanometre band around cylinders.

    Broad phase (per query)
    -----------------------
    1. Obstacles are moved into the arm base frame A (a handful of transforms, not one
       per configuration); obstacles whose bounding sphere is beyond every link's
       bounding sphere of this batch (|o| - rho_o > max |c| + rho) are dropped.
    2. Bounding spheres of all link segments against all remaining obstacles at once,
       as one matrix product: ``[c, rho, |c|^2 - rho^2, 1] . [-2o, -2rho_o, 1,
       |o|^2 - rho_o^2] = |c - o|^2 - (rho + rho_o)^2``.
    3. Surviving pairs: boxes and cylinders first cull segments missing the solid's box
       inflated by the link radius (certainly free), then accept segments that enter the
       solid itself (certainly colliding); only the undecided rest runs the exact kernel.
       Pairs of configurations already found colliding are skipped.
    """

    name: ClassVar[str] = "primitives"

    class Params(BaseModel):
        """Parameters of the ``primitives`` backend."""

        model_config = ConfigDict(extra="forbid", frozen=True)

        margin_m: float = Field(
            0.0,
            ge=0.0,
            description="Extra clearance required around the arm's link shapes, metres: a "
            "link collides with an obstacle, the floor, the base footprint or another link "
            "when closer than this. Default 0 (only contact counts).",
        )

    params: Params

    def tags(self) -> CollisionTags:
        """Capsule and sphere links; box, cylinder, sphere and capsule obstacles; exact."""
        return CollisionTags(
            obstacle_kinds=frozenset({"box", "cylinder", "sphere", "capsule"}),
            link_shape_kinds=frozenset({"capsule", "sphere"}),
            exact=True,
            needs_urdf=False,
        )

    # ------------------------------------------------------------------------- prepare

    def prepare(
        self, robot: KinematicModel, footprint: Footprint, environment: Environment
    ) -> None:
        """Store the robot's link segments, the mount, the footprint and the obstacles.

        Raises
        ------
        baseloc_core.errors.ConfigError
            For a mesh or point-cloud obstacle, a link shape other than a capsule or a
            sphere, or a link shape or self-collision pair that refers to nothing.
        """
        links = self._links(robot)
        mount = np.asarray(robot.mount, dtype=float)
        box_world = footprint.box_transform(np.eye(4))
        fp = invert_transform(mount) @ box_world
        half_fp = np.array(footprint.size) / 2.0
        self._world = _World(
            links=links,
            mount=mount,
            floor_row=mount[2].copy() if environment.floor_collision else None,
            footprint=_solids(
                [fp[:3, 3]], rot=[fp[:3, :3]], half=[half_fp], bound=[_norm(half_fp)]
            ),
            footprint_world=footprint,
            **self._obstacles(environment),
        )
        self._robot = robot

    @staticmethod
    def _links(robot: KinematicModel) -> _Links:
        geometry = robot.geometry()
        n_frames = int(robot.link_frames(np.zeros((1, robot.dof))).shape[1])
        p0, p1, frame, radius = [], [], [], []
        for shape in geometry.shapes:
            if shape.kind not in (ShapeKind.CAPSULE, ShapeKind.SPHERE):
                raise ConfigError(
                    f"Link shape '{shape.name}' of the {robot.name} model is a "
                    f"{shape.kind.value}; the primitives collision backend handles capsule "
                    f"and sphere link shapes only. Use 'collision: {{plugin: coal}}' for "
                    f"this robot."
                )
            if not 0 <= shape.frame < n_frames:
                raise ConfigError(
                    f"Link shape '{shape.name}' of the {robot.name} model is attached to "
                    f"frame {shape.frame}, but link_frames gives {n_frames} frames."
                )
            p0.append(shape.p0)
            p1.append(shape.p1 if shape.kind == ShapeKind.CAPSULE else shape.p0)
            frame.append(shape.frame)
            radius.append(shape.radius)
        n = len(geometry.shapes)
        pairs = np.array(geometry.self_collision_pairs, dtype=np.int64).reshape(-1, 2)
        if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
            raise ConfigError(
                f"A self-collision pair of the {robot.name} model refers to a shape index "
                f"outside 0..{n - 1}."
            )
        on_base = np.zeros(n, dtype=bool)
        on_base[list(geometry.base_shapes)] = True
        return _Links(
            p0=np.array(p0, dtype=float).reshape(n, 3),
            p1=np.array(p1, dtype=float).reshape(n, 3),
            frame=np.array(frame, dtype=np.int64),
            radius=np.array(radius, dtype=float),
            on_base=on_base,
            pairs=pairs,
        )

    @staticmethod
    def _obstacles(environment: Environment) -> dict[str, _Solids]:
        boxes: dict[str, list[FloatArray]] = {"centre": [], "rot": [], "half": []}
        box_bound: list[float] = []
        cyl: dict[str, list[FloatArray]] = {"centre": [], "rot": [], "half": []}
        cyl_radius: list[float] = []
        cyl_bound: list[float] = []
        sph_centre: list[FloatArray] = []
        sph_radius: list[float] = []
        cap: dict[str, list[FloatArray]] = {"centre": [], "a": [], "b": []}
        cap_radius: list[float] = []
        cap_bound: list[float] = []
        for i, ob in enumerate(environment.obstacles):
            if isinstance(ob, BoxObstacle):
                t = ob.transform()
                half = np.array(ob.size) / 2.0
                boxes["centre"].append(t[:3, 3])
                boxes["rot"].append(t[:3, :3])
                boxes["half"].append(half)
                box_bound.append(_norm(half))
            elif isinstance(ob, CylinderObstacle):
                t = ob.transform()
                h = ob.length / 2.0
                cyl["centre"].append(t[:3, 3])
                cyl["rot"].append(t[:3, :3])
                cyl["half"].append(np.array([ob.radius, ob.radius, h]))
                cyl_radius.append(ob.radius)
                cyl_bound.append(float(np.hypot(ob.radius, h)))
            elif isinstance(ob, SphereObstacle):
                sph_centre.append(np.array(ob.center, dtype=float))
                sph_radius.append(ob.radius)
            elif isinstance(ob, CapsuleObstacle):
                a, b = np.array(ob.a, dtype=float), np.array(ob.b, dtype=float)
                cap["centre"].append((a + b) / 2.0)
                cap["a"].append(a)
                cap["b"].append(b)
                cap_radius.append(ob.radius)
                cap_bound.append(ob.length / 2.0 + ob.radius)
            else:
                raise ConfigError(
                    f"Obstacle '{environment.obstacle_label(i)}' is a {ob.kind}, which the "
                    f"primitives collision backend cannot check (it handles {_SUPPORTED} "
                    f"obstacles); {_USE_COAL}."
                )
        return {
            "boxes": _solids(**boxes, bound=box_bound),
            "cylinders": _solids(**cyl, radius=cyl_radius, bound=cyl_bound),
            "spheres": _solids(sph_centre, radius=sph_radius, bound=sph_radius),
            "capsules": _solids(**cap, radius=cap_radius, bound=cap_bound),
        }

    def _require(self) -> _World:
        world: _World | None = getattr(self, "_world", None)
        if world is None:
            raise RuntimeError("PrimitivesBackend.prepare must be called before queries")
        return world

    # ---------------------------------------------------------------------- in_collision

    def in_collision(self, q: FloatArray, base: BasePose) -> BoolArray:
        """Whether each arm configuration collides, with the base at ``base``.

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
        world = self._require()
        q = np.asarray(q, dtype=float)
        m = q.shape[0]
        hit = np.zeros(m, dtype=bool)
        if m == 0 or world.links.radius.size == 0:
            return hit
        batch = self._batch(world, self._robot.link_frames(q), m)

        if world.floor_row is not None:
            row = world.floor_row
            low = np.minimum(batch.a @ row[:3], batch.b @ row[:3]) + row[3]
            hit |= (low <= batch.reach).reshape(-1, m).any(axis=0)

        a_from_w = invert_transform(base.transform() @ world.mount)
        groups: list[tuple[_Solids, _Narrow, bool]] = [
            (world.spheres.moved(a_from_w), _spheres, False),
            (world.capsules.moved(a_from_w), _capsules, False),
            (world.footprint, _boxes, True),
            (world.boxes.moved(a_from_w), _boxes, False),
            (world.cylinders.moved(a_from_w), _cylinders, False),
        ]
        for solids, narrow, is_footprint in groups:
            seg, obs = _broad_phase(batch, solids)
            keep = ~hit[batch.config[seg]]
            if is_footprint:
                keep &= ~world.links.on_base[batch.shape[seg]]
            seg, obs = seg[keep], obs[keep]
            if seg.size:
                hit[batch.config[seg[narrow(batch, seg, solids, obs)]]] = True

        if world.links.pairs.size:
            hit |= self._self_collisions(world.links, batch, m, hit)
        return hit

    def _batch(self, world: _World, frames: FloatArray, m: int) -> _Batch:
        links = world.links
        rot = frames[:, links.frame, :3, :3]  # (m, S, 3, 3)
        shift = np.swapaxes(frames[:, :, :3, 3][:, links.frame], 0, 1)  # (S, m, 3)
        a = np.einsum("msij,sj->smi", rot, links.p0) + shift
        b = np.einsum("msij,sj->smi", rot, links.p1) + shift
        n_shapes = links.radius.size
        a, b = a.reshape(-1, 3), b.reshape(-1, 3)
        reach = np.repeat(links.radius + self.params.margin_m, m)
        centre = 0.5 * (a + b)
        rho = 0.5 * np.sqrt(K.dot(b - a, b - a)) + reach
        c2 = K.dot(centre, centre)
        sphere = np.column_stack([centre, rho, c2 - rho * rho, np.ones_like(rho)])
        return _Batch(
            a=a,
            b=b,
            reach=reach,
            config=np.tile(np.arange(m), n_shapes),
            shape=np.repeat(np.arange(n_shapes), m),
            sphere=sphere,
            extent=float(np.max(np.sqrt(c2) + rho)),
        )

    def _self_collisions(self, links: _Links, batch: _Batch, m: int, hit: BoolArray) -> BoolArray:
        alive = np.flatnonzero(~hit)
        first = (links.pairs[:, 0, None] * m + alive).ravel()
        second = (links.pairs[:, 1, None] * m + alive).ravel()
        limit = np.repeat(
            links.radius[links.pairs[:, 0]] + links.radius[links.pairs[:, 1]], alive.size
        ) + self.params.margin_m
        ca, cb = batch.sphere[first, :3], batch.sphere[second, :3]
        half_a = batch.sphere[first, 3] - batch.reach[first]
        half_b = batch.sphere[second, 3] - batch.reach[second]
        near = K.dot(ca - cb, ca - cb) <= (half_a + half_b + limit) ** 2 + _BROAD_SLACK_M2
        first, second, limit = first[near], second[near], limit[near]
        close = K.segment_segment_sq(
            batch.a[first], batch.b[first], batch.a[second], batch.b[second]
        ) <= limit * limit
        out = np.zeros(m, dtype=bool)
        out[batch.config[first[close]]] = True
        return out

    # --------------------------------------------------------------------- footprint

    def footprint_free(self, base: BasePose) -> bool:
        """Whether the mobile base body at ``base`` is clear of every obstacle.

        The body is the footprint box (length x width x height, standing on the floor,
        centred on and yawed with the base pose); touching an obstacle counts as a
        collision. Exact up to rounding.
        """
        world = self._require()
        box = world.footprint_world.box_transform(base.transform())
        centre, rot = box[:3, 3], box[:3, :3]
        half = np.array(world.footprint_world.size) / 2.0
        bound = _norm(half)

        boxes = world.boxes
        if len(boxes) and K.boxes_overlap(
            np.broadcast_to(centre, boxes.centre.shape),
            np.broadcast_to(rot, boxes.rot.shape),
            np.broadcast_to(half, boxes.half.shape),
            boxes.centre,
            boxes.rot,
            boxes.half,
        ).any():
            return False
        local = world.spheres.moved(invert_transform(box))
        if len(local) and (K.point_box_sq(local.centre, half) <= local.radius**2).any():
            return False
        local = world.capsules.moved(invert_transform(box))
        if len(local) and (K.segment_box_sq(local.a, local.b, half) <= local.radius**2).any():
            return False
        cyl = world.cylinders
        for i in range(len(cyl)):
            if _norm(cyl.centre[i] - centre) > cyl.bound[i] + bound:
                continue
            cyl_from_w = invert_transform(make_transform(cyl.rot[i], cyl.centre[i]))
            inner = cyl_from_w[:3, :3]
            if K.box_cylinder_overlap(
                inner @ centre + cyl_from_w[:3, 3],
                inner @ rot,
                half,
                float(cyl.radius[i]),
                float(cyl.half[i, 2]),
            ):
                return False
        return True


# ------------------------------------------------------------------------- narrow phase

_Narrow = Callable[[_Batch, IntArray, _Solids, IntArray], BoolArray]


def _norm(v: FloatArray) -> float:
    return float(np.sqrt(np.dot(v, v)))


def _broad_phase(batch: _Batch, solids: _Solids) -> tuple[IntArray, IntArray]:
    """Pairs (segment index, solid index) whose bounding spheres meet."""
    if len(solids) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    near = np.flatnonzero(
        np.sqrt(K.dot(solids.centre, solids.centre)) - solids.bound <= batch.extent
    )
    if near.size == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty
    o, rho = solids.centre[near], solids.bound[near]
    probe = np.column_stack([-2.0 * o, -2.0 * rho, np.ones_like(rho), K.dot(o, o) - rho * rho])
    seg, col = np.nonzero(batch.sphere @ probe.T <= _BROAD_SLACK_M2)
    return seg.astype(np.int64), near[col].astype(np.int64)


def _local(batch: _Batch, seg: IntArray, solids: _Solids, obs: IntArray) -> tuple[FloatArray, FloatArray]:
    """Segment end points in the frames of their solids."""
    rot, centre = solids.rot[obs], solids.centre[obs]
    a = np.einsum("nj,nji->ni", batch.a[seg] - centre, rot)
    b = np.einsum("nj,nji->ni", batch.b[seg] - centre, rot)
    return a, b


def _decide(
    certain_free: BoolArray, certain_hit: BoolArray, exact: Callable[[IntArray], BoolArray]
) -> BoolArray:
    """Combine cheap decisive tests with an exact test run only on the undecided pairs."""
    out = certain_hit & ~certain_free
    open_ = np.flatnonzero(~certain_free & ~certain_hit)
    if open_.size:
        out[open_] = exact(open_)
    return out


def _boxes(batch: _Batch, seg: IntArray, solids: _Solids, obs: IntArray) -> BoolArray:
    a, b = _local(batch, seg, solids, obs)
    reach, half = batch.reach[seg], solids.half[obs]
    far = ~K.segment_hits_box(a, b, half + (reach + _CULL_SLACK_M)[:, None])
    inside = ~far
    inside[inside] = K.segment_hits_box(a[inside], b[inside], half[inside])

    def exact(i: IntArray) -> BoolArray:
        return np.asarray(K.segment_box_sq(a[i], b[i], half[i]) <= reach[i] ** 2)

    return _decide(far, inside, exact)


def _cylinders(batch: _Batch, seg: IntArray, solids: _Solids, obs: IntArray) -> BoolArray:
    a, b = _local(batch, seg, solids, obs)
    reach, half = batch.reach[seg], solids.half[obs]
    radius, length = solids.radius[obs], half[:, 2]
    far = ~K.segment_hits_box(a, b, half + (reach + _CULL_SLACK_M)[:, None])
    touch = ~far
    t = np.flatnonzero(touch)
    touch[t] = (
        K.segment_hits_cylinder(a[t], b[t], radius[t], length[t])
        | (K.point_cylinder_distance(a[t], radius[t], length[t]) <= reach[t])
        | (K.point_cylinder_distance(b[t], radius[t], length[t]) <= reach[t])
    )

    def exact(i: IntArray) -> BoolArray:
        lower, _ = K.segment_cylinder_bounds(a[i], b[i], radius[i], length[i], reach[i])
        return np.asarray(lower <= reach[i])

    return _decide(far, touch, exact)


def _spheres(batch: _Batch, seg: IntArray, solids: _Solids, obs: IntArray) -> BoolArray:
    limit = batch.reach[seg] + solids.radius[obs]
    return np.asarray(
        K.point_segment_sq(solids.centre[obs], batch.a[seg], batch.b[seg]) <= limit * limit
    )


def _capsules(batch: _Batch, seg: IntArray, solids: _Solids, obs: IntArray) -> BoolArray:
    limit = batch.reach[seg] + solids.radius[obs]
    d2 = K.segment_segment_sq(batch.a[seg], batch.b[seg], solids.a[obs], solids.b[obs])
    return np.asarray(d2 <= limit * limit)
