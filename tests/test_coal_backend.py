"""The ``coal`` collision backend: agreement with ``primitives``, every obstacle kind, the
URDF robot path (UR5 meshes, SRDF pairs), point-cloud reading and clear errors."""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin
import pytest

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
from baseloc_core.errors import ConfigError, PluginError
from baseloc_core.interfaces import CollisionBackend, KinematicModel, KinematicTags
from baseloc_core.registry import load_plugin
from baseloc_core.testing import check_plugin
from baseloc_core.types import BasePose, FloatArray, IKTargets, UrdfDescription
from baseloc_plugins.collision._coal_prefilter import sphere_centres, undecided
from baseloc_plugins.collision._coal_robot import load_arm
from baseloc_plugins.collision._coal_shapes import collision_mesh
from baseloc_plugins.collision._coal_spheres import sphere_cover
from baseloc_plugins.collision._pointcloud import PointCloudError, read_points
from baseloc_plugins.collision.coal_backend import _CULL_SLACK_M, CoalBackend, _joint_map
from baseloc_plugins.kinematics.analytic_3r import Analytic3R

DATA = Path(__file__).resolve().parent / "data"
SHARE = Path(pin.__file__).resolve().parents[4] / "share"  # cmeel.prefix/share
UR_DIR = SHARE / "example-robot-data" / "robots" / "ur_description"
needs_ur5_files = pytest.mark.skipif(
    not UR_DIR.is_dir(), reason=f"example-robot-data's UR5 is not under {SHARE}"
)
UR5_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)


# ------------------------------------------------------------------------------ helpers


_ROBOTS: dict[str, KinematicModel] = {}


def _robot(**params: Any) -> KinematicModel:
    """The wenger_orthogonal arm (0.1 m links unless told), set up once per params."""
    full = {"preset": "wenger_orthogonal", "link_radius_m": 0.1, **params}
    key = json.dumps(full, sort_keys=True)
    if key not in _ROBOTS:
        _ROBOTS[key] = load_plugin("baseloc.kinematic_models", "analytic_3r", full)
    return _ROBOTS[key]


def _backend(
    name: str,
    robot: KinematicModel,
    env: Environment,
    footprint: Footprint | None = None,
    **params: Any,
) -> CollisionBackend:
    backend: CollisionBackend = load_plugin("baseloc.collision_backends", name, params)
    backend.prepare(robot, footprint or Footprint(), env)
    return backend


def _random_q(robot: KinematicModel, n: int, rng: np.random.Generator) -> FloatArray:
    lo, hi = robot.joint_limits
    return np.asarray(rng.uniform(lo, hi, (n, robot.dof)))


def _random_base(rng: np.random.Generator, half_width: float) -> BasePose:
    """A base pose in the square of half side ``half_width`` (metres), any heading."""
    x, y = rng.uniform(-half_width, half_width, 2)
    return BasePose(float(x), float(y), float(rng.uniform(-3, 3)))


def _random_obstacles(rng: np.random.Generator, n: int, spread: float = 4.0) -> list[Any]:
    out: list[Any] = []
    for i in range(n):
        kind = int(rng.integers(4))
        c = tuple(rng.uniform([-spread, -spread, 0.0], [spread, spread, 3.0]).tolist())
        rpy = tuple(rng.uniform(-math.pi, math.pi, 3).tolist())
        if kind == 0:
            size = tuple(rng.uniform(0.2, 1.5, 3).tolist())
            out.append(BoxObstacle(name=f"box{i}", center=c, size=size, rpy=rpy))
        elif kind == 1:
            out.append(
                CylinderObstacle(
                    name=f"cyl{i}",
                    center=c,
                    radius=float(rng.uniform(0.1, 0.6)),
                    length=float(rng.uniform(0.2, 2.0)),
                    rpy=rpy,
                )
            )
        elif kind == 2:
            out.append(
                SphereObstacle(name=f"ball{i}", center=c, radius=float(rng.uniform(0.1, 0.8)))
            )
        else:
            b = tuple((np.array(c) + rng.normal(size=3)).tolist())
            out.append(
                CapsuleObstacle(name=f"pipe{i}", a=c, b=b, radius=float(rng.uniform(0.05, 0.4)))
            )
    return out


def _coal_tf(transform: FloatArray) -> Any:
    return coal.Transform3s(np.asarray(transform[:3, :3]), np.asarray(transform[:3, 3]))


def _segment_tf(p0: FloatArray, p1: FloatArray) -> Any:
    """Transform putting a z-axis shape centred at the origin onto the segment p0 -> p1."""
    axis = p1 - p0
    z = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return coal.Transform3s(np.column_stack([x, np.cross(z, x), z]), (p0 + p1) / 2)


def _obstacle_shape(ob: Any) -> tuple[Any, Any]:
    if isinstance(ob, BoxObstacle):
        return coal.Box(*ob.size), _coal_tf(ob.transform())
    if isinstance(ob, CylinderObstacle):
        return coal.Cylinder(ob.radius, ob.length), _coal_tf(ob.transform())
    if isinstance(ob, SphereObstacle):
        return coal.Sphere(ob.radius), _coal_tf(ob.transform())
    assert isinstance(ob, CapsuleObstacle)
    a, b = np.array(ob.a), np.array(ob.b)
    return coal.Capsule(ob.radius, ob.length), _segment_tf(a, b)


def _clearance(
    robot: KinematicModel, q: FloatArray, base: BasePose, env: Environment, footprint: Footprint
) -> float:
    """Smallest signed distance (metres) over every pair a backend must check, computed
    independently of both backends: the model's capsules against Coal primitives."""
    geo = robot.geometry()
    frames = base.transform() @ robot.mount @ robot.link_frames(q[None])[0]
    segments = []
    for shape in geo.shapes:
        f = frames[shape.frame]
        p0 = f[:3, :3] @ np.array(shape.p0) + f[:3, 3]
        p1 = f[:3, :3] @ np.array(shape.p1) + f[:3, 3]
        segments.append((p0, p1, shape.radius))

    def dist(a: tuple[Any, Any], b: tuple[Any, Any]) -> float:
        result = coal.DistanceResult()
        coal.distance(a[0], a[1], b[0], b[1], coal.DistanceRequest(), result)
        return float(result.min_distance)

    capsules = [
        (coal.Capsule(r, float(np.linalg.norm(p1 - p0))), _segment_tf(p0, p1))
        for p0, p1, r in segments
    ]
    fp = (coal.Box(*footprint.size), _coal_tf(footprint.box_transform(base.transform())))
    best = math.inf
    for i, cap in enumerate(capsules):
        for ob in env.obstacles:
            best = min(best, dist(cap, _obstacle_shape(ob)))
        if env.floor_collision:
            p0, p1, r = segments[i]
            best = min(best, min(p0[2], p1[2]) - r)
        if i not in geo.base_shapes:
            best = min(best, dist(cap, fp))
    for i, j in geo.self_collision_pairs:
        best = min(best, dist(capsules[i], capsules[j]))
    return best


def _tool_point(robot: KinematicModel, q: FloatArray, base: BasePose) -> FloatArray:
    return np.asarray((base.transform() @ robot.mount @ robot.forward(q[None])[0])[:3, 3])


class _NoUrdf(Analytic3R):
    """The analytic arm with URDF export switched off."""

    def tags(self) -> KinematicTags:
        return replace(super().tags(), exports_urdf=False)


# --------------------------------------------------------------------------- contract


def test_contract_kit_passes() -> None:
    passed = check_plugin(load_plugin("baseloc.collision_backends", "coal"))
    assert "collision_vectorised_matches_single" in passed and "footprint" in passed


def test_tags() -> None:
    tags = load_plugin("baseloc.collision_backends", "coal").tags()
    assert tags.exact and tags.needs_urdf
    assert {"mesh", "point_cloud", "box", "capsule"} <= tags.obstacle_kinds
    assert "mesh" in tags.link_shape_kinds


def test_needs_a_urdf_model() -> None:
    robot = _NoUrdf({"preset": "wenger_orthogonal"})
    robot.setup()
    backend = load_plugin("baseloc.collision_backends", "coal")
    with pytest.raises(ConfigError, match="needs a kinematic model that exports URDF"):
        backend.prepare(robot, Footprint(), Environment())


def test_queries_before_prepare_fail() -> None:
    backend = load_plugin("baseloc.collision_backends", "coal")
    with pytest.raises(RuntimeError, match="prepare"):
        backend.footprint_free(BasePose(0.0, 0.0))


def test_params_are_validated() -> None:
    with pytest.raises(ConfigError, match="num_threads"):
        load_plugin("baseloc.collision_backends", "coal", {"num_threads": 0})


# ----------------------------------------------------------------- agreement (primitives)


@pytest.mark.parametrize("margin", [0.0, 0.05])
def test_agrees_with_primitives_on_random_worlds(margin: float) -> None:
    rng = np.random.default_rng(11 if margin else 7)
    robot = _robot(mount={"xyz_m": [0.0, 0.0, 1.2]})
    footprint = Footprint(length_m=1.2, width_m=0.9, height_m=0.6)
    n_hits = n_total = 0
    for _ in range(12):
        env = Environment(obstacles=_random_obstacles(rng, 7), floor_collision=True)
        prim = _backend("primitives", robot, env, footprint, margin_m=margin)
        exact = _backend("coal", robot, env, footprint, margin_m=margin)
        for _ in range(2):
            base = _random_base(rng, 1.5)
            q = _random_q(robot, 800, rng)
            a, b = prim.in_collision(q, base), exact.in_collision(q, base)
            for i in np.flatnonzero(a != b):
                gap = _clearance(robot, q[i], base, env, footprint) - margin
                assert abs(gap) < 1e-6, f"backends disagree {gap:.3g} m away from contact"
            n_hits += int(a.sum())
            n_total += len(q)
    assert 0.2 < n_hits / n_total < 0.8  # a real mix of free and colliding configurations


def test_footprint_agrees_with_primitives() -> None:
    rng = np.random.default_rng(5)
    robot = _robot()
    footprint = Footprint(length_m=1.2, width_m=0.9, height_m=0.6)
    results = []
    for _ in range(10):
        env = Environment(obstacles=_random_obstacles(rng, 8, spread=2.5), floor_collision=True)
        prim = _backend("primitives", robot, env, footprint)
        exact = _backend("coal", robot, env, footprint)
        for _ in range(20):
            base = _random_base(rng, 2.5)
            free = prim.footprint_free(base)
            assert exact.footprint_free(base) == free
            results.append(free)
    assert 0.2 < np.mean(results) < 0.9


@pytest.mark.parametrize("offset", [1e-5, -1e-5])
@pytest.mark.parametrize("kind", ["sphere", "box", "cylinder", "capsule"])
def test_near_contact_is_exact(kind: str, offset: float) -> None:
    """An obstacle 10 micrometres from the tool link, outside or inside: both backends are
    right about it."""
    robot = _robot()
    q = np.array([0.4, -0.6, 1.1])
    base = BasePose(0.3, -0.2, 0.5)
    frames = base.transform() @ robot.mount @ robot.link_frames(q[None])[0]
    tool = next(s for s in robot.geometry().shapes if s.name == "link3_tool")
    f = frames[tool.frame]
    p0, p1 = (f[:3, :3] @ np.array(p) + f[:3, 3] for p in (tool.p0, tool.p1))
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    normal = np.cross(axis, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    if normal @ ((p0 + p1) / 2 - frames[2][:3, 3]) < 0:
        normal = -normal  # away from the elbow
    touch = (p0 + p1) / 2 + normal * (tool.radius + offset)  # point facing the link surface
    rot = np.column_stack([axis, np.cross(normal, axis), normal])  # z axis = normal
    rpy = (
        math.atan2(rot[2, 1], rot[2, 2]),
        -math.asin(rot[2, 0]),
        math.atan2(rot[1, 0], rot[0, 0]),
    )
    ob: Any
    if kind == "sphere":
        ob = SphereObstacle(name="s", center=tuple((touch + 0.3 * normal).tolist()), radius=0.3)
    elif kind == "box":
        centre = touch + 0.2 * normal
        ob = BoxObstacle(name="b", center=tuple(centre.tolist()), size=(0.5, 0.5, 0.4), rpy=rpy)
    elif kind == "cylinder":  # flat end facing the link
        centre = touch + 0.25 * normal
        ob = CylinderObstacle(
            name="c", center=tuple(centre.tolist()), radius=0.3, length=0.5, rpy=rpy
        )
    else:  # a pipe parallel to the link
        a = touch + 0.2 * normal - 0.3 * axis
        b = touch + 0.2 * normal + 0.3 * axis
        ob = CapsuleObstacle(name="p", a=tuple(a.tolist()), b=tuple(b.tolist()), radius=0.2)
    env = Environment(obstacles=[ob], floor_collision=True)
    footprint = Footprint()
    assert _clearance(robot, q, base, env, footprint) == pytest.approx(offset, abs=1e-9)
    expected = offset < 0
    for name in ("primitives", "coal"):
        assert _backend(name, robot, env, footprint).in_collision(q[None], base)[0] == expected


def test_same_answers_with_more_threads() -> None:
    rng = np.random.default_rng(3)
    robot = _robot()
    env = Environment(obstacles=_random_obstacles(rng, 6), floor_collision=True)
    q = _random_q(robot, 3000, rng)
    base = BasePose(0.2, 0.1, 0.3)
    one = _backend("coal", robot, env, num_threads=1).in_collision(q, base)
    two = _backend("coal", robot, env, num_threads=3).in_collision(q, base)
    np.testing.assert_array_equal(one, two)


def test_culling_keeps_obstacles_in_reach() -> None:
    """Obstacles spread over a hall, far from most bases: the same backend moved from base
    to base (the set of obstacles in reach changes) agrees with primitives at every one."""
    rng = np.random.default_rng(9)
    robot = _robot()
    env = Environment(obstacles=_random_obstacles(rng, 30, spread=20.0), floor_collision=True)
    prim = _backend("primitives", robot, env)
    exact = _backend("coal", robot, env)
    q = _random_q(robot, 400, rng)
    for _ in range(15):
        base = _random_base(rng, 20)
        np.testing.assert_array_equal(prim.in_collision(q, base), exact.in_collision(q, base))


def test_empty_batch_and_bad_shape() -> None:
    robot = _robot()
    backend = _backend("coal", robot, Environment())
    assert backend.in_collision(np.zeros((0, 3)), BasePose(0, 0)).shape == (0,)
    with pytest.raises(ValueError, match="shape"):
        backend.in_collision(np.zeros((4, 2)), BasePose(0, 0))


def test_no_floor_when_disabled() -> None:
    robot = _robot()
    q = np.array([0.0, 1.2, 0.0])
    base = BasePose(0.0, 0.0)
    assert _tool_point(robot, q, base)[2] < -0.5  # the arm reaches through the floor
    for floor in (True, False):
        env = Environment(floor_collision=floor)
        assert _backend("coal", robot, env).in_collision(q[None], base)[0] == floor
        assert _backend("primitives", robot, env).in_collision(q[None], base)[0] == floor


# -------------------------------------------------------------------- meshes and clouds


def _write_obj(path: Path, vertices: FloatArray, faces: list[tuple[int, int, int]]) -> Path:
    lines = ["v " + " ".join(repr(float(c)) for c in v) for v in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_dae(path: Path, vertices: FloatArray, faces: list[tuple[int, int, int]]) -> Path:
    """A minimal COLLADA 1.4 document of one triangle mesh."""
    flat = " ".join(repr(float(v)) for v in vertices.ravel())
    idx = " ".join(str(i) for f in faces for i in f)
    path.write_text(
        '<?xml version="1.0"?>\n'
        '<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">\n'
        '<asset><unit meter="1"/><up_axis>Z_UP</up_axis></asset>\n'
        '<library_geometries><geometry id="g"><mesh>\n'
        f'<source id="p"><float_array id="pa" count="{vertices.size}">{flat}</float_array>\n'
        f'<technique_common><accessor source="#pa" count="{len(vertices)}" stride="3">'
        '<param name="X" type="float"/><param name="Y" type="float"/>'
        '<param name="Z" type="float"/></accessor></technique_common></source>\n'
        '<vertices id="v"><input semantic="POSITION" source="#p"/></vertices>\n'
        f'<triangles count="{len(faces)}"><input semantic="VERTEX" source="#v" offset="0"/>'
        f"<p>{idx}</p></triangles>\n"
        "</mesh></geometry></library_geometries>\n"
        '<library_visual_scenes><visual_scene id="s"><node id="n">'
        '<instance_geometry url="#g"/></node></visual_scene></library_visual_scenes>\n'
        '<scene><instance_visual_scene url="#s"/></scene>\n'
        "</COLLADA>\n"
    )
    return path


_CUBE = np.array(list(itertools.product([-0.5, 0.5], repeat=3)))
_CUBE_FACES = [
    (0, 1, 3),
    (0, 3, 2),
    (4, 6, 7),
    (4, 7, 5),
    (0, 4, 5),
    (0, 5, 1),
    (2, 3, 7),
    (2, 7, 6),
    (0, 2, 6),
    (0, 6, 4),
    (1, 5, 7),
    (1, 7, 3),
]


@pytest.mark.parametrize("fmt", ["stl", "obj", "dae"])
def test_mesh_obstacle(fmt: str, tmp_path: Path) -> None:
    """A 0.4 m cube (scaled unit-cube mesh) around the tool point collides; moved 1 m
    sideways it does not."""
    if fmt == "stl":
        path = DATA / "cube.stl"
    elif fmt == "obj":
        path = _write_obj(tmp_path / "cube.obj", _CUBE, _CUBE_FACES)
    else:
        path = _write_dae(tmp_path / "cube.dae", _CUBE, _CUBE_FACES)
    robot = _robot()
    q = np.array([0.3, -0.4, 0.9])
    base = BasePose(0.5, 0.2, -0.3)
    tip = _tool_point(robot, q, base)
    for shift, expected in ((0.0, True), (1.0, False)):
        ob = MeshObstacle(
            name="crate",
            file=path,
            scale=(0.4, 0.4, 0.4),
            position=(float(tip[0]), float(tip[1] + shift), float(tip[2])),
            rpy=(0.1, 0.2, 0.3),
        )
        env = Environment(obstacles=[ob], floor_collision=False)
        backend = _backend("coal", robot, env)
        assert backend.in_collision(q[None], base)[0] == expected


def test_flat_mesh_still_collides(tmp_path: Path) -> None:
    """A wall of zero thickness (one quad): Pinocchio's broad phase would drop it."""
    quad = np.array([[0.0, -1.0, -1.0], [0.0, 1.0, -1.0], [0.0, 1.0, 1.0], [0.0, -1.0, 1.0]])
    path = _write_obj(tmp_path / "wall.obj", quad, [(0, 1, 2), (0, 2, 3)])
    robot = _robot()
    q = np.array([0.3, -0.4, 0.9])
    base = BasePose(0.0, 0.0)
    tip = _tool_point(robot, q, base)
    env = Environment(
        obstacles=[MeshObstacle(name="wall", file=path, position=tuple(tip))], floor_collision=False
    )
    assert _backend("coal", robot, env).in_collision(q[None], base)[0]
    mesh = coal.MeshLoader().load(str(path), np.ones(3))
    padded = collision_mesh(mesh)
    assert padded.num_tris == mesh.num_tris and padded.aabb_local.volume() > 0


def test_mesh_footprint(tmp_path: Path) -> None:
    robot = _robot()
    ob = MeshObstacle(name="crate", file=DATA / "cube.stl", position=(1.5, 0.0, 0.5))
    backend = _backend("coal", robot, Environment(obstacles=[ob]))
    assert not backend.footprint_free(BasePose(1.2, 0.0))
    assert backend.footprint_free(BasePose(0.0, 0.0))


def test_missing_and_broken_mesh_files(tmp_path: Path) -> None:
    robot = _robot()
    missing = MeshObstacle(name="ghost crate", file=tmp_path / "nope.stl")
    with pytest.raises(ConfigError, match=r"ghost crate.*does not exist|does not exist.*ghost"):
        _backend("coal", robot, Environment(obstacles=[missing]))
    broken = tmp_path / "broken.stl"
    broken.write_text("this is not a mesh\n")
    bad = MeshObstacle(name="bad crate", file=broken)
    with pytest.raises(ConfigError, match="bad crate") as info:
        _backend("coal", robot, Environment(obstacles=[bad]))
    assert "broken.stl" in str(info.value) and "cannot be read" in str(info.value)


def _cloud_points() -> FloatArray:
    g = np.arange(4) * 0.1
    return np.array(list(itertools.product(g, g, g)))


@pytest.mark.parametrize("fmt", ["ply", "xyz", "npy"])
def test_point_cloud_obstacle(fmt: str, tmp_path: Path) -> None:
    """A 4x4x4 grid cloud (0.1 m apart, yawed) as an OcTree at 0.05 m: a thin arm whose tool
    point is a point of the cloud collides; with the cloud lifted 0.6 m it does not."""
    points = _cloud_points()
    if fmt == "ply":
        path = DATA / "cloud.ply"
    elif fmt == "xyz":
        path = tmp_path / "cloud.xyz"
        path.write_text("\n".join(" ".join(repr(float(v)) for v in p) for p in points) + "\n")
    else:
        path = tmp_path / "cloud.npy"
        np.save(path, points)
    robot = _robot(link_radius_m=0.01)
    q = np.array([0.2, -0.5, 0.8])
    base = BasePose(0.4, -0.3, 0.2)
    tip = _tool_point(robot, q, base)
    yaw = 0.7
    cloud_rot = np.array(
        [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0, 0, 1]]
    )
    origin = tip - cloud_rot @ points[27]  # the tool point is cloud point 27
    for lift, expected in ((0.0, True), (0.6, False)):
        ob = PointCloudObstacle(
            name="scan",
            file=path,
            resolution_m=0.05,
            position=(float(origin[0]), float(origin[1]), float(origin[2] + lift)),
            rpy=(0.0, 0.0, yaw),
        )
        env = Environment(obstacles=[ob], floor_collision=False)
        assert _backend("coal", robot, env).in_collision(q[None], base)[0] == expected


def test_point_clouds_need_octomap(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(coal, "WITH_OCTOMAP", False)
    backend = load_plugin("baseloc.collision_backends", "coal")
    assert "point_cloud" not in backend.tags().obstacle_kinds
    ob = PointCloudObstacle(name="scan", file=DATA / "cloud.ply", resolution_m=0.1)
    with pytest.raises(ConfigError, match=r"'scan' is a point cloud.*without OctoMap"):
        backend.prepare(_robot(), Footprint(), Environment(obstacles=[ob]))


def test_missing_and_broken_point_clouds(tmp_path: Path) -> None:
    robot = _robot()
    missing = PointCloudObstacle(name="lidar scan", file=tmp_path / "none.ply", resolution_m=0.1)
    with pytest.raises(ConfigError, match="lidar scan") as info:
        _backend("coal", robot, Environment(obstacles=[missing]))
    assert "none.ply" in str(info.value) and "does not exist" in str(info.value)
    broken = tmp_path / "broken.npy"
    np.save(broken, np.zeros((5, 2)))
    bad = PointCloudObstacle(name="old scan", file=broken, resolution_m=0.1)
    with pytest.raises(ConfigError, match=r"old scan.*broken\.npy.*shape \(5, 2\)"):
        _backend("coal", robot, Environment(obstacles=[bad]))


def test_vectorised_matches_single_with_every_kind() -> None:
    rng = np.random.default_rng(2)
    robot = _robot()
    obstacles = [
        *_random_obstacles(rng, 4, spread=3.0),
        MeshObstacle(name="crate", file=DATA / "cube.stl", position=(1.0, 2.0, 1.0)),
        PointCloudObstacle(
            name="scan", file=DATA / "cloud.ply", resolution_m=0.1, position=(-2.0, 1.0, 0.8)
        ),
    ]
    backend = _backend("coal", robot, Environment(obstacles=obstacles))
    q = _random_q(robot, 60, rng)
    base = BasePose(0.1, 0.2, 0.3)
    batch = backend.in_collision(q, base)
    single = [backend.in_collision(q[i : i + 1], base)[0] for i in range(len(q))]
    np.testing.assert_array_equal(batch, single)
    assert 0 < batch.sum() < len(q)


# ----------------------------------------------------------------------- point clouds


def _ply_bytes(points: FloatArray, fmt: str) -> bytes:
    order = {"binary_little_endian": "<", "binary_big_endian": ">"}.get(fmt, "")
    header = (
        f"ply\nformat {fmt} 1.0\ncomment made by a test\nelement camera 1\n"
        "property float fov\n"
        f"element vertex {len(points)}\nproperty double x\nproperty double y\n"
        "property double z\nproperty uchar intensity\n"
        "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
    ).encode()
    if not order:
        rows = "".join(" ".join(repr(float(v)) for v in p) + " 7\n" for p in points)
        body = "0.5\n" + rows + "3 0 1 2\n"
        return header + body.encode()
    vertex = np.zeros(len(points), dtype=[("p", order + "f8", 3), ("i", "u1")])
    vertex["p"] = points
    face = np.array([3], dtype="u1").tobytes() + np.array([0, 1, 2], dtype=order + "i4").tobytes()
    return header + np.array([0.5], dtype=order + "f4").tobytes() + vertex.tobytes() + face


@pytest.mark.parametrize("fmt", ["ascii", "binary_little_endian", "binary_big_endian"])
def test_read_ply(fmt: str, tmp_path: Path) -> None:
    points = np.random.default_rng(0).normal(size=(17, 3))
    path = tmp_path / "c.ply"
    path.write_bytes(_ply_bytes(points, fmt))
    np.testing.assert_array_equal(read_points(path), points)


def test_read_committed_ply() -> None:
    np.testing.assert_allclose(read_points(DATA / "cloud.ply"), _cloud_points(), atol=1e-7)


def test_read_xyz_and_npy(tmp_path: Path) -> None:
    xyz = tmp_path / "c.xyz"
    xyz.write_text("# x y z r g b\n1, 2, 3, 9, 9, 9\n\n4 5 6\nnan 1 2\n")
    np.testing.assert_array_equal(read_points(xyz), [[1, 2, 3], [4, 5, 6]])
    npy = tmp_path / "c.npy"
    np.save(npy, np.array([[1.0, 2.0, 3.0, 0.5], [np.inf, 0, 0, 0]], dtype=np.float32))
    np.testing.assert_array_equal(read_points(npy), [[1, 2, 3]])


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("a.ply", b"plx\n", "not a PLY file"),
        (
            "b.ply",
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
            "no y, z property",
        ),
        (
            "c.ply",
            b"ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty float x\n"
            b"property float y\nproperty float z\nend_header\n\x00\x00",
            "needs 60 bytes",
        ),
        ("d.ply", b"ply\nformat ascii 1.0\nelement vertex 1\n", "no 'end_header'"),
        ("d2.ply", b"ply\nformat ascii 1.0\nelement vertex many\nend_header\n", "malformed"),
        ("d3.npy", b"\x93NUMPY garbage", "not a plain NPY array"),
        ("e.xyz", b"1 2\n", "expected x y z"),
        ("f.xyz", b"1 2 three\n", "line 1"),
        ("g.xyz", b"# nothing\n", "no point"),
        ("h.pcd", b"", "ending"),
    ],
)
def test_point_file_errors(name: str, content: bytes, message: str, tmp_path: Path) -> None:
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(PointCloudError, match=message):
        read_points(path)


def test_point_file_missing(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        read_points(tmp_path / "absent.ply")


# ------------------------------------------------------------------- the URDF robot path


def _ur5_description(srdf: bool = True) -> UrdfDescription:
    return UrdfDescription(
        urdf_xml=(UR_DIR / "urdf" / "ur5_robot.urdf").read_text(),
        srdf_xml=(UR_DIR / "srdf" / "ur5.srdf").read_text() if srdf else None,
        package_dirs=(str(SHARE),),
        joint_names=UR5_JOINTS,
        tool_frame="tool0",
    )


def _pair_names(arm: Any) -> set[frozenset[str]]:
    objects = arm.geometry.geometryObjects
    return {
        frozenset((objects[p.first].name, objects[p.second].name))
        for p in arm.geometry.collisionPairs
    }


@needs_ur5_files
def test_ur5_self_pairs_follow_the_srdf() -> None:
    arm = load_arm(_ur5_description(), "ur5")
    names = _pair_names(arm)
    assert frozenset(("shoulder_link_0", "upper_arm_link_0")) not in names  # SRDF: disabled
    assert frozenset(("wrist_1_link_0", "wrist_3_link_0")) not in names  # SRDF: disabled
    assert frozenset(("base_link_0", "forearm_link_0")) in names
    assert frozenset(("upper_arm_link_0", "wrist_2_link_0")) in names
    assert frozenset(("wrist_3_link_0", "ee_link_0")) not in names  # same body
    assert len(names) == 17


@needs_ur5_files
def test_ur5_without_srdf_drops_adjacent_links() -> None:
    arm = load_arm(_ur5_description(srdf=False), "ur5")
    names = _pair_names(arm)
    assert frozenset(("shoulder_link_0", "upper_arm_link_0")) not in names  # adjacent
    assert frozenset(("base_link_0", "shoulder_link_0")) not in names  # adjacent
    assert frozenset(("wrist_1_link_0", "wrist_3_link_0")) in names  # two joints apart
    assert frozenset(("base_link_0", "upper_arm_link_0")) in names


@needs_ur5_files
def test_ur5_extent_bounds_every_mesh_vertex() -> None:
    arm = load_arm(_ur5_description(), "ur5")
    model, geometry = arm.model, arm.geometry
    data, gdata = model.createData(), geometry.createData()
    rng = np.random.default_rng(0)
    far = 0.0
    for _ in range(200):
        q = rng.uniform(model.lowerPositionLimit, model.upperPositionLimit)
        pin.updateGeometryPlacements(model, data, geometry, gdata, q)
        for obj, placement in zip(geometry.geometryObjects, gdata.oMg, strict=True):
            if isinstance(obj.geometry, coal.BVHModelBase):
                v = np.asarray(obj.geometry.vertices()) @ placement.rotation.T
                far = max(far, float(np.max(np.linalg.norm(v + placement.translation, axis=1))))
    assert 0.8 < far <= arm.extent_m < 2.0


def test_analytic_urdf_pairs_match_its_geometry() -> None:
    """The SRDF of analytic_3r leaves exactly the capsule pairs its geometry() checks."""
    robot = _robot()
    arm = load_arm(robot.urdf(), robot.name)
    geo = robot.geometry()
    expected = {
        frozenset((f"link{geo.shapes[i].frame}", f"link{geo.shapes[j].frame}"))
        for i, j in geo.self_collision_pairs
    }
    frames, objects = arm.model.frames, arm.geometry.geometryObjects
    links = {
        frozenset(
            (frames[objects[p.first].parentFrame].name, frames[objects[p.second].parentFrame].name)
        )
        for p in arm.geometry.collisionPairs
    }
    assert links == expected
    assert len(arm.geometry.collisionPairs) == len(geo.self_collision_pairs)
    q = _random_q(robot, 2000, np.random.default_rng(0))
    farthest = np.max(np.linalg.norm(robot.forward(q)[:, :3, 3], axis=1)) + 0.1
    assert farthest <= arm.extent_m <= robot.reach_m + 0.2


_CHAIN_URDF = """<?xml version="1.0"?>
<robot name="chain">
  <link name="l0"/>
  <link name="l1"><collision><geometry><sphere radius="0.1"/></geometry></collision></link>
  <link name="l2"><collision><origin xyz="0.5 0 0"/><geometry><box size="0.2 0.2 0.2"/>
  </geometry></collision></link>
  <link name="l3"><collision><geometry><sphere radius="0.1"/></geometry></collision></link>
  <joint name="spin" type="continuous"><parent link="l0"/><child link="l1"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/></joint>
  <joint name="slide" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.4"/><axis xyz="1 0 0"/>
    <limit lower="-0.2" upper="0.7" effort="1" velocity="1"/></joint>
  <joint name="bend" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="1 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>
"""


def test_continuous_and_prismatic_joints() -> None:
    desc = UrdfDescription(_CHAIN_URDF, None, (), ("bend", "spin", "slide"), "l3")
    arm = load_arm(desc, "chain")
    # origins: spin 0.3, slide +0.4 (+0.7 travel), bend +1.0, then the sphere's AABB corner
    assert arm.extent_m == pytest.approx(0.3 + 0.4 + 0.7 + 1.0 + 0.1 * math.sqrt(3))
    joints = _joint_map(arm.model, desc.joint_names, "chain")
    spin = arm.model.joints[arm.model.getJointId("spin")]
    assert joints["circle_rows"].tolist() == [spin.idx_q] and joints["circle_cols"].tolist() == [1]
    assert sorted(joints["single_cols"].tolist()) == [0, 2]
    # without an SRDF only l1-l3 (two joints apart) is checked
    assert _pair_names(arm) == {frozenset(("l1_0", "l3_0"))}


def test_missing_joint_is_named() -> None:
    desc = UrdfDescription(_CHAIN_URDF, None, (), ("bend", "twist"), "l3")
    with pytest.raises(ConfigError, match="no joint named 'twist'"):
        load_arm(desc, "chain")


def _twins_link(name: str) -> str:
    spheres = "".join(
        f'<collision><origin xyz="0 0 {z}"/><geometry><sphere radius="0.1"/></geometry></collision>'
        for z in (0.0, 0.15)
    )
    return f'<link name="{name}">{spheres}</link>'


def _twins_joint(name: str, parent: str, child: str) -> str:
    limit = '<axis xyz="0 1 0"/><limit lower="-3.1" upper="3.1" effort="1" velocity="1"/>'
    return (
        f'<joint name="{name}" type="revolute"><parent link="{parent}"/>'
        f'<child link="{child}"/><origin xyz="0 0 0.3"/>{limit}</joint>'
    )


# Two overlapping spheres per link, each link's lower sphere overlapping its parent's upper
# one; l3 hangs on l2 by a fixed joint of its own name (as z1's gripperStator).
_TWINS_URDF = f"""<?xml version="1.0"?>
<robot name="twins">
  {"".join(_twins_link(n) for n in ("l0", "l1", "l2"))}
  <link name="l3"><collision><geometry><sphere radius="0.1"/></geometry></collision></link>
  {_twins_joint("a", "l0", "l1")}
  {_twins_joint("b", "l1", "l2")}
  <joint name="l3" type="fixed"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0 0.3"/></joint>
</robot>
"""


def _names(*pairs: str) -> set[frozenset[str]]:
    return {frozenset(p.split("-")) for p in pairs}


@pytest.mark.parametrize(
    ("joints", "srdf", "expected"),
    [
        (
            ("a", "b"),
            None,
            _names(
                "l0_0-l2_0", "l0_0-l2_1", "l0_1-l2_0", "l0_1-l2_1",
                "l0_0-l3_0", "l0_1-l3_0", "l1_0-l3_0", "l1_1-l3_0",
            ),
        ),
        # an SRDF without disable_collisions still leaves joined links out
        (
            ("a", "b"),
            '<robot name="twins"/>',
            _names(
                "l0_0-l2_0", "l0_0-l2_1", "l0_1-l2_0", "l0_1-l2_1",
                "l0_0-l3_0", "l0_1-l3_0", "l1_0-l3_0", "l1_1-l3_0",
            ),
        ),
        (
            ("a", "b"),
            '<robot name="twins"><disable_collisions link1="l2" link2="l0"/></robot>',
            _names("l0_0-l3_0", "l0_1-l3_0", "l1_0-l3_0", "l1_1-l3_0"),
        ),
        # b locked: l1, l2 and l3 are one body
        (
            ("a",),
            None,
            _names("l0_0-l2_0", "l0_0-l2_1", "l0_1-l2_0", "l0_1-l2_1", "l0_0-l3_0", "l0_1-l3_0"),
        ),
    ],
)  # fmt: skip
def test_self_pairs_leave_out_bodies_joints_and_the_srdf(
    joints: tuple[str, ...], srdf: str | None, expected: set[frozenset[str]]
) -> None:
    arm = load_arm(UrdfDescription(_TWINS_URDF, srdf, (), joints, "l3"), "twins")
    assert _pair_names(arm) == expected
    assert len(arm.geometry.collisionPairs) == len(expected)


def test_srdf_must_be_xml() -> None:
    desc = UrdfDescription(_TWINS_URDF, "<robot>", (), ("a", "b"), "l3")
    with pytest.raises(ConfigError, match="The SRDF of twins is not valid XML"):
        load_arm(desc, "twins")


def _urdf_model(tmp_path: Path, urdf: str) -> KinematicModel:
    path = tmp_path / "arm.urdf"
    path.write_text(urdf)
    params = {"urdf": str(path), "tool_frame": "l3", "task": "position"}
    model: KinematicModel = load_plugin("baseloc.kinematic_models", "pinocchio", params)
    return model


def test_joint_named_like_its_link(tmp_path: Path) -> None:
    robot = _urdf_model(tmp_path, _TWINS_URDF)
    backend = _backend("coal", robot, Environment(obstacles=[]))
    # stretched, only joined links overlap; folded back, l3 meets l1 and l0
    q = np.array([[0.0, 0.0], [0.0, 3.0]])
    assert backend.in_collision(q, BasePose(0.0, 0.0)).tolist() == [False, True]


def test_joint_named_like_the_base_joint(tmp_path: Path) -> None:
    robot = _urdf_model(tmp_path, _TWINS_URDF.replace('name="a"', 'name="baseloc_base"'))
    with pytest.raises(ConfigError, match="rename the joint of the URDF so named"):
        _backend("coal", robot, Environment(obstacles=[]))


@needs_ur5_files
def test_missing_robot_mesh_is_reported() -> None:
    desc = replace(_ur5_description(), package_dirs=("/nonexistent",))
    with pytest.raises(ConfigError, match="package_dirs"):
        load_arm(desc, "ur5")


# ----------------------------------------------------------- UR5 end to end (pinocchio)


def _ur5_model() -> KinematicModel:
    try:
        robot: KinematicModel = load_plugin(
            "baseloc.kinematic_models", "pinocchio", {"robot": "ur5", "task": "pose"}
        )
    except PluginError as err:  # pragma: no cover - until the pinocchio model lands
        pytest.skip(f"the pinocchio kinematic model is not available: {err}")
    return robot


def _ur5_home() -> FloatArray:
    return np.array([[0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0]])


def test_ur5_box_and_free_space() -> None:
    robot = _ur5_model()
    base = BasePose(1.0, 2.0, 0.5)
    home = _ur5_home()
    free = _backend("coal", robot, Environment(obstacles=[], floor_collision=True))
    assert not free.in_collision(home, base)[0], "UR5 home pose must be free"
    # a box around the point halfway along the forearm of a stretched-out arm
    stretched = np.array([[0.3, -0.2, 0.4, -1.0, 0.5, 0.0]])
    frames = base.transform() @ robot.mount @ robot.forward(stretched)[0]
    box = BoxObstacle(name="block", center=tuple(frames[:3, 3].tolist()), size=(0.15, 0.15, 0.15))
    backend = _backend("coal", robot, Environment(obstacles=[box], floor_collision=True))
    hits = backend.in_collision(np.vstack([stretched, home]), base)
    assert hits.tolist() == [True, False]


def test_ur5_self_collision() -> None:
    robot = _ur5_model()
    tiny = Footprint(length_m=0.01, width_m=0.01, height_m=0.01)  # self pairs only
    backend = _backend("coal", robot, Environment(floor_collision=False), tiny)
    base = BasePose(0.0, 0.0)
    folded = [0.72, -0.73, 3.12, 3.02, 1.17, 0.95]  # elbow folded: wrist on the upper arm
    # forearm and wrist 2 meshes overlap here, a pair the UR5 SRDF disables (and the
    # adjacent links of the home pose touch, all disabled too)
    disabled_only = [1.18, -0.7, -2.29, 1.39, 0.16, -1.19]
    q = np.array([folded, disabled_only, _ur5_home()[0]])
    assert backend.in_collision(q, base).tolist() == [True, False, False]


# ------------------------------------------------- the prefilter (Coal on every pair)


def _every_pair(backend: Any, q: FloatArray, base: BasePose) -> Any:
    """Coal on every collision pair of ``backend``'s world, without its prefilter nor its
    reach culling: Pinocchio's broad phase over the same world model and geometries (the
    backend's path before it had a prefilter)."""
    world = backend._world
    geometry = world.robot_geometry.copy()  # arm, floor, footprint and their pairs
    for obstacle in world.obstacle_objects:
        gid = geometry.addGeometryObject(obstacle)
        for a in world.arm_ids:
            geometry.addCollisionPair(pin.CollisionPair(a, gid))
    pool = pin.BroadPhaseManagerPool_DynamicAABBTreeCollisionManager(world.model, geometry, 1)
    margin = backend.params.margin_m
    if margin > 0:
        margins = np.full((geometry.ngeoms, geometry.ngeoms), margin)
        for data in pool.getGeometryDatas():
            data.setSecurityMargins(geometry, margins, True, True)
    batch = CoalBackend._configurations(world, q, base)
    return np.asarray(pin.computeCollisionsInParallel(1, pool, batch, True), dtype=bool)


def _open_share(backend: Any, q: FloatArray, base: BasePose) -> tuple[float, float]:
    """The shares of configurations and of (configuration, pair) the prefilter leaves to
    Coal."""
    world = backend._world
    pool = backend._pool_at(world, base)
    a_from_world = np.linalg.inv(base.transform() @ world.mount)
    boxes = world.obstacle_boxes[pool.obstacles].moved(a_from_world) + world.fixed_boxes
    clearance = backend.params.margin_m + _CULL_SLACK_M
    centres = sphere_centres(world.spheres, world.robot.link_frames, q)
    box_open, self_open = undecided(
        world.spheres, centres, boxes, pool.paired, world.self_pairs, clearance
    )
    open_pairs = np.vstack([box_open.reshape(-1, len(q)), self_open])[pool.columns]
    return float(open_pairs.any(axis=0).mean()), float(open_pairs.mean())


@pytest.mark.parametrize("margin", [0.0, 0.05])
def test_prefilter_agrees_with_coal_on_every_pair_analytic(margin: float) -> None:
    rng = np.random.default_rng(21)
    robot = _robot(mount={"xyz_m": [0.0, 0.0, 1.2]})
    footprint = Footprint(length_m=1.2, width_m=0.9, height_m=0.6)
    hits = total = 0
    for _ in range(6):
        env = Environment(obstacles=_random_obstacles(rng, 7), floor_collision=True)
        backend = _backend("coal", robot, env, footprint, margin_m=margin)
        for _ in range(2):
            base = _random_base(rng, 1.5)
            q = _random_q(robot, 2000, rng)
            hit = backend.in_collision(q, base)
            np.testing.assert_array_equal(hit, _every_pair(backend, q, base))
            hits, total = hits + int(hit.sum()), total + len(q)
    assert 0.2 < hits / total < 0.8


@pytest.mark.parametrize("margin", [0.0, 0.01])
def test_prefilter_agrees_with_coal_on_every_pair_ur5(margin: float) -> None:
    """Random UR5 configurations among obstacles crowding the arm (its meshes, SRDF self
    pairs, the footprint and the floor; wrist 2 and the flange's ee_link, a checked pair,
    are about 2 cm apart, so a larger margin makes every configuration collide)."""
    rng = np.random.default_rng(22)
    robot = _ur5_model()
    footprint = Footprint(length_m=0.8, width_m=0.6, height_m=0.5)
    hits = total = 0
    for _ in range(5):
        env = Environment(obstacles=_random_obstacles(rng, 6, spread=1.0), floor_collision=True)
        backend = _backend("coal", robot, env, footprint, margin_m=margin)
        for _ in range(2):
            base = _random_base(rng, 0.4)
            q = _random_q(robot, 2000, rng)
            hit = backend.in_collision(q, base)
            np.testing.assert_array_equal(hit, _every_pair(backend, q, base))
            hits, total = hits + int(hit.sum()), total + len(q)
    assert 0.2 < hits / total < 0.9


def test_prefilter_agrees_with_coal_on_every_pair_along_the_seam() -> None:
    """The benchmark's UR5 seam (every IK solution of about 1,000 cells, the arm reaching
    over a bench among boxes), at its base and at bases a few centimetres away: the same
    answers as Coal on every pair, with most of the work cleared before Coal."""
    from benchmarks.cases import ur5_case

    case = ur5_case()
    evaluator, backend = case.fast, case.fast.collision
    for shift in (0.0, 0.03, -0.05):
        base = BasePose(case.base.x + shift, case.base.y - shift, case.base.yaw + shift)
        points, rotations = evaluator.targets_in_arm_frame(base, 0, case.n_cells)
        solutions = evaluator.robot.solve_ik(IKTargets(points, rotations, True))
        q = solutions.q[solutions.valid]
        hit = backend.in_collision(q, base)
        np.testing.assert_array_equal(hit, _every_pair(backend, q, base))
        assert 0.2 < hit.mean() < 0.9
        configurations, pairs = _open_share(backend, q, base)
        assert configurations < 0.95 and pairs < 0.03


def _rpy(rot: FloatArray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (URDF convention) of a rotation matrix."""
    return (
        math.atan2(rot[2, 1], rot[2, 2]),
        -math.asin(rot[2, 0]),
        math.atan2(rot[1, 0], rot[0, 0]),
    )


def _arm_vertices(backend: Any, q: FloatArray, base: BasePose) -> FloatArray:
    """Every vertex of the arm's collision meshes at ``q``, world frame."""
    world = backend._world
    geometry = world.robot_geometry
    data, gdata = world.model.createData(), geometry.createData()
    config = CoalBackend._configurations(world, q[None], base)[:, 0]
    pin.updateGeometryPlacements(world.model, data, geometry, gdata, config)
    out = []
    for gid in world.arm_ids:
        shape = geometry.geometryObjects[gid].geometry
        if isinstance(shape, coal.BVHModelBase):
            placement = gdata.oMg[gid]
            out.append(np.asarray(shape.vertices()) @ placement.rotation.T + placement.translation)
    return np.vstack(out)


@pytest.mark.parametrize("margin", [0.0, 0.01])
@pytest.mark.parametrize("offset", [1e-5, -1e-5, -1e-3])
def test_prefilter_leaves_near_contact_to_coal(margin: float, offset: float) -> None:
    """A box whose face is ``margin + offset`` beyond the UR5's outermost mesh vertex along
    a random direction (every other point of the arm lies behind that plane): the
    prefilter leaves the configuration to Coal, whose answer is the backend's. Coal, with
    Pinocchio's requests (no contact, cached GJK guess), misses some vertex penetrations of
    10 micrometres (it did before the prefilter too), so the side of contact is asserted at
    +10 micrometres and -1 mm. Each configuration stands at its own base, 10 m from the
    others, with all the boxes in one world."""
    robot = _ur5_model()
    rng = np.random.default_rng(24)
    tiny = Footprint(length_m=0.01, width_m=0.01, height_m=0.01)
    empty = _backend("coal", robot, Environment(floor_collision=False), tiny, margin_m=margin)
    q = _random_q(robot, 100, rng)
    q = q[~empty.in_collision(q, BasePose(0.0, 0.0))][:4]
    cases, boxes = [], []
    for i, config in enumerate(q):
        for j in range(3):
            base = BasePose(10.0 * (3 * i + j), 0.0, float(rng.uniform(-3, 3)))
            vertices = _arm_vertices(empty, config, base)
            normal = rng.normal(size=3)
            normal /= np.linalg.norm(normal)
            touch = vertices[np.argmax(vertices @ normal)] + (margin + offset) * normal
            helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0, 1.0, 0])
            x = np.cross(helper, normal)
            x /= np.linalg.norm(x)
            rot = np.column_stack([x, np.cross(normal, x), normal])  # z axis = normal
            centre = touch + 0.1 * normal
            boxes.append(
                BoxObstacle(
                    name=f"b{i}{j}",
                    center=tuple(centre.tolist()),
                    size=(0.1, 0.1, 0.2),
                    rpy=_rpy(rot),
                )
            )
            cases.append((config[None], base))
    backend = _backend(
        "coal", robot, Environment(obstacles=boxes, floor_collision=False), tiny, margin_m=margin
    )
    for config, base in cases:
        hit = backend.in_collision(config, base)
        np.testing.assert_array_equal(hit, _every_pair(backend, config, base))
        assert _open_share(backend, config, base)[0] == 1.0
        if offset > 0 or offset < -1e-4:
            assert hit[0] == (offset < 0)


def _assert_held(points: FloatArray, cover: Any) -> None:
    """Every point lies in the cover's ball and in one of its spheres."""
    to_ball = np.linalg.norm(points - cover.ball_centre, axis=1)
    assert np.all(to_ball <= cover.ball_radius + 1e-12)
    gaps = np.linalg.norm(points[:, None] - cover.centres[None], axis=2) - cover.radii
    assert np.all(gaps.min(axis=1) <= 1e-12)


@needs_ur5_files
def test_sphere_covers_hold_every_ur5_triangle() -> None:
    """Points spread over every triangle of the UR5's collision meshes (vertices, edge
    midpoints, random points) lie in their covers."""
    arm = load_arm(_ur5_description(), "ur5")
    rng = np.random.default_rng(25)
    for obj in arm.geometry.geometryObjects:
        mesh = obj.geometry
        cover = sphere_cover(mesh, 4)
        assert cover.centres.shape == (4, 3) and cover.radii.shape == (4,)
        if not isinstance(mesh, coal.BVHModelBase):
            continue
        vertices = np.asarray(mesh.vertices())
        triangles = vertices[
            [[mesh.tri_indices(i)[k] for k in range(3)] for i in range(mesh.num_tris)]
        ]
        weights = rng.dirichlet(np.ones(3), size=(len(triangles), 20))
        weights = np.concatenate(
            [weights, np.full((len(triangles), 3, 3), 0.5) - 0.5 * np.eye(3)], axis=1
        )
        points = np.einsum("tsk,tki->tsi", weights, triangles).reshape(-1, 3)
        _assert_held(np.vstack([vertices, points]), cover)
        assert np.max(cover.radii) < cover.ball_radius  # the spheres are smaller than the ball


def _inside(shape: Any, points: FloatArray) -> Any:
    """Which ``points`` (local frame) lie in the solid ``shape``."""
    if isinstance(shape, coal.Box):
        return np.all(np.abs(points) <= shape.halfSide, axis=1)
    if isinstance(shape, coal.Sphere):
        return np.linalg.norm(points, axis=1) <= shape.radius
    if isinstance(shape, coal.Cylinder):
        return (np.hypot(points[:, 0], points[:, 1]) <= shape.radius) & (
            np.abs(points[:, 2]) <= shape.halfLength
        )
    if isinstance(shape, coal.Capsule):
        axial = np.clip(points[:, 2], -shape.halfLength, shape.halfLength)
        return np.hypot(np.hypot(points[:, 0], points[:, 1]), points[:, 2] - axial) <= shape.radius
    assert isinstance(shape, coal.Ellipsoid)
    return np.sum((points / shape.radii) ** 2, axis=1) <= 1.0


@pytest.mark.parametrize(
    "shape",
    [
        coal.Box(0.3, 0.1, 1.2),
        coal.Box(0.02, 0.02, 0.02),
        coal.Cylinder(0.05, 0.9),
        coal.Capsule(0.1, 0.6),
        coal.Sphere(0.2),
        coal.Ellipsoid(0.1, 0.2, 0.3),  # covered through its bounding box
    ],
    ids=lambda shape: type(shape).__name__,
)
def test_sphere_covers_hold_primitive_solids(shape: Any) -> None:
    """Random points of the solid, and points of its boundary, lie in the cover."""
    cover = sphere_cover(shape, 4)
    shape.computeLocalAABB()
    low, high = np.asarray(shape.aabb_local.min_), np.asarray(shape.aabb_local.max_)
    rng = np.random.default_rng(26)
    points = rng.uniform(low, high, (40000, 3))
    directions = rng.normal(size=(4000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    scale = np.linspace(0.0, 2.0 * np.linalg.norm(high - low), 400)
    rays = directions[:, None] * scale[None, :, None]
    inside = _inside(shape, rays.reshape(-1, 3)).reshape(rays.shape[:2])
    last = inside.shape[1] - 1 - np.argmax(inside[:, ::-1], axis=1)  # farthest point inside
    boundary = rays[np.arange(len(rays)), last]
    samples = np.vstack([points[_inside(shape, points)], boundary])
    _assert_held(samples, cover)


class _LostFrames(Analytic3R):
    """The analytic arm with link 2's frame reported where link 1's is."""

    def link_frames(self, q: FloatArray) -> FloatArray:
        frames = super().link_frames(q)
        frames[:, 2] = frames[:, 1]
        return frames


def test_link_frames_must_carry_the_urdf_geometry() -> None:
    robot = _LostFrames({"preset": "wenger_orthogonal"})
    robot.setup()
    backend = load_plugin("baseloc.collision_backends", "coal")
    with pytest.raises(
        ConfigError, match=r"'link2_0' .* moves with none of the model's link_frames"
    ):
        backend.prepare(robot, Footprint(), Environment())


def test_non_finite_configurations_are_left_to_coal() -> None:
    """NaN and infinite joint values are never cleared by the prefilter (Coal reports them
    colliding, as before it)."""
    robot = _ur5_model()
    env = Environment(
        obstacles=_random_obstacles(np.random.default_rng(27), 4), floor_collision=True
    )
    backend = _backend("coal", robot, env)
    q = np.vstack([np.full(6, np.nan), _ur5_home()[0], np.full(6, np.inf), _ur5_home()[0]])
    q[3, 2] = np.nan
    base = BasePose(0.2, 0.1, 0.3)
    with np.errstate(invalid="ignore"):
        hit = backend.in_collision(q, base)
        np.testing.assert_array_equal(hit, _every_pair(backend, q, base))
    assert hit.tolist() == [True, False, True, True]
