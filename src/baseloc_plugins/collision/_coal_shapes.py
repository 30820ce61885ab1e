"""Obstacles of the environment spec as Coal collision geometries, world frame.

Every obstacle kind becomes one ``coal.CollisionGeometry`` and its world placement:
boxes, cylinders (axis along their own z), spheres and capsules (segment ``a -> b`` on the
z axis of ``CapsuleObstacle.transform()``) are Coal's exact primitives; a mesh file is a
triangle soup (``coal.MeshLoader``, through assimp: STL, OBJ, DAE, ...) scaled per axis,
in an OBB hierarchy (``collision_mesh``); a point cloud is a ``coal.OcTree`` (OctoMap)
whose leaves of edge ``resolution_m`` holding a point are occupied, built from the points
moved into the world frame, so its leaves are world-axis aligned.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import coal
import numpy as np

from baseloc_core.environment import (
    BoxObstacle,
    CapsuleObstacle,
    CylinderObstacle,
    Environment,
    MeshObstacle,
    PointCloudObstacle,
    SphereObstacle,
)
from baseloc_core.errors import ConfigError
from baseloc_core.types import FloatArray
from baseloc_plugins.collision._pointcloud import read_points

_PAD_M = 1e-6
"""Thickness (metres) given to the bounding box of a flat mesh (see ``collision_mesh``)."""


@dataclass(frozen=True)
class PlacedGeometry:
    """A Coal geometry with its placement.

    Attributes
    ----------
    name:
        Label used in messages and as the Pinocchio geometry name.
    geometry:
        The Coal collision geometry, in its own frame.
    placement:
        ``(4, 4)`` placement of the geometry frame in the parent frame (the world for
        obstacles), metres.
    centre, radius:
        A ball holding the geometry, in the parent frame: centre ``(3,)`` and radius, metres.
    """

    name: str
    geometry: Any
    placement: FloatArray
    centre: FloatArray
    radius: float


def place(name: str, geometry: Any, placement: FloatArray) -> PlacedGeometry:
    """Attach ``geometry`` at ``placement`` (4, 4) and compute its bounding ball."""
    geometry.computeLocalAABB()
    local_centre = np.asarray(geometry.aabb_center, dtype=float)
    centre = placement[:3, :3] @ local_centre + placement[:3, 3]
    return PlacedGeometry(name, geometry, placement, centre, float(geometry.aabb_radius))


def obstacle_geometries(environment: Environment) -> list[PlacedGeometry]:
    """Every obstacle of ``environment`` as a Coal geometry placed in the world frame.

    Raises
    ------
    baseloc_core.errors.ConfigError
        When a mesh or point-cloud file is missing, unreadable or empty; the message names
        the obstacle (``environment.obstacle_label``) and the file.
    """
    loader = coal.MeshLoader(coal.BV_OBB)
    out = []
    for i, ob in enumerate(environment.obstacles):
        label = environment.obstacle_label(i)
        transform = ob.transform()
        geometry: Any
        if isinstance(ob, BoxObstacle):
            geometry = coal.Box(*ob.size)
        elif isinstance(ob, CylinderObstacle):
            geometry = coal.Cylinder(ob.radius, ob.length)
        elif isinstance(ob, SphereObstacle):
            geometry = coal.Sphere(ob.radius)
        elif isinstance(ob, CapsuleObstacle):
            geometry = coal.Capsule(ob.radius, ob.length)
        elif isinstance(ob, MeshObstacle):
            geometry = load_mesh(loader, Path(ob.file), ob.scale, f"obstacle '{label}'")
        elif isinstance(ob, PointCloudObstacle):
            geometry = _octree(ob, label, transform)
            transform = np.eye(4)
        else:  # pragma: no cover - the Obstacle union is closed
            raise ConfigError(f"Obstacle '{label}' has the unknown kind {ob.kind!r}.")
        out.append(place(label, geometry, transform))
    return out


def load_mesh(loader: Any, path: Path, scale: tuple[float, float, float], owner: str) -> Any:
    """A triangle mesh file as a Coal BVH model (``collision_mesh``), scaled per axis.

    Parameters
    ----------
    loader:
        A ``coal.MeshLoader``.
    path:
        The mesh file (any format assimp reads: STL, OBJ, DAE, PLY meshes, ...).
    scale:
        Scale per axis, from file units to metres.
    owner:
        What the mesh belongs to, for messages (e.g. ``"obstacle 'wall'"``).
    """
    if not path.is_file():
        raise ConfigError(
            f"The mesh file '{path}' of {owner} does not exist or is not a file; give the "
            f"path of an STL, OBJ or DAE file (relative paths are taken from the scenario "
            f"file's folder)."
        )
    try:
        mesh = loader.load(str(path), np.asarray(scale, dtype=float))
    except ValueError as err:
        raise ConfigError(
            f"The mesh file '{path}' of {owner} cannot be read ({_assimp_reason(err)}); give "
            f"an STL, OBJ or DAE file of triangles."
        ) from err
    if mesh.num_tris == 0:
        raise ConfigError(f"The mesh file '{path}' of {owner} holds no triangle.")
    return collision_mesh(mesh)


def _assimp_reason(err: ValueError) -> str:
    """The message of a Coal mesh-loading error without its source-location boilerplate."""
    lines = [line.strip() for line in str(err).splitlines()]
    start = next((i for i, line in enumerate(lines) if line.startswith("message:")), -1)
    kept = [line.removeprefix("message:").strip() for line in lines[start + 1 :]]
    kept = [line for line in kept if line and not line.startswith("Hint:")]
    return "; ".join(kept) or " ".join(line for line in lines if line)


def collision_mesh(mesh: Any) -> Any:
    """``mesh``'s triangles in an OBB hierarchy (``coal.BVHModelOBB``) whose local bounding
    box has volume: ``mesh`` itself when it is one (as ``coal.MeshLoader(coal.BV_OBB)``
    loads them), else a copy.

    Coal answers collision queries against an OBB hierarchy faster than against the
    OBBRSS one its loaders build by default (a fifth faster on the UR5 benchmark; loading
    straight into OBB also skips building the OBBRSS and copying), with the same
    triangles, so the same answers; the RSS half serves distance queries, which Coal does
    not answer for OBB hierarchies and the backend does not ask. Every mesh of a
    world must share the hierarchy kind: Coal collides two meshes of one kind only.
    Pinocchio drops every geometry whose local AABB has zero volume (a flat wall modelled
    as one quad would never collide), so where the mesh is flat one vertex that no
    triangle uses is added, lifted by ``_PAD_M`` along each flat axis.
    """
    mesh.computeLocalAABB()
    low = np.asarray(mesh.aabb_local.min_, dtype=float)
    high = np.asarray(mesh.aabb_local.max_, dtype=float)
    flat = high - low <= 0.0
    if isinstance(mesh, coal.BVHModelOBB) and not flat.any():
        return mesh
    vertices = np.asarray(mesh.vertices(), dtype=float)
    if flat.any():
        vertices = np.vstack([vertices, high + np.where(flat, _PAD_M, 0.0)])
    triangles = np.array(
        [[mesh.tri_indices(i)[k] for k in range(3)] for i in range(mesh.num_tris)],
        dtype=np.int64,
    ).reshape(-1, 3)
    out = coal.BVHModelOBB()
    out.beginModel(len(triangles), len(vertices))
    out.addVertices(vertices)
    out.addTriangles(triangles)
    out.endModel()
    out.computeLocalAABB()
    return out


def _octree(ob: PointCloudObstacle, label: str, transform: FloatArray) -> Any:
    if not coal.WITH_OCTOMAP:
        raise ConfigError(
            f"Obstacle '{label}' is a point cloud, but the installed Coal was built without "
            f"OctoMap; install a Coal with OctoMap (the PyPI and conda-forge builds have it) "
            f"or give the obstacle as a mesh."
        )
    path = Path(ob.file)
    try:
        points = read_points(path)
    except FileNotFoundError as err:
        raise ConfigError(
            f"The point-cloud file '{path}' of obstacle '{label}' does not exist or is not a "
            f"file; give a PLY, XYZ or NPY file (relative paths are taken from the scenario "
            f"file's folder)."
        ) from err
    except (OSError, ValueError) as err:  # PointCloudError, or whatever numpy raised
        raise ConfigError(
            f"The point-cloud file of obstacle '{label}' cannot be read: {err}."
        ) from err
    world = points @ transform[:3, :3].T + transform[:3, 3]
    return coal.makeOctree(np.ascontiguousarray(world), float(ob.resolution_m))
