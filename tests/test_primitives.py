"""The ``primitives`` collision backend: its vectorised kernels against the plain scalar
references, its pair decisions (narrow phase alone and through the broad phase) and
``footprint_free`` against Coal, ``in_collision`` end to end on the analytic 3R arm
against an independent Coal oracle, and the base poses it keeps."""

from __future__ import annotations

import functools
import math
from typing import Any, cast

import coal
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baseloc_core.environment import (
    BoxObstacle,
    CapsuleObstacle,
    CylinderObstacle,
    Environment,
    Footprint,
    MeshObstacle,
    PointCloudObstacle,
    SphereObstacle,
)
from baseloc_core.errors import ConfigError
from baseloc_core.interfaces import KinematicModel
from baseloc_core.registry import load_plugin
from baseloc_core.types import (
    BasePose,
    FloatArray,
    LinkShape,
    RobotGeometry,
    ShapeKind,
    rpy_matrix,
)
from baseloc_plugins.collision import _distance as kernels
from baseloc_plugins.collision import _distance_reference as ref
from baseloc_plugins.collision import primitives
from baseloc_plugins.collision.primitives import CONTACT_TOL_M, PrimitivesBackend

TOL = 1e-9  # fast kernels against the references, metres
COAL_FREE = 1e-6  # Coal distances above this are certainly free, metres
BAND = CONTACT_TOL_M + kernels.CYLINDER_TOL_M + kernels.ROUNDING_M  # widest "collision" band

KERNELS = settings(max_examples=150, deadline=None)
COAL = settings(max_examples=250, deadline=None)

Point = tuple[float, float, float]

coord = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
points = st.tuples(coord, coord, coord)
lengths = st.floats(0.05, 2.0)
halves = st.tuples(lengths, lengths, lengths)
angles = st.floats(-math.pi, math.pi)
rpys = st.tuples(angles, angles, angles)


@st.composite
def segments(draw: st.DrawFn) -> tuple[Point, Point]:
    """A segment: general, zero-length, or parallel to a coordinate axis."""
    a = draw(points)
    kind = draw(st.sampled_from(["general", "point", "axis"]))
    if kind == "point":
        return a, a
    if kind == "axis":
        b = list(a)
        b[draw(st.integers(0, 2))] = draw(coord)
        return a, (b[0], b[1], b[2])
    return a, draw(points)


@st.composite
def box_cases(draw: st.DrawFn) -> tuple[Point, Point, Point]:
    """A segment and box half extents; the segment may lie on a face plane or touch one."""
    half = draw(halves)
    a, b = (list(p) for p in draw(segments()))
    snap = draw(st.sampled_from(["none", "face", "end"]))
    if snap != "none":
        axis, sign = draw(st.integers(0, 2)), draw(st.sampled_from([-1.0, 1.0]))
        a[axis] = sign * half[axis]
        if snap == "face":
            b[axis] = sign * half[axis]
    return (a[0], a[1], a[2]), (b[0], b[1], b[2]), half


@st.composite
def cylinder_cases(draw: st.DrawFn) -> tuple[Point, Point, float, float]:
    """A segment and a cylinder (radius, half-length); the segment may lie on a cap plane
    or run along the side."""
    radius, half = draw(lengths), draw(lengths)
    a, b = (list(p) for p in draw(segments()))
    snap = draw(st.sampled_from(["none", "cap", "side"]))
    if snap == "cap":
        a[2] = b[2] = draw(st.sampled_from([-half, half]))
    elif snap == "side":
        a[0], a[1], b[0], b[1] = radius, 0.0, radius, 0.0
    return (a[0], a[1], a[2]), (b[0], b[1], b[2]), radius, half


def _cols(rows: list[Any]) -> FloatArray:
    """``(3, N)`` array of N points."""
    return np.array(rows, dtype=float).reshape(-1, 3).T.copy()


# ------------------------------------------------------------- kernels vs references


@KERNELS
@given(st.lists(st.tuples(points, segments()), min_size=1, max_size=6))
def test_point_segment_matches_reference(cases: list[Any]) -> None:
    fast = kernels.point_segment_sq(
        _cols([p for p, _ in cases]),
        _cols([s[0] for _, s in cases]),
        _cols([s[1] for _, s in cases]),
    )
    slow = [ref.point_segment_distance(p, *s) for p, s in cases]
    np.testing.assert_allclose(np.sqrt(fast), slow, rtol=0, atol=TOL)


@st.composite
def segment_pairs(draw: st.DrawFn) -> tuple[tuple[Point, Point], tuple[Point, Point]]:
    """Two segments: independent, parallel (shifted copy) or collinear."""
    first = draw(segments())
    kind = draw(st.sampled_from(["general", "parallel", "collinear"]))
    if kind == "general":
        return first, draw(segments())
    a, b = np.array(first[0]), np.array(first[1])
    if kind == "parallel":
        shift = np.array(draw(points))
        return first, (tuple((a + shift).tolist()), tuple((b + shift).tolist()))
    s, t = draw(st.floats(-2, 2)), draw(st.floats(-2, 2))
    return first, (tuple((a + s * (b - a)).tolist()), tuple((a + t * (b - a)).tolist()))


@KERNELS
@given(st.lists(segment_pairs(), min_size=1, max_size=6))
def test_segment_segment_matches_reference(cases: list[Any]) -> None:
    fast = kernels.segment_segment_sq(
        *(_cols([c[i][j] for c in cases]) for i in (0, 1) for j in (0, 1))
    )
    slow = [ref.segment_segment_distance(*c[0], *c[1]) for c in cases]
    np.testing.assert_allclose(np.sqrt(fast), slow, rtol=0, atol=TOL)


@KERNELS
@given(st.lists(box_cases(), min_size=1, max_size=6))
def test_box_kernels_match_reference(cases: list[Any]) -> None:
    a, b, half = (_cols([c[i] for c in cases]) for i in range(3))
    slow = np.array([ref.segment_box_distance(*c) for c in cases])
    np.testing.assert_allclose(np.sqrt(kernels.segment_box_sq(a, b, half)), slow, rtol=0, atol=TOL)
    point = [ref.point_box_distance(c[0], c[2]) for c in cases]
    np.testing.assert_allclose(np.sqrt(kernels.point_box_sq(a, half)), point, rtol=0, atol=TOL)
    hits = kernels.segment_hits_box(a, b, half)
    np.testing.assert_array_equal(hits, [ref.segment_hits_box(*c) for c in cases])
    assert np.all(slow[hits] <= TOL)


@KERNELS
@given(st.lists(st.tuples(box_cases(), st.floats(0.0, 1.0)), min_size=1, max_size=6))
def test_box_slabs_decide_only_what_they_may(cases: list[Any]) -> None:
    """``beyond`` only when the distance exceeds the reach, ``within`` only when it does
    not (up to rounding); a segment that enters the box is always ``within``."""
    a, b, half = (_cols([c[0][i] for c in cases]) for i in range(3))
    reach = np.array([c[1] for c in cases])
    beyond, within = kernels.segment_box_slabs((a + b) / 2, (b - a) / 2, half, reach)
    distance = np.array([ref.segment_box_distance(*c[0]) for c in cases])
    assert np.all(distance[beyond] > reach[beyond] - TOL)
    assert np.all(distance[within] <= reach[within] + TOL)
    assert not np.any(beyond & within)
    assert np.all(within[kernels.segment_hits_box(a, b, half - TOL)])


@KERNELS
@given(st.lists(cylinder_cases(), min_size=1, max_size=6), st.floats(0.0, 1.0))
def test_cylinder_kernels_match_reference(cases: list[Any], threshold: float) -> None:
    a, b = _cols([c[0] for c in cases]), _cols([c[1] for c in cases])
    radius, half = np.array([c[2] for c in cases]), np.array([c[3] for c in cases])
    slow = np.array([ref.segment_cylinder_distance(*c) for c in cases])
    point = [ref.point_cylinder_distance(c[0], c[2], c[3]) for c in cases]
    np.testing.assert_allclose(
        kernels.point_cylinder_distance(a, radius, half), point, rtol=0, atol=TOL
    )
    lower, upper = kernels.segment_cylinder_bounds(a, b, radius, half)
    assert np.all(lower <= slow + 1e-12) and np.all(upper >= slow - 1e-12)
    assert np.all(upper - lower <= kernels.CYLINDER_TOL_M)
    # with a threshold, the bounds still bracket the distance and decide against it
    lower, upper = kernels.segment_cylinder_bounds(a, b, radius, half, threshold)
    assert np.all(lower <= slow + 1e-12) and np.all(upper >= slow - 1e-12)
    decided = (upper <= threshold) | (lower > threshold) | (upper - lower <= kernels.CYLINDER_TOL_M)
    assert decided.all()
    hits = kernels.segment_hits_cylinder(a, b, radius, half)
    assert np.all(slow[hits] <= TOL)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(points, rpys, halves, points, rpys, halves), min_size=1, max_size=2))
def test_box_box_matches_reference(cases: list[Any]) -> None:
    rot_a = np.array([rpy_matrix(c[1]) for c in cases])
    rot_b = np.array([rpy_matrix(c[4]) for c in cases])
    ca, ha, cb, hb = (_cols([c[i] for c in cases]) for i in (0, 2, 3, 5))
    overlap = kernels.boxes_overlap(ca, rot_a, ha, cb, rot_b, hb)
    d2 = kernels.boxes_distance_sq(ca, rot_a, ha, cb, rot_b, hb)
    for i, c in enumerate(cases):
        args = (c[0], rot_a[i].tolist(), c[2], c[3], rot_b[i].tolist(), c[5])
        assert overlap[i] == ref.boxes_overlap(*args)
        assert math.sqrt(d2[i]) == pytest.approx(ref.boxes_distance(*args), abs=TOL)


def test_kernels_on_hand_made_cases() -> None:
    z = np.zeros((3, 1))
    up = np.array([[0.0], [0.0], [2.0]])
    # a segment crossing a unit box through its interior, and one parallel to a face
    assert kernels.segment_box_sq(_cols([[-2, 0, 0]]), _cols([[2, 0, 0]]), 0.5) == 0.0
    assert kernels.segment_box_sq(_cols([[-2, 0, 1]]), _cols([[2, 0, 1]]), 0.5)[0] == 0.25
    # a zero-length segment is a point
    assert kernels.segment_box_sq(_cols([[1, 1, 1]]), _cols([[1, 1, 1]]), 0.5)[0] == 0.75
    # segments along x beside the unit box: 5 cm off a face, then 3 cm off an edge
    face, edge, along = _cols([[0, 0.55, 0]]), _cols([[0, 0.53, 0.53]]), _cols([[1, 0, 0]])
    slabs = kernels.segment_box_slabs
    assert [v[0] for v in slabs(face, along, 0.5, np.array([0.06]))] == [False, True]
    assert [v[0] for v in slabs(face, along, 0.5, np.array([0.04]))] == [True, False]
    assert [v[0] for v in slabs(edge, along, 0.5, np.array([0.05]))] == [False, False]
    # parallel segments 1 m apart, overlapping or not
    assert kernels.segment_segment_sq(z, up, _cols([[1, 0, 1]]), _cols([[1, 0, 5]]))[0] == 1.0
    assert kernels.segment_segment_sq(z, up, _cols([[1, 0, 3]]), _cols([[1, 0, 5]]))[0] == 2.0
    # a cylinder (r 0.5, half-length 1) pierced along its axis, and missed beside a rim
    assert kernels.segment_hits_cylinder(_cols([[0, 0, -3]]), _cols([[0, 0, 3]]), 0.5, 1.0)[0]
    lower, upper = kernels.segment_cylinder_bounds(
        _cols([[1.5, 0, 3]]), _cols([[1.5, 0, -3]]), 0.5, 1.0
    )
    assert lower[0] == pytest.approx(1.0, abs=1e-9) and upper[0] == pytest.approx(1.0, abs=1e-9)
    # a box inside a cylinder, a cylinder inside a box, a box beside a cap rim
    eye = np.eye(3)
    assert kernels.box_cylinder_overlap(np.zeros(3), eye, np.full(3, 0.1), 1.0, 1.0)
    assert kernels.box_cylinder_overlap(np.zeros(3), eye, np.full(3, 5.0), 1.0, 1.0)
    tilted = rpy_matrix((0.0, math.pi / 4, 0.0))
    assert not kernels.box_cylinder_overlap([1.6, 0, 1.6], tilted, np.full(3, 0.5), 1.0, 1.0)
    assert kernels.box_cylinder_overlap([1.3, 0, 1.3], tilted, np.full(3, 0.5), 1.0, 1.0)


# ------------------------------------------------------------------ pairs vs Coal


@st.composite
def link_capsules(draw: st.DrawFn) -> tuple[FloatArray, FloatArray, float]:
    """A link shape: a capsule (segment end points, radius) or a sphere (equal ends)."""
    a = np.array(draw(points))
    b = a.copy() if draw(st.booleans()) and draw(st.booleans()) else np.array(draw(points))
    return a, b, draw(st.floats(0.01, 0.5))


@st.composite
def obstacles(draw: st.DrawFn) -> Any:
    """An obstacle of any kind the backend handles: boxes and cylinders may be tilted."""
    kind = draw(st.sampled_from(["box", "cylinder", "vertical cylinder", "sphere", "capsule"]))
    centre = draw(points)
    if kind == "box":
        return BoxObstacle(center=centre, size=draw(halves), rpy=draw(rpys))
    if kind in ("cylinder", "vertical cylinder"):
        rpy = draw(rpys) if kind == "cylinder" else (0.0, 0.0, draw(angles))
        return CylinderObstacle(center=centre, radius=draw(lengths), length=draw(lengths), rpy=rpy)
    if kind == "sphere":
        return SphereObstacle(center=centre, radius=draw(lengths))
    return CapsuleObstacle(a=centre, b=draw(points), radius=draw(lengths))


def _coal_tf(transform: FloatArray) -> Any:
    return coal.Transform3s(np.asarray(transform[:3, :3]), np.asarray(transform[:3, 3]))


def _coal_capsule(a: FloatArray, b: FloatArray, radius: float) -> tuple[Any, Any]:
    """Coal shape and placement of a capsule (a sphere when the segment has no length);
    Coal's capsule is centred at its frame origin with its axis along z."""
    length = float(np.linalg.norm(b - a))
    if length == 0.0:
        return coal.Sphere(radius), coal.Transform3s(np.eye(3), a)
    z = (b - a) / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return coal.Capsule(radius, length), coal.Transform3s(
        np.column_stack([x, np.cross(z, x), z]), (a + b) / 2
    )


def _coal_obstacle(ob: Any) -> tuple[Any, Any]:
    if isinstance(ob, BoxObstacle):
        return coal.Box(*ob.size), _coal_tf(ob.transform())
    if isinstance(ob, CylinderObstacle):
        return coal.Cylinder(ob.radius, ob.length), _coal_tf(ob.transform())
    if isinstance(ob, SphereObstacle):
        return coal.Sphere(ob.radius), _coal_tf(ob.transform())
    return _coal_capsule(np.array(ob.a), np.array(ob.b), ob.radius)


def _coal_query(first: tuple[Any, Any], second: tuple[Any, Any]) -> tuple[bool, float]:
    """Coal's collision verdict and distance (negative when penetrating) of two shapes."""
    hit = coal.collide(*first, *second, coal.CollisionRequest(), coal.CollisionResult()) > 0
    result = coal.DistanceResult()
    coal.distance(*first, *second, coal.DistanceRequest(), result)
    return hit, float(result.min_distance)


_NARROW = {
    "box": primitives._boxes,
    "cylinder": primitives._cylinders,
    "sphere": primitives._spheres,
    "capsule": primitives._capsules,
}


def _primitives_pair(a: FloatArray, b: FloatArray, radius: float, ob: Any) -> bool:
    """The backend's decision for one link capsule against one obstacle: the narrow phase
    ``in_collision`` runs on every pair its broad phase lets through."""
    solids = primitives._obstacles(Environment(obstacles=[ob]))
    reach = np.array([radius + CONTACT_TOL_M])
    centre, half = ((a + b) / 2.0)[:, None], ((b - a) / 2.0)[:, None]
    collides = _NARROW[ob.kind](centre, half, reach, solids, np.zeros(1, dtype=np.int64))
    return bool(collides[0])


class _OneShape:
    """A stand-in arm whose one link shape is a given capsule (or sphere) fixed in frame A,
    with A at the origin of the mobile base: at base pose (0, 0, 0) all frames agree."""

    name = "one shape"
    dof = 1
    mount = np.eye(4)

    def __init__(self, a: FloatArray, b: FloatArray, radius: float) -> None:
        kind = ShapeKind.SPHERE if np.array_equal(a, b) else ShapeKind.CAPSULE
        shape = LinkShape("link", 0, kind, tuple(a.tolist()), tuple(b.tolist()), radius)
        self._geometry = RobotGeometry((shape,), base_shapes=(0,))  # no footprint test

    def geometry(self) -> RobotGeometry:
        return self._geometry

    def link_frames(self, q: FloatArray) -> FloatArray:
        return np.tile(np.eye(4), (len(q), 1, 1, 1))


def _pipeline_pair(a: FloatArray, b: FloatArray, radius: float, ob: Any) -> bool:
    """The backend's decision for one link capsule against one obstacle through all of
    ``in_collision``: broad phase, then narrow phase."""
    env = Environment(obstacles=[ob], floor_collision=False)
    backend = _backend(cast(KinematicModel, _OneShape(a, b, radius)), env)
    return bool(backend.in_collision(np.zeros((1, 1)), BasePose(0.0, 0.0))[0])


@COAL
@given(link_capsules(), obstacles())
def test_pairs_never_free_where_coal_collides(capsule: Any, ob: Any) -> None:
    a, b, radius = capsule
    hit, distance = _coal_query(_coal_capsule(a, b, radius), _coal_obstacle(ob))
    ours = _primitives_pair(a, b, radius, ob)
    assert _pipeline_pair(a, b, radius, ob) == ours  # the broad phase culls no contact
    if hit:
        assert ours, f"Coal reports a collision (distance {distance:.3g} m), primitives not"
    if distance > COAL_FREE:
        assert not ours, f"primitives reports a collision {distance:.3g} m from contact"


def _rpy_of(rot: FloatArray) -> Point:
    """Roll, pitch, yaw of a rotation matrix (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = -math.asin(max(-1.0, min(1.0, rot[2, 0])))
    if abs(rot[2, 0]) > 1.0 - 1e-12:  # gimbal lock: only yaw - roll matters, take roll 0
        rpy = (0.0, pitch, math.atan2(-rot[0, 1], rot[1, 1]))
    else:
        rpy = (math.atan2(rot[2, 1], rot[2, 2]), pitch, math.atan2(rot[1, 0], rot[0, 0]))
    assert np.allclose(rpy_matrix(rpy), rot, atol=1e-12)
    return rpy


@st.composite
def touching_pairs(draw: st.DrawFn) -> tuple[Any, Any, float]:
    """A link capsule and an obstacle built at clearance ``gap`` (metres) from it: the
    obstacle lies beyond the plane at ``r + gap`` along a normal ``n`` of the segment,
    and touches that plane right over a point of the segment."""
    a, b, radius = draw(link_capsules())
    gap = draw(st.sampled_from([-1e-6, -1e-8, 0.0, 1e-8, 1e-6]))
    d = b - a
    n = np.array(draw(points))
    n = n - d * (n @ d) / max(d @ d, 1e-300)  # perpendicular to the segment
    if n @ n < 1e-6:
        n = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 * abs(d).max() else [0.0, 1.0, 0.0])
        n = n if n @ n > 0 else np.array([0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    # w: perpendicular to n, horizontal where it can be, so that the frames below keep
    # away from the gimbal lock of roll-pitch-yaw angles
    w = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
    w /= np.linalg.norm(w)
    p = a + draw(st.floats(0.0, 1.0)) * d  # the point of the segment facing the obstacle
    surface = p + n * (radius + gap)
    span = float(np.linalg.norm(d)) + 1.0  # faces and axes wide enough to cover p
    size = draw(st.floats(0.1, 1.0))
    frame = np.column_stack([w, np.cross(n, w), n])  # z axis = n
    kind = draw(st.sampled_from(["box", "cap", "side", "sphere", "capsule"]))
    ob: Any
    if kind == "box":
        centre = tuple((surface + n * size / 2).tolist())
        ob = BoxObstacle(center=centre, size=(span * 2, span * 2, size), rpy=_rpy_of(frame))
    elif kind == "cap":  # a cylinder's flat end facing the link
        centre = tuple((surface + n * size / 2).tolist())
        ob = CylinderObstacle(center=centre, radius=span, length=size, rpy=_rpy_of(frame))
    elif kind == "side":  # a cylinder's side facing the link, its axis along w
        x = n if abs(n[2]) < 0.7 else np.cross(n, w)
        side = np.column_stack([x, np.cross(w, x), w])  # z axis = w
        centre = tuple((surface + n * size).tolist())
        ob = CylinderObstacle(center=centre, radius=size, length=2 * span, rpy=_rpy_of(side))
    elif kind == "sphere":
        ob = SphereObstacle(center=tuple((surface + n * size).tolist()), radius=size)
    else:
        axis = surface + n * size
        ob = CapsuleObstacle(
            a=tuple((axis - span * w).tolist()), b=tuple((axis + span * w).tolist()), radius=size
        )
    return (a, b, radius), ob, gap


@COAL
@given(touching_pairs())
def test_pairs_near_contact(case: Any) -> None:
    """Shapes 1e-6 or 1e-8 m apart, touching, or 1e-8 or 1e-6 m deep: exact verdicts."""
    (a, b, radius), ob, gap = case
    assert gap <= 0.0 or gap > BAND  # outside the band where "collision" is allowed
    ours = _primitives_pair(a, b, radius, ob)
    assert ours == (gap <= 0.0), f"wrong verdict at a clearance of {gap:g} m"
    assert _pipeline_pair(a, b, radius, ob) == ours
    hit, _ = _coal_query(_coal_capsule(a, b, radius), _coal_obstacle(ob))
    if hit:
        assert ours


@COAL
@given(
    st.tuples(coord, coord, angles),
    st.tuples(st.floats(0.1, 2.0), st.floats(0.1, 2.0), st.floats(0.1, 1.5)),
    obstacles(),
)
def test_footprint_matches_coal(pose: Any, size: Any, ob: Any) -> None:
    footprint = Footprint(length_m=size[0], width_m=size[1], height_m=size[2])
    backend = _backend(_wenger(), Environment(obstacles=[ob], floor_collision=False), footprint)
    base = BasePose(*pose)
    body = (coal.Box(*footprint.size), _coal_tf(footprint.box_transform(base.transform())))
    hit, distance = _coal_query(body, _coal_obstacle(ob))
    free = backend.footprint_free(base)
    if hit:
        assert not free, f"Coal reports the footprint colliding (distance {distance:.3g} m)"
    if distance > COAL_FREE:
        assert free, f"footprint reported colliding {distance:.3g} m from the obstacle"


# ------------------------------------------------------------------- end to end


def _robot(**params: Any) -> KinematicModel:
    robot: KinematicModel = load_plugin(
        "baseloc.kinematic_models",
        "analytic_3r",
        {"preset": "wenger_orthogonal", "link_radius_m": 0.1, **params},
    )
    return robot


@functools.cache
def _wenger() -> KinematicModel:
    return _robot()


def _backend(
    robot: KinematicModel, env: Environment, footprint: Footprint | None = None, **params: Any
) -> PrimitivesBackend:
    backend: PrimitivesBackend = load_plugin("baseloc.collision_backends", "primitives", params)
    backend.prepare(robot, footprint or Footprint(), env)
    return backend


def _link_segments(
    robot: KinematicModel, q: FloatArray, base: BasePose
) -> list[tuple[FloatArray, FloatArray, float]]:
    """World end points and radius of every link shape at ``q`` (one configuration)."""
    frames = base.transform() @ robot.mount @ robot.link_frames(q[None])[0]
    out = []
    for shape in robot.geometry().shapes:
        f = frames[shape.frame]
        end = shape.p1 if shape.kind == ShapeKind.CAPSULE else shape.p0
        p0 = f[:3, :3] @ np.array(shape.p0) + f[:3, 3]
        p1 = f[:3, :3] @ np.array(end) + f[:3, 3]
        out.append((p0, p1, shape.radius))
    return out


def _coal_clearance(
    robot: KinematicModel, q: FloatArray, base: BasePose, env: Environment, footprint: Footprint
) -> float:
    """Least signed distance (metres) over every pair the backend checks, by Coal."""
    geometry = robot.geometry()
    segments = _link_segments(robot, q, base)
    shapes = [_coal_capsule(*s) for s in segments]
    body = (coal.Box(*footprint.size), _coal_tf(footprint.box_transform(base.transform())))
    obstacles_ = [_coal_obstacle(ob) for ob in env.obstacles]
    best = math.inf
    for i, shape in enumerate(shapes):
        for ob in obstacles_:
            best = min(best, _coal_query(shape, ob)[1])
        if env.floor_collision:
            best = min(best, min(segments[i][0][2], segments[i][1][2]) - segments[i][2])
        if i not in geometry.base_shapes:
            best = min(best, _coal_query(shape, body)[1])
    for i, j in geometry.self_collision_pairs:
        best = min(best, _coal_query(shapes[i], shapes[j])[1])
    return best


def _random_world(rng: np.random.Generator, n: int, spread: float) -> Environment:
    obs: list[Any] = []
    for i in range(n):
        centre = tuple(rng.uniform([-spread, -spread, 0.2], [spread, spread, 2.8]).tolist())
        rpy = tuple(rng.uniform(-math.pi, math.pi, 3).tolist())
        kind = i % 5
        if kind == 0:
            size = tuple(rng.uniform(0.2, 1.2, 3).tolist())
            obs.append(BoxObstacle(center=centre, size=size, rpy=rpy))
        elif kind in (1, 2):  # tilted, then vertical
            rpy = rpy if kind == 1 else (0.0, 0.0, rpy[2])
            radius, length = float(rng.uniform(0.1, 0.5)), float(rng.uniform(0.3, 2.0))
            obs.append(CylinderObstacle(center=centre, radius=radius, length=length, rpy=rpy))
        elif kind == 3:
            obs.append(SphereObstacle(center=centre, radius=float(rng.uniform(0.1, 0.6))))
        else:
            end = tuple((np.array(centre) + rng.normal(size=3)).tolist())
            obs.append(CapsuleObstacle(a=centre, b=end, radius=float(rng.uniform(0.05, 0.3))))
    return Environment(obstacles=obs, floor_collision=True)


def _agree_with_coal(
    backend: PrimitivesBackend,
    robot: KinematicModel,
    env: Environment,
    footprint: Footprint,
    base: BasePose,
    q: FloatArray,
    margin: float,
) -> list[bool]:
    """Assert that ``backend`` agrees with Coal on every configuration of ``q`` that is
    not within a micrometre of contact; return its verdicts."""
    ours = backend.in_collision(q, base)
    for i in range(len(q)):
        gap = _coal_clearance(robot, q[i], base, env, footprint) - margin
        if abs(gap) > COAL_FREE:
            assert ours[i] == (gap < 0), f"disagrees with Coal {gap:.3g} m from contact"
    return [bool(v) for v in ours]


@pytest.mark.parametrize(
    ("margin", "rpy"), [(0.0, (0.0, 0.0, 0.0)), (0.05, (0.0, 0.0, 0.0)), (0.02, (0.3, -0.2, 0.7))]
)
def test_in_collision_matches_coal_oracle(margin: float, rpy: Point) -> None:
    """Random worlds of every obstacle kind, random bases and configurations, with a
    pedestal standing in the footprint, on a level or a tilted mount."""
    rng = np.random.default_rng(17 if margin else 3)
    robot = _robot(pedestal_m=0.7, mount={"xyz_m": [0.1, 0.0, 1.1], "rpy_rad": list(rpy)})
    footprint = Footprint(length_m=1.2, width_m=0.8, height_m=0.6)
    lo, hi = robot.joint_limits
    verdicts = []
    for _ in range(6):
        env = _random_world(rng, 10, spread=3.5)
        backend = _backend(robot, env, footprint, margin_m=margin)
        base = BasePose(*rng.uniform(-1, 1, 2).tolist(), float(rng.uniform(-3, 3)))
        q = rng.uniform(lo, hi, (60, 3))
        verdicts += _agree_with_coal(backend, robot, env, footprint, base, q, margin)
    assert 0.2 < np.mean(verdicts) < 0.8  # a real mix of free and colliding


_BALLS_URDF = """<?xml version="1.0"?>
<robot name="balls">
  <link name="base"/>
  <link name="l1"><collision><origin xyz="0.5 0 0"/><geometry><sphere radius="0.25"/>
    </geometry></collision></link>
  <link name="l2"><collision><origin xyz="0.5 0 0"/><geometry><sphere radius="0.2"/>
    </geometry></collision></link>
  <link name="l3"><collision><origin xyz="0.6 0 0"/><geometry><sphere radius="0.15"/>
    </geometry></collision></link>
  <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="1 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="1 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="jt" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="1.2 0 0"/>
  </joint>
</robot>
"""


def test_sphere_links_match_coal_oracle(tmp_path: Any) -> None:
    """An arm whose links are balls (a URDF read by the pinocchio model)."""
    urdf = tmp_path / "balls.urdf"
    urdf.write_text(_BALLS_URDF)
    params = {"urdf": str(urdf), "tool_frame": "tool", "task": "position"}
    robot: KinematicModel = load_plugin("baseloc.kinematic_models", "pinocchio", params)
    assert {s.kind for s in robot.geometry().shapes} == {ShapeKind.SPHERE}
    rng = np.random.default_rng(6)
    footprint = Footprint()
    lo, hi = robot.joint_limits
    verdicts = []
    for _ in range(4):
        env = _random_world(rng, 10, spread=2.5)
        backend = _backend(robot, env, footprint)
        base = BasePose(*rng.uniform(-1, 1, 2).tolist(), float(rng.uniform(-3, 3)))
        q = rng.uniform(lo, hi, (60, 3))
        verdicts += _agree_with_coal(backend, robot, env, footprint, base, q, 0.0)
    assert 0.2 < np.mean(verdicts) < 0.8


def _tool(robot: KinematicModel, q: FloatArray, base: BasePose) -> FloatArray:
    return np.asarray((base.transform() @ robot.mount @ robot.forward(q[None])[0])[:3, 3])


def test_link_inside_box_collides_and_far_is_free() -> None:
    robot = _robot()
    q = np.array([0.3, -0.4, 0.8])
    base = BasePose(1.0, 2.0, 0.5)
    tip = tuple(_tool(robot, q, base).tolist())
    inside = BoxObstacle(center=tip, size=(0.3, 0.3, 0.3), rpy=(0.2, 0.3, 0.4))
    far = BoxObstacle(center=(30.0, 0.0, 1.0), size=(1.0, 1.0, 1.0))
    env = Environment(obstacles=[inside, far], floor_collision=False)
    assert _backend(robot, env).in_collision(q[None], base)[0]
    env = Environment(obstacles=[far], floor_collision=False)
    assert not _backend(robot, env).in_collision(q[None], base)[0]


def test_floor() -> None:
    robot = _robot()
    q = np.array([0.0, 1.2, 0.0])
    base = BasePose(0.0, 0.0)
    assert _tool(robot, q, base)[2] < -0.5  # the arm reaches through the floor
    for floor in (True, False):
        env = Environment(floor_collision=floor)
        assert _backend(robot, env).in_collision(q[None], base)[0] == floor


def _only_contact(
    robot: KinematicModel, footprint: Footprint, want: str, rng: np.random.Generator
) -> FloatArray:
    """A configuration whose only contact (by Coal, more than 1 cm deep) is of kind
    ``want``: 'footprint' or 'self' (no obstacles, no floor), or one free by 1 cm."""
    geometry = robot.geometry()
    base = BasePose(0.0, 0.0)
    lo, hi = robot.joint_limits
    body = (coal.Box(*footprint.size), _coal_tf(footprint.box_transform(base.transform())))
    for q in rng.uniform(lo, hi, (5000, 3)):
        shapes = [_coal_capsule(*s) for s in _link_segments(robot, q, base)]
        fp = min(
            _coal_query(s, body)[1] for i, s in enumerate(shapes) if i not in geometry.base_shapes
        )
        own = min(_coal_query(shapes[i], shapes[j])[1] for i, j in geometry.self_collision_pairs)
        if want == "footprint" and fp < -0.01 and own > 0.01:
            return np.asarray(q)
        if want == "self" and own < -0.01 and fp > 0.01:
            return np.asarray(q)
    raise AssertionError(f"no configuration with only a {want} contact")


def test_footprint_and_base_shapes() -> None:
    """A link reaching into the base body collides; the pedestal standing in it does not."""
    robot = _robot(pedestal_m=0.8)  # from the arm base (1 m up) into the body (0.5 m high)
    footprint = Footprint(length_m=2.0, width_m=2.0, height_m=0.5)
    env = Environment(floor_collision=False)
    backend = _backend(robot, env, footprint)
    rng = np.random.default_rng(1)
    q = _only_contact(robot, footprint, "footprint", rng)
    assert backend.in_collision(q[None], BasePose(0.0, 0.0))[0]
    up = np.array([0.0, -1.2, 0.0])  # the arm raised, clear of everything
    assert min(p[2] for s in _link_segments(robot, up, BasePose(0, 0))[1:] for p in s[:2]) > 0.7
    assert not backend.in_collision(up[None], BasePose(0.0, 0.0))[0]


def test_self_collision_pairs() -> None:
    robot = _robot()
    footprint = Footprint()
    backend = _backend(robot, Environment(floor_collision=False), footprint)
    q = _only_contact(robot, footprint, "self", np.random.default_rng(2))
    assert backend.in_collision(q[None], BasePose(0.0, 0.0))[0]


def test_margin() -> None:
    """A ball 5 cm from the tool link: free with a 4 cm margin, colliding with 6 cm."""
    robot = _robot()
    q = np.array([0.4, -0.6, 1.1])
    base = BasePose(0.3, -0.2, 0.5)
    p0, p1, radius = _link_segments(robot, q, base)[-1]
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    normal = np.cross(axis, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    ball = SphereObstacle(center=tuple((p1 + normal * (radius + 0.05 + 0.2)).tolist()), radius=0.2)
    env = Environment(obstacles=[ball], floor_collision=False)
    assert _coal_clearance(robot, q, base, env, Footprint()) == pytest.approx(0.05, abs=1e-6)
    assert not _backend(robot, env, margin_m=0.04).in_collision(q[None], base)[0]
    assert _backend(robot, env, margin_m=0.06).in_collision(q[None], base)[0]


def test_vectorised_equals_one_at_a_time() -> None:
    rng = np.random.default_rng(8)
    robot = _robot(pedestal_m=0.4)
    env = _random_world(rng, 10, spread=3.0)
    backend = _backend(robot, env)
    lo, hi = robot.joint_limits
    q = rng.uniform(lo, hi, (300, 3))
    base = BasePose(0.2, -0.3, 1.0)
    batch = backend.in_collision(q, base)
    single = np.array([backend.in_collision(q[i : i + 1], base)[0] for i in range(len(q))])
    np.testing.assert_array_equal(batch, single)
    assert 0.1 < batch.mean() < 0.9


def _moved(ob: Any, transform: FloatArray) -> Any:
    """Obstacle ``ob`` moved rigidly by a planar ``transform`` (a yaw and a translation)."""
    rot, shift = transform[:3, :3], transform[:3, 3]

    def move(p: Any) -> Point:
        x, y, z = (rot @ np.asarray(p) + shift).tolist()
        return (x, y, z)

    if isinstance(ob, CapsuleObstacle):
        return ob.model_copy(update={"a": move(ob.a), "b": move(ob.b)})
    if isinstance(ob, SphereObstacle):
        return ob.model_copy(update={"center": move(ob.center)})
    return ob.model_copy(
        update={"center": move(ob.center), "rpy": _rpy_of(rot @ rpy_matrix(ob.rpy))}
    )


def test_moving_base_and_obstacles_together_changes_nothing() -> None:
    rng = np.random.default_rng(4)
    robot = _robot(pedestal_m=0.4)
    env = _random_world(rng, 10, spread=3.0)
    lo, hi = robot.joint_limits
    q = rng.uniform(lo, hi, (400, 3))
    start = BasePose(0.0, 0.0, 0.0)
    expected = _backend(robot, env).in_collision(q, start)
    assert 0.1 < expected.mean() < 0.9
    for pose in (BasePose(7.0, -3.0, 0.9), BasePose(-40.0, 25.0, -2.5)):
        moved = Environment(obstacles=[_moved(ob, pose.transform()) for ob in env.obstacles])
        backend = _backend(robot, moved)
        np.testing.assert_array_equal(backend.in_collision(q, pose), expected)
        assert backend.footprint_free(pose) == _backend(robot, env).footprint_free(start)


def test_batches_of_other_sizes() -> None:
    robot = _robot()
    backend = _backend(robot, Environment())
    assert backend.in_collision(np.zeros((0, 3)), BasePose(0, 0)).shape == (0,)
    with pytest.raises(ValueError, match=r"shape \(m, 3\)"):
        backend.in_collision(np.zeros((4, 2)), BasePose(0, 0))


# ------------------------------------------------------------ caches and layouts


def test_kept_base_poses_answer_like_a_fresh_backend() -> None:
    """Placements and footprint verdicts are kept per base pose: whatever was asked before,
    and after more distinct poses than are kept, every answer is the one of a backend that
    has seen no other pose."""
    rng = np.random.default_rng(11)
    robot = _robot(pedestal_m=0.4)
    footprint = Footprint(length_m=1.2, width_m=0.8, height_m=0.6)
    env = _random_world(rng, 10, spread=2.0)
    backend = _backend(robot, env, footprint)
    lo, hi = robot.joint_limits
    q = rng.uniform(lo, hi, (200, 3))
    poses = [BasePose(*rng.uniform(-2, 2, 3).tolist()) for _ in range(5)]
    poses += [BasePose(float(x), 0.5) for x in np.linspace(-2, 2, primitives._CACHED_BASES + 3)]
    order = [0, 1, 0, 2, 1, 0, *range(len(poses)), 3, 4, 0, 1]  # repeats, then evictions
    hits, free = [], []
    for i in order:
        fresh = _backend(robot, env, footprint)
        hit = backend.in_collision(q, poses[i])
        np.testing.assert_array_equal(hit, fresh.in_collision(q, poses[i]))
        assert backend.footprint_free(poses[i]) == fresh.footprint_free(poses[i])
        hits.append(hit.mean())
        free.append(backend.footprint_free(poses[i]))
    assert 0.05 < np.mean(hits) < 0.95 and 0 < sum(free) < len(free)  # a real mix
    assert backend._placed.cache_info().hits > 0
    assert backend._footprint_free.cache_info().hits > 0


def test_prepare_forgets_kept_base_poses() -> None:
    """A new environment on the same backend: no answer comes from the one before."""
    robot = _robot()
    base = BasePose(1.0, 2.0, 0.5)
    q = np.array([[0.3, -0.4, 0.8]])
    tip = tuple(_tool(robot, q[0], base).tolist())
    clear = Environment(
        obstacles=[SphereObstacle(center=(30.0, 0.0, 1.0), radius=0.5)], floor_collision=False
    )
    blocked = Environment(
        obstacles=[
            SphereObstacle(center=tip, radius=0.2),
            BoxObstacle(center=(1.0, 2.0, 0.2), size=(0.4, 0.4, 0.4)),
        ],
        floor_collision=False,
    )
    backend = _backend(robot, clear)
    for env, colliding in ((clear, False), (blocked, True), (clear, False)):
        backend.prepare(robot, Footprint(), env)
        assert backend.in_collision(q, base)[0] == colliding
        assert backend.footprint_free(base) == (not colliding)


def test_kept_tables_are_read_only() -> None:
    backend = _backend(_wenger(), _random_world(np.random.default_rng(5), 5, spread=2.0))
    placed = backend._placed(BasePose(0.1, 0.2, 0.3))
    with pytest.raises(ValueError, match="read-only"):
        placed.limit[0, 0] = 0.0
    with pytest.raises(ValueError, match="read-only"):
        placed.solids.centre[0, 0] = 0.0


class _BatchLast:
    """A robot whose ``link_frames`` keeps the batch axis last in memory (a transposed
    view): the backend must not depend on the layout."""

    def __init__(self, robot: KinematicModel) -> None:
        self._robot = robot

    def __getattr__(self, name: str) -> Any:
        return getattr(self._robot, name)

    def link_frames(self, q: FloatArray) -> FloatArray:
        frames = self._robot.link_frames(q)
        return np.ascontiguousarray(frames.transpose(1, 2, 3, 0)).transpose(3, 0, 1, 2)


def test_frames_in_any_memory_layout() -> None:
    rng = np.random.default_rng(9)
    robot = _robot(pedestal_m=0.4, mount={"xyz_m": [0.0, 0.1, 1.0], "rpy_rad": [0.1, 0.0, 0.4]})
    env = _random_world(rng, 10, spread=3.0)
    q = rng.uniform(*robot.joint_limits, (300, 3))
    base = BasePose(0.2, -0.3, 1.0)
    expected = _backend(robot, env).in_collision(q, base)
    assert 0.1 < expected.mean() < 0.9
    batch_last = _backend(cast(KinematicModel, _BatchLast(robot)), env)
    np.testing.assert_array_equal(batch_last.in_collision(q, base), expected)


# ------------------------------------------------------------------ set-up and errors


def test_tags_and_params() -> None:
    backend = load_plugin("baseloc.collision_backends", "primitives")
    tags = backend.tags()
    assert tags.exact and not tags.needs_urdf
    assert tags.obstacle_kinds == {"box", "cylinder", "sphere", "capsule"}
    assert tags.link_shape_kinds == {"capsule", "sphere"}
    assert backend.params.margin_m == 0.0
    with pytest.raises(ConfigError, match="margin_m"):
        load_plugin("baseloc.collision_backends", "primitives", {"margin_m": -0.1})
    with pytest.raises(ConfigError, match="margin"):
        load_plugin("baseloc.collision_backends", "primitives", {"margin": 0.1})


def test_queries_before_prepare_fail() -> None:
    backend = load_plugin("baseloc.collision_backends", "primitives")
    with pytest.raises(RuntimeError, match="prepare"):
        backend.in_collision(np.zeros((1, 3)), BasePose(0.0, 0.0))
    with pytest.raises(RuntimeError, match="prepare"):
        backend.footprint_free(BasePose(0.0, 0.0))


@pytest.mark.parametrize(
    "obstacle",
    [
        MeshObstacle(name="engine block", file="block.stl"),
        PointCloudObstacle(file="scan.npy", resolution_m=0.05),
    ],
)
def test_unsupported_obstacles_are_named(obstacle: Any) -> None:
    env = Environment(obstacles=[SphereObstacle(center=(5, 5, 1), radius=0.1), obstacle])
    label = env.obstacle_label(1)
    backend = load_plugin("baseloc.collision_backends", "primitives")
    with pytest.raises(ConfigError, match=f"Obstacle '{label}' is a {obstacle.kind}") as err:
        backend.prepare(_robot(), Footprint(), env)
    assert "collision: {plugin: coal}" in str(err.value)


def test_mesh_links_are_refused() -> None:
    ur5 = load_plugin("baseloc.kinematic_models", "pinocchio", {"robot": "ur5", "task": "pose"})
    backend = load_plugin("baseloc.collision_backends", "primitives")
    with pytest.raises(ConfigError, match=r"Link shape 'base_link_0' .* is a mesh") as err:
        backend.prepare(ur5, Footprint(), Environment())
    assert "collision: {plugin: coal}" in str(err.value)


def test_culling_by_the_arms_extent_changes_nothing() -> None:
    """Obstacles beyond the arm's extent are skipped; the verdicts equal an unculled run."""
    from baseloc_plugins.kinematics.analytic_3r import Analytic3R

    class Unbounded(Analytic3R):
        @property
        def extent_m(self) -> None:
            return None

    params = {"preset": "wenger_orthogonal", "link_radius_m": 0.1}
    rng = np.random.default_rng(5)
    obstacles = [
        BoxObstacle(
            name=f"b{i}",
            center=tuple(rng.uniform([-12, -12, 0.5], [12, 12, 2.0])),
            size=(1.0, 1.0, 1.0),
        )
        for i in range(60)
    ]
    env = Environment(obstacles=obstacles, floor_collision=True)
    results = []
    for cls in (Analytic3R, Unbounded):
        robot = cls(params)
        robot.setup()
        backend = load_plugin("baseloc.collision_backends", "primitives", {})
        backend.prepare(robot, Footprint(), env)
        q = np.random.default_rng(1).uniform(-np.pi, np.pi, (3000, 3))
        results.append(
            [backend.in_collision(q, BasePose(x, 0.3 * x, 0.1 * x)) for x in (-6.0, 0.0, 6.0)]
        )
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(r.any() for r in results[0]) and not all(r.all() for r in results[0])
