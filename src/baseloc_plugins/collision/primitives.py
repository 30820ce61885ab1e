"""The ``primitives`` collision backend: capsule and sphere links against simple solids.

Everything is numpy, vectorised over arm configurations x link shapes; the distance
kernels are in ``_distance`` (their plain scalar references in ``_distance_reference``).
Internally points are ``(3, n)`` arrays (one contiguous row per coordinate) in frame B:
the arm base frame A's origin with the mobile base's axes (so z is up). The few obstacles
move into B once per base pose (and stay there for the next queries at that pose) instead
of every link point moving into the world frame.
"""

from __future__ import annotations

import functools
import math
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

_CULL_SLACK_M = 1e-6
"""Inflation (metres) of every culling test (bounding balls and boxes, inflated slabs), so
that rounding cannot cull a pair that touches, and deflation of the ball inside a solid
that decides a sure collision, so that rounding cannot invent one; the exact kernels decide
the pairs in between. In the ball test ``|c|^2 - 2 c.o <= (rho + 1e-6)^2 - |o|^2`` it
leaves ``2e-6 rho + 1e-12`` m^2 for a rounding error below ``1e-15 (|c| + |o|)^2``: ample
for shapes within tens of metres of the arm base."""

_CACHED_BASES = 32
"""Base poses whose obstacle placements and footprint verdicts are kept: a planner asks
about the same base many times in a row (``footprint_free``, then ``in_collision`` for
every stretch of the path)."""

_SPHERE, _CAPSULE, _BOX, _CYLINDER = range(4)
_CENTRE_AND_DIRECTION = np.array([0, 1, 2, 4, 5, 6])[:, None]  # rows of c and u
_EMPTY = np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class _Links:
    """The arm's link shapes as segments (a sphere is a zero-length segment), ordered by
    the frame of ``link_frames`` that carries them.

    Each query computes, per shape and configuration, rows ``c, |c|^2, u, c.u`` in frame B
    (``_segments``): the segment's mid-point ``c`` and unit direction ``u`` (zero for a
    sphere), so that the segment is ``c + s l u``, ``s`` in [-1, 1], ``l`` its half-length.

    Attributes
    ----------
    blocks:
        ``(frame, first, weights)``: ``weights`` (8 k, 12) maps the top three rows of the
        frame's transform ``T`` (flattened row by row) to the rows of shapes ``first ..
        first + k - 1``: ``c = R [T [p_c, 1]]`` and ``u = R [T [d, 0]]`` for the mid-point
        ``p_c`` and unit direction ``d`` in the link frame, ``R`` the mount's rotation
        (rows ``|c|^2`` and ``c.u`` follow).
    half_length, radius:
        ``(S,)`` metres.
    reach:
        ``(S,)`` radius + margin + ``CONTACT_TOL_M``, metres.
    ball:
        ``(S,)`` half-length + reach: the radius of the ball about ``c`` that holds the
        shape inflated by its reach, metres.
    height:
        Height of frame B's origin over the floor, metres; ``None`` when the floor is no
        obstacle.
    on_base:
        ``(S,)`` True for shapes standing on the mobile base (not checked against it).
    pairs:
        ``(P, 2)`` self-collision pairs of shape indices (in this order of the shapes).
    pair_limit:
        ``(P,)`` a pair collides when its segments come within r1 + r2 + margin +
        ``CONTACT_TOL_M`` of each other, metres.
    """

    blocks: tuple[tuple[int, int, FloatArray], ...]
    half_length: FloatArray
    radius: FloatArray
    reach: FloatArray
    ball: FloatArray
    height: float | None
    on_base: BoolArray
    pairs: IntArray
    pair_limit: FloatArray


@dataclass(frozen=True)
class _Solids:
    """Solids as arrays, one row each; fields a kind does not use are zeros.

    Attributes
    ----------
    kind:
        ``(k,)`` ``_SPHERE``, ``_CAPSULE``, ``_BOX`` or ``_CYLINDER``.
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

    kind: IntArray
    centre: FloatArray
    rot: FloatArray
    half: FloatArray
    a: FloatArray
    b: FloatArray
    radius: FloatArray
    bound: FloatArray

    def __len__(self) -> int:
        return int(self.kind.size)

    def spread(self) -> FloatArray:
        """``(k, 3)`` half extents of axis-aligned boxes about ``centre`` that hold the
        solids (a cylinder's is the one of its own bounding box), metres."""
        out: FloatArray = np.einsum("kij,kj->ki", np.abs(self.rot), self.half)
        return out + 0.5 * np.abs(self.b - self.a) + self.radius[:, None]

    def inner(self) -> FloatArray:
        """``(k,)`` radius of a ball about ``centre`` inside the solid, metres."""
        out: FloatArray = np.maximum(self.half.min(axis=1), self.radius)
        return out

    def moved(self, transform: FloatArray) -> _Solids:
        """The same solids in another frame; ``transform`` is new <- current, (4, 4)."""
        rot, shift = transform[:3, :3], transform[:3, 3]
        return _Solids(
            kind=self.kind,
            centre=self.centre @ rot.T + shift,
            rot=np.einsum("ij,kjl->kil", rot, self.rot),
            half=self.half,
            a=self.a @ rot.T + shift,
            b=self.b @ rot.T + shift,
            radius=self.radius,
            bound=self.bound,
        )

    def take(self, rows: IntArray) -> _Solids:
        """The solids ``rows``."""
        return _Solids(
            kind=self.kind[rows],
            centre=self.centre[rows],
            rot=self.rot[rows],
            half=self.half[rows],
            a=self.a[rows],
            b=self.b[rows],
            radius=self.radius[rows],
            bound=self.bound[rows],
        )

    def joined(self, other: _Solids) -> _Solids:
        """These solids, then ``other``."""
        return _Solids(
            kind=np.concatenate([self.kind, other.kind]),
            centre=np.concatenate([self.centre, other.centre]),
            rot=np.concatenate([self.rot, other.rot]),
            half=np.concatenate([self.half, other.half]),
            a=np.concatenate([self.a, other.a]),
            b=np.concatenate([self.b, other.b]),
            radius=np.concatenate([self.radius, other.radius]),
            bound=np.concatenate([self.bound, other.bound]),
        )


def _solids(rows: list[dict[str, FloatArray | float]]) -> _Solids:
    """Stack per-solid values (keys of ``_Solids``; missing ones are zeros)."""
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
    kind = np.array([row["kind"] for row in rows], dtype=np.int64)
    return _Solids(kind=kind, **out)


@dataclass(frozen=True)
class _Placed:
    """The solids in frame B for one base pose (the obstacles, then the footprint box), with
    the broad phase's tables. Read-only: one ``_Placed`` serves every query at its pose.

    Attributes
    ----------
    solids:
        The solids, frame B.
    low, high:
        ``(K, 3)`` corners of an axis-aligned box holding each solid (slack included).
    probe:
        ``(K, 4)`` rows ``[-2 o, 1]`` for centres ``o``: ``probe @ [c, |c|^2]`` is
        ``|c - o|^2 - |o|^2``.
    axial:
        ``(K, 4)`` rows ``[o, -1]``: ``axial @ [u, c.u]`` is ``(o - c) . u``.
    limit:
        ``(K, S)`` ``(ball_s + bound_k + slack)^2 - |o_k|^2``: the bounding balls of shape
        ``s`` and solid ``k`` may meet where the probe is at most this.
    reach_limit:
        ``(K, S)`` ``(reach_s + bound_k + slack)^2 - |o_k|^2``: segment ``s`` may come
        within reach of solid ``k`` where its squared distance to ``o_k``, less
        ``|o_k|^2``, is at most this.
    sure_limit:
        ``(K, S)`` ``(reach_s + inner_k - slack)^2 - |o_k|^2`` (``-inf`` where that radius
        is not positive): where that squared distance is at most this, segment ``s`` comes
        within reach of a ball inside solid ``k``, so it collides.
    checked:
        ``(K, S)`` False for the footprint against the shapes standing on it.
    kinds:
        The kinds of solid present.
    """

    solids: _Solids
    low: FloatArray
    high: FloatArray
    probe: FloatArray
    axial: FloatArray
    limit: FloatArray
    reach_limit: FloatArray
    sure_limit: FloatArray
    checked: BoolArray
    kinds: frozenset[int]


@dataclass(frozen=True)
class _World:
    """What ``prepare`` stores: obstacles in the world frame, the footprint box in B."""

    links: _Links
    base_from_b: FloatArray  # M <- B, (4, 4): a translation to A's origin
    obstacles: _Solids
    footprint: _Solids
    footprint_body: Footprint
    extent: float  # no link point lies farther from B's origin (inf: unknown), metres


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

    How it is fast
    --------------
    1. Per base pose, once: the obstacles and the footprint box move into frame B (A's
       origin, the mobile base's axes), with their bounding balls and boxes. The last
       ``_CACHED_BASES`` poses are kept, and so are their ``footprint_free`` verdicts.
    2. Per query, one matrix product per link frame turns the frames of ``link_frames``
       into the mid-point ``c`` and direction ``u`` of every segment, and then the
       shapes' boxes over the batch; the floor test reads the heights off ``c`` and ``u``.
    3. Broad phase, per link shape: solids whose axis-aligned box misses the shape's are
       skipped. The bounding balls of the remaining pairs meet in one matrix product:
       with ball centres ``c``, ``o`` and radii ``rho``, ``rho_o``, ``[-2 o, 1] . [c,
       |c|^2]`` is ``|c - o|^2 - |o|^2``, compared with ``(rho + rho_o)^2 - |o|^2``. A
       second product gives ``(o - c) . u``, from which the distance from the segment to
       the solid's centre follows: the segment itself must come within reach of the
       solid's ball, and if it comes within reach of a ball inside the solid, it
       collides.
    4. Narrow phase, cheapest kind first (spheres, capsules, boxes, cylinders); a
       configuration found colliding (by the floor, a link pair or an earlier kind) is
       dropped from the later ones. Boxes: slab clipping decides every segment but those
       passing by an edge or a corner (``_distance.segment_box_slabs``), which run the
       exact kernel. Cylinders: a segment that misses the solid's box inflated by the
       reach is free; one that enters the solid collides; the rest runs the bracket.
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
        """Capsule and sphere links; box, cylinder, sphere and capsule obstacles; exact,
        unless a safety margin makes it conservative on purpose."""
        return CollisionTags(
            obstacle_kinds=frozenset({"box", "cylinder", "sphere", "capsule"}),
            link_shape_kinds=frozenset({"capsule", "sphere"}),
            exact=self.params.margin_m == 0.0,
            needs_urdf=False,
        )

    # -------------------------------------------------------------------------- prepare

    def prepare(
        self, robot: KinematicModel, footprint: Footprint, environment: Environment
    ) -> None:
        """Store the robot's link segments, the mount, the footprint and the obstacles.

        Forgets every base pose kept from an earlier ``prepare``.

        Raises
        ------
        baseloc_core.errors.ConfigError
            For a mesh or point-cloud obstacle, a link shape other than a capsule or a
            sphere, or a link shape or self-collision pair that refers to nothing.
        """
        mount = np.asarray(robot.mount, dtype=float)
        base_from_b = np.eye(4)
        base_from_b[:3, 3] = mount[:3, 3]
        box = invert_transform(base_from_b) @ footprint.box_transform(np.eye(4))
        half = np.array(footprint.size) / 2.0
        fp: dict[str, FloatArray | float] = {
            "kind": _BOX,
            "centre": box[:3, 3],
            "rot": box[:3, :3],
            "half": half,
            "bound": _norm(half),
        }
        height = float(mount[2, 3]) if environment.floor_collision else None
        world = _World(
            links=_links(robot, mount[:3, :3], height, self.params.margin_m),
            base_from_b=base_from_b,
            obstacles=_obstacles(environment),
            footprint=_solids([fp]),
            footprint_body=footprint,
            extent=float(getattr(robot, "extent_m", None) or math.inf),
        )
        self._world = world
        self._robot = robot
        self._placed = functools.lru_cache(maxsize=_CACHED_BASES)(functools.partial(_place, world))
        self._footprint_free = functools.lru_cache(maxsize=_CACHED_BASES)(
            functools.partial(_footprint_free, world)
        )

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
        links = self._require().links
        q = np.asarray(q, dtype=float)
        dof = self._robot.dof
        if q.ndim != 2 or q.shape[1] != dof:
            raise ValueError(f"q must have shape (m, {dof}), got {q.shape}")
        m = q.shape[0]
        if m == 0 or links.radius.size == 0:
            return np.zeros(m, dtype=bool)
        segments = _segments(links, np.asarray(self._robot.link_frames(q), dtype=float))
        centres = segments[:, 0:3]
        low = centres.min(axis=2) - links.ball[:, None]  # (S, 3): boxes holding the shapes
        high = centres.max(axis=2) + links.ball[:, None]  # over the batch
        hit = _floor_hits(links, segments, low)
        if links.pairs.size:
            _self_collisions(links, segments, hit)
        placed = self._placed(base)
        shape, solid, config = _broad_phase(links, segments, placed, low, high, hit)
        if config.size:
            _narrow_phase(links, segments, placed, shape, solid, config, hit)
        return hit

    # ------------------------------------------------------------------- footprint_free

    def footprint_free(self, base: BasePose) -> bool:
        """Whether the mobile base body at ``base`` is clear of every obstacle.

        The body is the footprint box (length x width x height, standing on the floor,
        centred on and yawed with the base pose); touching an obstacle counts as a
        collision. Exact up to rounding.
        """
        self._require()
        return bool(self._footprint_free(base))


# ----------------------------------------------------------------------------- preparing


def _norm(v: FloatArray) -> float:
    return float(np.sqrt(np.dot(v, v)))


def _links(robot: KinematicModel, turn: FloatArray, height: float | None, margin: float) -> _Links:
    """The link segments of ``robot``, in frame B (turned by ``turn``, the mount's
    rotation, from A); ``height`` as in ``_Links``."""
    geometry = robot.geometry()
    n_frames = int(robot.link_frames(np.zeros((1, robot.dof))).shape[1])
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
    n = len(geometry.shapes)
    pairs = np.array(geometry.self_collision_pairs, dtype=np.int64).reshape(-1, 2)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
        raise ConfigError(
            f"A self-collision pair of the {robot.name} model refers to a shape index "
            f"outside 0..{n - 1}."
        )
    order = sorted(range(n), key=lambda i: geometry.shapes[i].frame)
    shapes = [geometry.shapes[i] for i in order]
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    p0 = np.array([s.p0 for s in shapes], dtype=float).reshape(n, 3)
    p1 = np.array(
        [s.p1 if s.kind == ShapeKind.CAPSULE else s.p0 for s in shapes], dtype=float
    ).reshape(n, 3)
    half_length = np.linalg.norm(p1 - p0, axis=1) / 2.0
    direction = (p1 - p0) / np.maximum(2.0 * half_length, np.finfo(float).tiny)[:, None]
    weights = np.zeros((n, 8, 12))
    for i in range(n):  # R T [p, 1]: the weight of T[k, j] in row r is R[r, k] [p, 1][j]
        weights[i, 0:3] = np.kron(turn, np.append((p0[i] + p1[i]) / 2.0, 1.0))
        weights[i, 4:7] = np.kron(turn, np.append(direction[i], 0.0))
    frame = np.array([s.frame for s in shapes], dtype=np.int64)
    blocks = []
    for f in np.unique(frame):
        mine = np.flatnonzero(frame == f)
        blocks.append((int(f), int(mine[0]), weights[mine].reshape(-1, 12)))
    radius = np.array([s.radius for s in shapes], dtype=float)
    reach = radius + margin + CONTACT_TOL_M
    on_base = np.zeros(n, dtype=bool)
    on_base[rank[list(geometry.base_shapes)]] = True
    pairs = rank[pairs]
    return _Links(
        blocks=tuple(blocks),
        half_length=half_length,
        radius=radius,
        reach=reach,
        ball=half_length + reach,
        height=height,
        on_base=on_base,
        pairs=pairs,
        pair_limit=radius[pairs[:, 0]] + radius[pairs[:, 1]] + margin + CONTACT_TOL_M,
    )


def _obstacles(environment: Environment) -> _Solids:
    rows: list[dict[str, FloatArray | float]] = []
    for i, ob in enumerate(environment.obstacles):
        if isinstance(ob, BoxObstacle):
            t, half = ob.transform(), np.array(ob.size) / 2.0
            rows.append(
                {
                    "kind": _BOX,
                    "centre": t[:3, 3],
                    "rot": t[:3, :3],
                    "half": half,
                    "bound": _norm(half),
                }
            )
        elif isinstance(ob, CylinderObstacle):
            t, h = ob.transform(), ob.length / 2.0
            rows.append(
                {
                    "kind": _CYLINDER,
                    "centre": t[:3, 3],
                    "rot": t[:3, :3],
                    "half": np.array([ob.radius, ob.radius, h]),
                    "bound": float(np.sqrt(ob.radius**2 + h**2)),
                }
            )
        elif isinstance(ob, SphereObstacle):
            centre = np.array(ob.center, dtype=float)
            rows.append(
                {"kind": _SPHERE, "centre": centre, "radius": ob.radius, "bound": ob.radius}
            )
        elif isinstance(ob, CapsuleObstacle):
            a, b = np.array(ob.a, dtype=float), np.array(ob.b, dtype=float)
            rows.append(
                {
                    "kind": _CAPSULE,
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
    return _solids(rows)


def _place(world: _World, base: BasePose) -> _Placed:
    """The obstacles and the footprint in frame B with the base at ``base``."""
    w_from_b = base.transform() @ world.base_from_b
    b_from_w = invert_transform(w_from_b)
    obstacles = world.obstacles
    if math.isfinite(world.extent) and len(obstacles):
        # obstacles beyond the arm's extent cannot meet a link: leave them out, so the
        # cost of a query does not grow with the size of the environment
        gap = np.linalg.norm(obstacles.centre - w_from_b[:3, 3], axis=1) - obstacles.bound
        obstacles = obstacles.take(np.flatnonzero(gap <= world.extent + world.links.reach.max()))
    solids = obstacles.moved(b_from_w).joined(world.footprint)
    links = world.links
    spread = solids.spread() + _CULL_SLACK_M
    o = solids.centre
    checked = np.ones((len(solids), links.radius.size), dtype=bool)
    checked[-1, links.on_base] = False
    square = np.einsum("ki,ki->k", o, o)[:, None]
    bound = solids.bound[:, None] + _CULL_SLACK_M
    sure = links.reach + (solids.inner()[:, None] - _CULL_SLACK_M)  # (K, S)
    ones = np.ones((len(solids), 1))
    placed = _Placed(
        solids=solids,
        low=o - spread,
        high=o + spread,
        probe=np.hstack([-2.0 * o, ones]),
        axial=np.hstack([o, -ones]),
        limit=(links.ball + bound) ** 2 - square,
        reach_limit=(links.reach + bound) ** 2 - square,
        sure_limit=np.where(sure > 0.0, sure * sure, -np.inf) - square,
        checked=checked,
        kinds=frozenset(solids.kind.tolist()),
    )
    for table in (*vars(solids).values(), *vars(placed).values()):
        if isinstance(table, np.ndarray):
            table.flags.writeable = False
    return placed


# ----------------------------------------------------------------------------- querying


def _segments(links: _Links, frames: FloatArray) -> FloatArray:
    """``(S, 8, m)`` rows ``c, |c|^2, u, c.u`` (see ``_Links``) of the link segments of
    configurations whose ``link_frames`` are ``frames`` (m, F, 4, 4)."""
    m = frames.shape[0]
    out = np.empty((links.radius.size, 8, m))
    rows = out.reshape(-1, m)
    for frame, first, weights in links.blocks:
        transforms = frames[:, frame, :3, :].transpose(1, 2, 0).reshape(12, m)  # a view
        np.matmul(weights, transforms, out=rows[8 * first : 8 * first + weights.shape[0]])
    centre, direction = out[:, 0:3], out[:, 4:7]
    out[:, 3] = np.einsum("sim,sim->sm", centre, centre)
    out[:, 7] = np.einsum("sim,sim->sm", centre, direction)
    return out


def _halves(
    links: _Links, segments: FloatArray, shape: IntArray, config: IntArray
) -> tuple[FloatArray, FloatArray]:
    """Mid-points ``c`` and half-vectors ``l u`` (3, n) of shapes ``shape`` (n,) of
    configurations ``config`` (n,): the segments are ``c -+ l u``."""
    m = segments.shape[2]
    rows = segments.reshape(-1).take(8 * m * shape + config + m * _CENTRE_AND_DIRECTION)
    half = rows[3:]
    half *= links.half_length[shape]
    return rows[:3], half


def _floor_hits(links: _Links, segments: FloatArray, low: FloatArray) -> BoolArray:
    """``(m,)`` True where a link shape reaches the floor, ``height`` below frame B.

    Only shapes whose box over the batch (lower corners ``low``, (S, 3)) dips to the floor
    are checked: the lower end of a segment ``c -+ l u`` is ``l |u_z|`` below its
    mid-point.
    """
    hit = np.zeros(segments.shape[2], dtype=bool)
    if links.height is None:
        return hit
    for s in np.flatnonzero(low[:, 2] + links.height <= _CULL_SLACK_M):
        lowest = np.abs(segments[s, 6])  # u_z
        lowest *= -links.half_length[s]
        lowest += segments[s, 2]  # c_z
        hit |= lowest <= links.reach[s] - links.height
    return hit


def _self_collisions(links: _Links, segments: FloatArray, hit: BoolArray) -> None:
    """Mark in ``hit`` the configurations where a self-collision pair collides."""
    m = segments.shape[2]
    one, two = links.pairs[:, 0], links.pairs[:, 1]
    limit = links.pair_limit
    gap = segments[one, 0:3] - segments[two, 0:3]  # (P, 3, m)
    far = links.half_length[one] + links.half_length[two] + limit + _CULL_SLACK_M
    near = np.einsum("pim,pim->pm", gap, gap) <= (far * far)[:, None]
    near &= ~hit
    flat = np.flatnonzero(near)
    if flat.size == 0:
        return
    pair = flat // m
    config = flat - pair * m
    c1, v1 = _halves(links, segments, one[pair], config)
    c2, v2 = _halves(links, segments, two[pair], config)
    d2 = kernels.segment_segment_sq(c1 - v1, c1 + v1, c2 - v2, c2 + v2)
    hit[config[d2 <= limit[pair] ** 2]] = True


def _broad_phase(
    links: _Links,
    segments: FloatArray,
    placed: _Placed,
    low: FloatArray,
    high: FloatArray,
    hit: BoolArray,
) -> tuple[IntArray, IntArray, IntArray]:
    """Pairs that may collide, ``(shape, solid, configuration)``, each ``(n,)``; marks in
    ``hit`` the configurations of the pairs that certainly do.

    A pair may collide when it is checked at all, the solid's bounding box meets the box
    ``low .. high`` (S, 3) of the shape over the batch, the two bounding balls meet, and
    the segment comes within reach of the solid's ball: with ``t = (o - c) . u``, the
    squared distance from ``o`` to the segment ``c -+ l u`` is ``|c - o|^2 - t^2 +
    max(|t| - l, 0)^2`` (the ball test has computed ``|c - o|^2 - |o|^2``). It certainly
    does when the segment comes within reach of a ball inside the solid.
    """
    m = segments.shape[2]
    near = (placed.low[:, None] <= high) & (placed.high[:, None] >= low)
    near = near.all(axis=2) & placed.checked  # (K, S)
    found: list[tuple[IntArray, IntArray, IntArray]] = []
    for s in np.flatnonzero(near.any(axis=0)):
        solids = np.flatnonzero(near[:, s])
        gap = placed.probe[solids] @ segments[s, 0:4]  # |c - o|^2 - |o|^2, (k, m)
        flat = np.flatnonzero(gap <= placed.limit[solids, s][:, None])
        if flat.size == 0:
            continue
        which = flat // m
        t = (placed.axial[solids] @ segments[s, 4:8]).reshape(-1).take(flat)
        d2 = np.abs(t)
        d2 -= links.half_length[s]
        np.maximum(d2, 0.0, out=d2)
        d2 *= d2
        t *= t
        d2 -= t
        d2 += gap.reshape(-1).take(flat)  # the squared distance to o, less |o|^2
        sure = d2 <= placed.sure_limit[solids, s].take(which)
        hit[flat[sure] % m] = True
        close = np.flatnonzero((d2 <= placed.reach_limit[solids, s].take(which)) & ~sure)
        found.append((np.full(close.size, s), solids.take(which[close]), flat[close] % m))
    if not found:
        return _EMPTY, _EMPTY, _EMPTY
    shape, solid, config = (np.concatenate(parts) for parts in zip(*found, strict=True))
    return shape, solid, config


def _narrow_phase(
    links: _Links,
    segments: FloatArray,
    placed: _Placed,
    shape: IntArray,
    solid: IntArray,
    config: IntArray,
    hit: BoolArray,
) -> None:
    """Mark in ``hit`` the configurations of the candidate pairs that collide, kind by
    kind, cheapest first, each kind skipping the configurations found colliding before."""
    kind = placed.solids.kind[solid]
    for code, narrow in _NARROW:
        if code not in placed.kinds:
            continue
        todo = np.flatnonzero((kind == code) & ~hit[config])
        if todo.size:
            mine = shape[todo]
            centre, half = _halves(links, segments, mine, config[todo])
            collides = narrow(centre, half, links.reach[mine], placed.solids, solid[todo])
            hit[config[todo[collides]]] = True


# -------------------------------------------------------------------------- narrow phase

_Narrow = Callable[[FloatArray, FloatArray, FloatArray, _Solids, IntArray], BoolArray]
"""``(c, v, reach, solids, solid) -> (N,) collides`` for segments ``c -+ v`` (3, N) with
link reach ``(N,)`` against the solids ``solid`` (N,) of ``solids``, all in one frame."""


def _local(
    c: FloatArray, v: FloatArray, solids: _Solids, solid: IntArray
) -> tuple[FloatArray, FloatArray]:
    """Mid-points and half-vectors ``(3, N)`` of the segments in the frames of their
    solids."""
    to_local = solids.rot.transpose(2, 1, 0).take(solid, axis=2)  # R^T, (3, 3, N)
    c = c - solids.centre.T.take(solid, axis=1)
    local_c: FloatArray = np.einsum("ijn,jn->in", to_local, c)
    local_v: FloatArray = np.einsum("ijn,jn->in", to_local, v)
    return local_c, local_v


def _boxes(
    c: FloatArray, v: FloatArray, reach: FloatArray, solids: _Solids, solid: IntArray
) -> BoolArray:
    c, v = _local(c, v, solids, solid)
    half = solids.half.T.take(solid, axis=1)
    beyond, hits = kernels.segment_box_slabs(c, v, half, reach)
    todo = np.flatnonzero(~(beyond | hits))  # passing by an edge or a corner
    if todo.size:
        c, v, half = (x.take(todo, axis=1) for x in (c, v, half))
        hits[todo] = kernels.segment_box_sq(c - v, c + v, half) <= reach[todo] ** 2
    return hits


def _cylinders(
    c: FloatArray, v: FloatArray, reach: FloatArray, solids: _Solids, solid: IntArray
) -> BoolArray:
    c, v = _local(c, v, solids, solid)
    a, b = c - v, c + v
    half = solids.half.T.take(solid, axis=1)
    out = np.zeros(solid.size, dtype=bool)
    near = np.flatnonzero(kernels.segment_hits_box(a, b, half + (reach + _CULL_SLACK_M)))
    if near.size == 0:
        return out
    a, b, reach, half = (x.take(near, axis=-1) for x in (a, b, reach, half))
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
    c: FloatArray, v: FloatArray, reach: FloatArray, solids: _Solids, solid: IntArray
) -> BoolArray:
    limit = reach + solids.radius[solid]
    d2 = kernels.point_segment_sq(solids.centre.T.take(solid, axis=1), c - v, c + v)
    return np.asarray(d2 <= limit * limit)


def _capsules(
    c: FloatArray, v: FloatArray, reach: FloatArray, solids: _Solids, solid: IntArray
) -> BoolArray:
    limit = reach + solids.radius[solid]
    d2 = kernels.segment_segment_sq(
        c - v, c + v, solids.a.T.take(solid, axis=1), solids.b.T.take(solid, axis=1)
    )
    return np.asarray(d2 <= limit * limit)


_NARROW: tuple[tuple[int, _Narrow], ...] = (
    (_SPHERE, _spheres),
    (_CAPSULE, _capsules),
    (_BOX, _boxes),
    (_CYLINDER, _cylinders),
)


# ------------------------------------------------------------------------ footprint_free


def _footprint_free(world: _World, base: BasePose) -> bool:
    """Whether the footprint box at ``base`` is clear of every obstacle (world frame).

    Obstacles whose bounding ball misses the body's are skipped; the rest are checked
    kind by kind, cheapest first, in the body's frame.
    """
    tol = CONTACT_TOL_M
    body = world.footprint_body.box_transform(base.transform())
    centre = body[:3, 3]
    half = np.array(world.footprint_body.size) / 2.0
    obstacles = world.obstacles
    offset = obstacles.centre - centre
    reach = obstacles.bound + (_norm(half) + tol + _CULL_SLACK_M)
    near = obstacles.take(np.flatnonzero(np.einsum("ki,ki->k", offset, offset) <= reach**2))
    if len(near) == 0:
        return True
    local = near.moved(invert_transform(body))
    balls = local.kind == _SPHERE
    if balls.any():
        gaps = kernels.point_box_sq(local.centre[balls].T, half[:, None])
        if (gaps <= (local.radius[balls] + tol) ** 2).any():
            return False
    pipes = local.kind == _CAPSULE
    if pipes.any():
        gaps = kernels.segment_box_sq(local.a[pipes].T, local.b[pipes].T, half[:, None])
        if (gaps <= (local.radius[pipes] + tol) ** 2).any():
            return False
    boxes = np.flatnonzero(local.kind == _BOX)
    if boxes.size:
        k = boxes.size
        gaps = kernels.boxes_distance_sq(
            np.zeros((3, k)),
            np.broadcast_to(np.eye(3), (k, 3, 3)),
            np.repeat(half[:, None], k, axis=1),
            local.centre[boxes].T,
            local.rot[boxes],
            local.half[boxes].T,
        )
        if (gaps <= tol**2).any():
            return False
    for i in np.flatnonzero(local.kind == _CYLINDER):
        rot_t = local.rot[i].T  # body -> cylinder frame
        if kernels.box_cylinder_overlap(
            rot_t @ -local.centre[i],
            rot_t,
            half,
            float(local.half[i, 0]) + tol,
            float(local.half[i, 2]) + tol,
        ):
            return False
    return True
