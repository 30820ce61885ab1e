"""The ``primitives`` collision backend: capsule and sphere links against simple solids.

Everything is numpy, vectorised over arm configurations x link shapes; the distance
kernels are in ``_distance`` (their plain scalar references in ``_distance_reference``).
Internally points are ``(3, n)`` arrays (one contiguous row per coordinate), in the arm
base frame A: the few obstacles move into A once per query instead of every link point
moving into the world frame.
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
)
from baseloc_plugins.collision import _distance as kernels

CONTACT_TOL_M = 1e-9
"""Shapes closer than this (metres) count as touching. Coal's GJK reports contact for gaps
up to about 1e-11 m, and rounding here is below 1e-13 m at the scale of tens of metres, so
with this tolerance the backend never says "free" where Coal says "collision"."""

_BROAD_SLACK_M2 = 1e-9
"""Slack (m^2) of the bounding-sphere tests ``|c - o|^2 - (rho + rho_o)^2 <= slack``: it
only lets more pairs through to the exact tests, and absorbs the rounding of the test."""

_CULL_SLACK_M = 1e-6
"""Inflation (metres) of the culling tests (bounding boxes and balls, the inflated slabs),
so that rounding cannot cull a pair that touches; the exact kernels decide the pairs it
lets through."""

_EMPTY = np.zeros(0, dtype=np.int64)
_NO_POINTS = np.zeros((3, 0))


@dataclass(frozen=True)
class _Links:
    """The arm's link shapes as segments (a sphere is a zero-length segment).

    Attributes
    ----------
    ends:
        ``(4, 2S)`` homogeneous end points in their link frames, metres: the ``p0`` of
        every shape, then the ``p1`` of every shape.
    by_frame:
        ``(frame, columns of ends)`` for every frame of ``link_frames`` carrying a shape.
    radius:
        ``(S,)`` shape radii, metres.
    on_base:
        ``(S,)`` True for shapes standing on the mobile base (not checked against it).
    pairs:
        ``(P, 2)`` self-collision pairs of shape indices.
    """

    ends: FloatArray
    by_frame: tuple[tuple[int, IntArray], ...]
    radius: FloatArray
    on_base: BoolArray
    pairs: IntArray


@dataclass(frozen=True)
class _Solids:
    """Obstacles of one kind as arrays; fields a kind does not use are zeros.

    Attributes
    ----------
    centre:
        ``(k, 3)`` centres, metres.
    rot:
        ``(k, 3, 3)`` axes as columns (box edges; cylinder axis on z).
    half:
        ``(k, 3)`` box half edges, or ``(r, r, h)`` for a cylinder, metres.
    a, b:
        ``(k, 3)`` capsule axis end points, metres.
    radius:
        ``(k,)`` sphere or capsule radii (0 for boxes and cylinders), metres.
    bound:
        ``(k,)`` radius of a ball about ``centre`` holding the solid, metres.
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

    def spread(self) -> FloatArray:
        """``(k, 3)`` half extents of axis-aligned boxes about ``centre`` that hold the
        solids (a cylinder's is the one of its own bounding box), metres."""
        out: FloatArray = np.einsum("kij,kj->ki", np.abs(self.rot), self.half)
        return out + 0.5 * np.abs(self.b - self.a) + self.radius[:, None]

    def moved(self, transform: FloatArray) -> _Solids:
        """The same solids in another frame; ``transform`` is new <- current, (4, 4)."""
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


def _solids(rows: list[dict[str, FloatArray | float]]) -> _Solids:
    """Stack per-obstacle values (keys of ``_Solids``; missing ones are zeros)."""
    k = len(rows)
    shapes = {"centre": (3,), "rot": (3, 3), "half": (3,), "a": (3,), "b": (3,)}
    shapes |= {"radius": (), "bound": ()}
    out = {}
    for key, shape in shapes.items():
        values = np.zeros((k, *shape))
        for i, row in enumerate(rows):
            if key in row:
                values[i] = row[key]
        out[key] = values
    return _Solids(**out)


@dataclass(frozen=True)
class _World:
    """What ``prepare`` stores. Obstacles are in the world frame, the footprint in A."""

    links: _Links
    mount: FloatArray  # M <- A, (4, 4)
    floor_row: FloatArray | None  # (4,): world height of an A point p is row . [p, 1]
    footprint: _Solids
    footprint_body: Footprint
    boxes: _Solids
    cylinders: _Solids
    spheres: _Solids
    capsules: _Solids


@dataclass(frozen=True)
class _Batch:
    """The link segments of one query in frame A, flattened shape-major: segment
    ``n = s * m + i`` is shape ``s`` of configuration ``i`` (``n // m``, ``n % m``).

    Attributes
    ----------
    m:
        Number of configurations.
    a, b:
        ``(3, S m)`` segment end points, metres.
    reach:
        ``(S,)`` link radius + margin + ``CONTACT_TOL_M`` of each shape, metres.
    sphere:
        ``(6, S m)`` rows ``c, rho, |c|^2 - rho^2, 1`` of the segments' bounding balls
        (centre ``c`` at the mid-point, ``rho`` = half-length + reach).
    low, high:
        ``(S, 3)`` per shape, corners of an axis-aligned box holding the shape in every
        configuration of the batch (reach included), metres.
    """

    m: int
    a: FloatArray
    b: FloatArray
    reach: FloatArray
    sphere: FloatArray
    low: FloatArray
    high: FloatArray


class PrimitivesBackend(CollisionBackend):
    """Exact collision checks of capsule and sphere links against boxes, cylinders,
    spheres, capsules, the floor and the base footprint, vectorised with numpy.

    A capsule link is a segment swept by a ball of its radius r (a sphere link is a
    zero-length segment). A link shape collides with a solid when
    ``distance(segment, solid) <= r + margin_m`` (touching counts, as in Coal), and two
    link shapes collide when their segments are within ``r1 + r2 + margin_m``. Shapes are
    checked against every obstacle, the floor half-space ``z <= 0`` (when
    ``environment.floor_collision``), the footprint box (except the shapes listed in
    ``geometry().base_shapes``) and each other (``self_collision_pairs``). Boxes and
    cylinders may have any orientation (``rpy``). ``footprint_free`` checks the footprint
    box itself against the obstacles (no margin: it is the body).

    How exact it is
    ---------------
    The distances are exact up to floating-point rounding (below 1e-13 m at the scale of
    tens of metres): segment-segment, segment-point, segment-box and box-box distances are
    closed form, box-cylinder overlap clips the box to the cylinder's slab. Gaps below
    ``CONTACT_TOL_M`` = 1e-9 m count as contact: Coal's GJK itself reports contact for
    gaps up to about 1e-11 m, and this tolerance makes sure the backend never says "free"
    where Coal says "collision". The one distance without a closed form, a capsule axis
    to a cylinder, is bracketed by a golden-section search with a rigorous bound
    (``_distance.segment_cylinder_bounds``), and an undecided bracket counts as contact.

    So the backend never reports "free" for a true contact, and it reports a collision
    that is not there only when the true clearance ``distance - (r + margin_m)`` is below

    * 1e-9 m (``CONTACT_TOL_M``) for spheres, capsules, boxes, the floor, the footprint
      and link pairs;
    * 2.001e-9 m (adding ``_distance.CYLINDER_TOL_M + _distance.ROUNDING_M``) for
      capsule links against cylinders;
    * for ``footprint_free`` against a cylinder, 1.42e-9 m (the cylinder is inflated by
      the tolerance in radius and in length, which reaches sqrt(2) times it at the rims).

    Broad phase (per query)
    -----------------------
    1. Obstacles move into the arm base frame A (a handful of transforms, instead of one
       per link point). An obstacle is skipped for a link shape when their axis-aligned
       bounding boxes in A (the shape's over every configuration of the batch) are
       disjoint.
    2. The bounding balls of all link segments meet those of all remaining obstacles in
       one matrix product: with ball centres ``c``, ``o`` and radii ``rho``, ``rho_o``,
       ``[c, rho, |c|^2 - rho^2, 1] . [-2 o, -2 rho_o, 1, |o|^2 - rho_o^2]`` is
       ``|c - o|^2 - (rho + rho_o)^2``. Then the segment itself must come within reach
       of the obstacle's ball. Configurations already found colliding are skipped by
       later obstacle kinds.
    3. Boxes and cylinders: a segment that misses the solid's box inflated by the reach is
       free; one that enters the solid collides; only the rest runs the exact kernel.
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
            "closer than this. Default 0 (contact only).",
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

    # -------------------------------------------------------------------------- prepare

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
        mount = np.asarray(robot.mount, dtype=float)
        box = invert_transform(mount) @ footprint.box_transform(np.eye(4))
        half = np.array(footprint.size) / 2.0
        fp: dict[str, FloatArray | float] = {
            "centre": box[:3, 3],
            "rot": box[:3, :3],
            "half": half,
            "bound": _norm(half),
        }
        self._world = _World(
            links=_links(robot),
            mount=mount,
            floor_row=mount[2].copy() if environment.floor_collision else None,
            footprint=_solids([fp]),
            footprint_body=footprint,
            **_obstacles(environment),
        )
        self._robot = robot

    def _require(self) -> _World:
        world: _World | None = getattr(self, "_world", None)
        if world is None:
            raise RuntimeError("PrimitivesBackend.prepare must be called before any query")
        return world

    # --------------------------------------------------------------------- in_collision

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

        Raises
        ------
        ValueError
            When ``q`` is not of shape ``(m, dof)``.
        """
        world = self._require()
        q = np.asarray(q, dtype=float)
        dof = self._robot.dof
        if q.ndim != 2 or q.shape[1] != dof:
            raise ValueError(f"q must have shape (m, {dof}), got {q.shape}")
        m = q.shape[0]
        hit = np.zeros(m, dtype=bool)
        if m == 0 or world.links.radius.size == 0:
            return hit
        batch = _batch(world.links, self._robot.link_frames(q), self.params.margin_m)

        if world.floor_row is not None:
            row = world.floor_row
            low = np.minimum(row[:3] @ batch.a, row[:3] @ batch.b) + row[3]
            hit |= (low.reshape(-1, m) <= batch.reach[:, None]).any(axis=0)

        a_from_w = invert_transform(base.transform() @ world.mount)
        on_base = np.flatnonzero(world.links.on_base)
        groups: tuple[tuple[_Solids, _Narrow, IntArray], ...] = (
            (world.spheres.moved(a_from_w), _spheres, _EMPTY),
            (world.capsules.moved(a_from_w), _capsules, _EMPTY),
            (world.footprint, _boxes, on_base),
            (world.boxes.moved(a_from_w), _boxes, _EMPTY),
            (world.cylinders.moved(a_from_w), _cylinders, _EMPTY),
        )
        for solids, narrow, excluded in groups:
            seg, obs, a, b = _broad_phase(batch, solids, excluded, hit)
            if seg.size:
                shape = seg // m
                hits = np.flatnonzero(narrow(a, b, batch.reach[shape], solids, obs))
                hit[seg[hits] - shape[hits] * m] = True

        if world.links.pairs.size:
            hit |= _self_collisions(world.links, batch, self.params.margin_m, hit)
        return hit

    # ------------------------------------------------------------------- footprint_free

    def footprint_free(self, base: BasePose) -> bool:
        """Whether the mobile base body at ``base`` is clear of every obstacle.

        The body is the footprint box (length x width x height, standing on the floor,
        centred on and yawed with the base pose); touching an obstacle counts as a
        collision. Exact up to rounding.
        """
        world = self._require()
        tol = CONTACT_TOL_M
        body = world.footprint_body.box_transform(base.transform())
        centre, rot = body[:3, 3], body[:3, :3]
        half = np.array(world.footprint_body.size) / 2.0
        boxes, k = world.boxes, len(world.boxes)
        box_gaps = kernels.boxes_distance_sq(
            np.repeat(centre[:, None], k, axis=1),
            np.broadcast_to(rot, (k, 3, 3)),
            np.repeat(half[:, None], k, axis=1),
            boxes.centre.T,
            boxes.rot,
            boxes.half.T,
        )
        body_from_w = invert_transform(body)
        balls = world.spheres.moved(body_from_w)
        ball_gaps = kernels.point_box_sq(balls.centre.T, half[:, None])
        pipes = world.capsules.moved(body_from_w)
        pipe_gaps = kernels.segment_box_sq(pipes.a.T, pipes.b.T, half[:, None])
        if (
            (box_gaps <= tol**2).any()
            or (ball_gaps <= (balls.radius + tol) ** 2).any()
            or (pipe_gaps <= (pipes.radius + tol) ** 2).any()
        ):
            return False
        cyl, bound = world.cylinders, _norm(half)
        for i in range(len(cyl)):
            if _norm(cyl.centre[i] - centre) > cyl.bound[i] + bound + tol:
                continue
            rot_t = cyl.rot[i].T  # world -> cylinder frame
            if kernels.box_cylinder_overlap(
                rot_t @ (centre - cyl.centre[i]),
                rot_t @ rot,
                half,
                float(cyl.half[i, 0]) + tol,
                float(cyl.half[i, 2]) + tol,
            ):
                return False
        return True


# ----------------------------------------------------------------------------- preparing


def _norm(v: FloatArray) -> float:
    return float(np.sqrt(np.dot(v, v)))


def _links(robot: KinematicModel) -> _Links:
    geometry = robot.geometry()
    n_frames = int(robot.link_frames(np.zeros((1, robot.dof))).shape[1])
    p0, p1 = [], []
    for shape in geometry.shapes:
        if shape.kind not in (ShapeKind.CAPSULE, ShapeKind.SPHERE):
            raise ConfigError(
                f"Link shape '{shape.name}' of the {robot.name} model is a "
                f"{shape.kind.value}; the primitives collision backend handles capsule and "
                f"sphere link shapes only. Use 'collision: {{plugin: coal}}' for this robot."
            )
        if not 0 <= shape.frame < n_frames:
            raise ConfigError(
                f"Link shape '{shape.name}' of the {robot.name} model is attached to frame "
                f"{shape.frame}, but its link_frames gives {n_frames} frames (0..{n_frames - 1})."
            )
        p0.append(shape.p0)
        p1.append(shape.p1 if shape.kind == ShapeKind.CAPSULE else shape.p0)
    n = len(geometry.shapes)
    pairs = np.array(geometry.self_collision_pairs, dtype=np.int64).reshape(-1, 2)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
        raise ConfigError(
            f"A self-collision pair of the {robot.name} model refers to a shape index "
            f"outside 0..{n - 1}."
        )
    on_base = np.zeros(n, dtype=bool)
    on_base[list(geometry.base_shapes)] = True
    frame = np.array([s.frame for s in geometry.shapes], dtype=np.int64)
    both = np.concatenate([frame, frame])
    ends = np.ones((4, 2 * n))
    ends[:3] = np.array(p0 + p1, dtype=float).reshape(2 * n, 3).T
    return _Links(
        ends=ends,
        by_frame=tuple((int(f), np.flatnonzero(both == f)) for f in np.unique(frame)),
        radius=np.array([s.radius for s in geometry.shapes], dtype=float),
        on_base=on_base,
        pairs=pairs,
    )


def _obstacles(environment: Environment) -> dict[str, _Solids]:
    rows: dict[str, list[dict[str, FloatArray | float]]] = {
        "boxes": [],
        "cylinders": [],
        "spheres": [],
        "capsules": [],
    }
    for i, ob in enumerate(environment.obstacles):
        if isinstance(ob, BoxObstacle):
            t, half = ob.transform(), np.array(ob.size) / 2.0
            rows["boxes"].append(
                {"centre": t[:3, 3], "rot": t[:3, :3], "half": half, "bound": _norm(half)}
            )
        elif isinstance(ob, CylinderObstacle):
            t, h = ob.transform(), ob.length / 2.0
            rows["cylinders"].append(
                {
                    "centre": t[:3, 3],
                    "rot": t[:3, :3],
                    "half": np.array([ob.radius, ob.radius, h]),
                    "bound": float(np.sqrt(ob.radius**2 + h**2)),
                }
            )
        elif isinstance(ob, SphereObstacle):
            centre = np.array(ob.center, dtype=float)
            rows["spheres"].append({"centre": centre, "radius": ob.radius, "bound": ob.radius})
        elif isinstance(ob, CapsuleObstacle):
            a, b = np.array(ob.a, dtype=float), np.array(ob.b, dtype=float)
            rows["capsules"].append(
                {
                    "centre": (a + b) / 2.0,
                    "a": a,
                    "b": b,
                    "radius": ob.radius,
                    "bound": ob.length / 2.0 + ob.radius,
                }
            )
        else:
            raise ConfigError(
                f"Obstacle '{environment.obstacle_label(i)}' is a {ob.kind}, which the "
                f"primitives collision backend cannot check (it handles box, cylinder, "
                f"sphere and capsule obstacles); use 'collision: {{plugin: coal}}' for it."
            )
    return {kind: _solids(values) for kind, values in rows.items()}


# ----------------------------------------------------------------------------- querying


def _batch(links: _Links, frames: FloatArray, margin: float) -> _Batch:
    """Link segments of configurations whose ``link_frames`` are ``frames`` (m, F, 4, 4)."""
    m = frames.shape[0]
    n_shapes = links.radius.size
    ends = np.empty((3, 2 * n_shapes, m))
    for frame, cols in links.by_frame:
        homogeneous = links.ends[:, cols].T.copy()
        for i in range(3):  # BLAS reads the strided rows of frames in place
            ends[i, cols] = homogeneous @ frames[:, frame, i, :].T
    a = ends[:, :n_shapes].reshape(3, -1)
    b = ends[:, n_shapes:].reshape(3, -1)
    reach = links.radius + margin + CONTACT_TOL_M
    sphere = np.empty((6, a.shape[1]))
    centre = sphere[:3]
    np.add(a, b, out=centre)
    centre *= 0.5
    d = b - a
    rho = sphere[3]
    np.sqrt(kernels.dot3(d, d), out=rho)
    rho *= 0.5
    rho.reshape(n_shapes, m)[...] += reach[:, None]
    c2 = kernels.dot3(centre, centre)
    np.subtract(c2, rho * rho, out=sphere[4])
    sphere[5] = 1.0
    low = np.minimum(a, b).reshape(3, n_shapes, m).min(axis=2).T - reach[:, None]
    high = np.maximum(a, b).reshape(3, n_shapes, m).max(axis=2).T + reach[:, None]
    return _Batch(m=m, a=a, b=b, reach=reach, sphere=sphere, low=low, high=high)


def _broad_phase(
    batch: _Batch, solids: _Solids, excluded: IntArray, hit: BoolArray
) -> tuple[IntArray, IntArray, FloatArray, FloatArray]:
    """Pairs that may collide: ``(segment, solid, a, b)``, grouped by solid.

    A pair passes when the bounding boxes of the solid and of the shape (over the batch)
    meet, the bounding balls of segment and solid meet, the segment itself comes within reach of
    the solid's ball, the shape is not ``excluded`` and its configuration is not yet
    ``hit``. ``a, b`` (3, N) are the end points of the passing segments.
    """
    k, n_shapes, m = len(solids), batch.reach.size, batch.m
    if k == 0:
        return _EMPTY, _EMPTY, _NO_POINTS, _NO_POINTS
    spread = solids.spread() + _CULL_SLACK_M
    low, high = solids.centre - spread, solids.centre + spread
    allowed = np.all(
        (low[:, None, :] <= batch.high[None]) & (high[:, None, :] >= batch.low[None]), axis=2
    )  # (k, S)
    allowed[:, excluded] = False
    near = np.flatnonzero(allowed.any(axis=1))
    if near.size == 0:
        return _EMPTY, _EMPTY, _NO_POINTS, _NO_POINTS
    o, rho = solids.centre[near], solids.bound[near]
    probe = np.column_stack(
        [-2.0 * o, -2.0 * rho, np.ones_like(rho), np.sum(o**2, axis=1) - rho**2]
    )
    gap = probe @ batch.sphere  # |c - o|^2 - (rho_c + rho_o)^2, (k', S m)
    blocks = gap.reshape(near.size, n_shapes, m)
    blocks[~allowed[near]] = np.inf
    if hit.any():
        blocks[:, :, hit] = np.inf
    flat = np.flatnonzero(gap <= _BROAD_SLACK_M2)
    n = n_shapes * m
    which = flat // n
    seg, obs = flat - which * n, near[which]
    # the segment itself against the solid's bounding ball
    a, b = batch.a.take(seg, axis=1), batch.b.take(seg, axis=1)
    limit = batch.reach[seg // m] + solids.bound[obs] + _CULL_SLACK_M
    d2 = kernels.point_segment_sq(solids.centre.T.take(obs, axis=1), a, b)
    close = np.flatnonzero(d2 <= limit * limit)
    return seg[close], obs[close], a.take(close, axis=1), b.take(close, axis=1)


def _self_collisions(links: _Links, batch: _Batch, margin: float, hit: BoolArray) -> BoolArray:
    """``(m,)`` True where a self-collision pair of a configuration not yet hit collides."""
    m, n_shapes = batch.m, batch.reach.size
    one, two = links.pairs[:, 0], links.pairs[:, 1]
    balls = batch.sphere.reshape(6, n_shapes, m)
    gap = balls[:3, one] - balls[:3, two]  # (3, P, m)
    limit = links.radius[one] + links.radius[two] + margin + CONTACT_TOL_M  # (P,)
    spread = balls[3, one] + balls[3, two] + (limit - batch.reach[one] - batch.reach[two])[:, None]
    near = kernels.dot3(gap, gap) <= spread * spread + _BROAD_SLACK_M2
    near &= ~hit
    flat = np.flatnonzero(near)
    out = np.zeros(m, dtype=bool)
    if flat.size == 0:
        return out
    pair, config = flat // m, flat % m
    first, second = one[pair] * m + config, two[pair] * m + config
    d2 = kernels.segment_segment_sq(
        batch.a.take(first, axis=1),
        batch.b.take(first, axis=1),
        batch.a.take(second, axis=1),
        batch.b.take(second, axis=1),
    )
    out[config[d2 <= limit[pair] ** 2]] = True
    return out


# -------------------------------------------------------------------------- narrow phase

_Narrow = Callable[[FloatArray, FloatArray, FloatArray, _Solids, IntArray], BoolArray]
"""``(a, b, reach, solids, obs) -> (N,) collides`` for segments ``a -> b`` (3, N) in frame A
with link reach ``(N,)`` against solids ``obs`` (N,), grouped by solid."""


def _local(
    a: FloatArray, b: FloatArray, solids: _Solids, obs: IntArray
) -> tuple[FloatArray, FloatArray]:
    """End points ``(3, N)`` of the segments in the frames of their solids."""
    la, lb = np.empty_like(a), np.empty_like(b)
    starts = np.flatnonzero(np.diff(obs, prepend=-1))
    for start, stop in zip(starts, [*starts[1:], obs.size], strict=True):
        k = obs[start]
        rot_t, centre = solids.rot[k].T, solids.centre[k, :, None]
        la[:, start:stop] = rot_t @ (a[:, start:stop] - centre)
        lb[:, start:stop] = rot_t @ (b[:, start:stop] - centre)
    return la, lb


def _boxes(
    a: FloatArray, b: FloatArray, reach: FloatArray, solids: _Solids, obs: IntArray
) -> BoolArray:
    a, b = _local(a, b, solids, obs)
    half = solids.half.T.take(obs, axis=1)
    out = np.zeros(obs.size, dtype=bool)
    near = np.flatnonzero(kernels.segment_hits_box(a, b, half + (reach + _CULL_SLACK_M)))
    if near.size == 0:
        return out
    a, b, reach, half = (v.take(near, axis=-1) for v in (a, b, reach, half))
    hits = kernels.segment_hits_box(a, b, half)
    todo = np.flatnonzero(~hits)
    if todo.size:
        d2 = kernels.segment_box_sq(*(v.take(todo, axis=1) for v in (a, b, half)))
        hits[todo] = d2 <= reach[todo] ** 2
    out[near] = hits
    return out


def _cylinders(
    a: FloatArray, b: FloatArray, reach: FloatArray, solids: _Solids, obs: IntArray
) -> BoolArray:
    a, b = _local(a, b, solids, obs)
    half = solids.half.T.take(obs, axis=1)
    out = np.zeros(obs.size, dtype=bool)
    near = np.flatnonzero(kernels.segment_hits_box(a, b, half + (reach + _CULL_SLACK_M)))
    if near.size == 0:
        return out
    a, b, reach, half = (v.take(near, axis=-1) for v in (a, b, reach, half))
    radius, length = half[0], half[2]
    hits = (
        kernels.segment_hits_cylinder(a, b, radius, length)
        | (kernels.point_cylinder_distance(a, radius, length) <= reach)
        | (kernels.point_cylinder_distance(b, radius, length) <= reach)
    )
    todo = np.flatnonzero(~hits)
    if todo.size:
        lower, _ = kernels.segment_cylinder_bounds(
            a.take(todo, axis=1),
            b.take(todo, axis=1),
            radius[todo],
            length[todo],
            threshold=reach[todo],
        )
        hits[todo] = lower <= reach[todo]
    out[near] = hits
    return out


def _spheres(
    a: FloatArray, b: FloatArray, reach: FloatArray, solids: _Solids, obs: IntArray
) -> BoolArray:
    limit = reach + solids.radius[obs]
    return np.asarray(
        kernels.point_segment_sq(solids.centre.T.take(obs, axis=1), a, b) <= limit * limit
    )


def _capsules(
    a: FloatArray, b: FloatArray, reach: FloatArray, solids: _Solids, obs: IntArray
) -> BoolArray:
    limit = reach + solids.radius[obs]
    d2 = kernels.segment_segment_sq(
        a, b, solids.a.T.take(obs, axis=1), solids.b.T.take(obs, axis=1)
    )
    return np.asarray(d2 <= limit * limit)
