"""The world the robot works in: obstacles, the floor region, and the mobile base footprint.

These pydantic models are both the ``environment`` section of a scenario file and the data
handed to ``CollisionBackend.prepare``. All coordinates are in the world frame, in metres;
angles in radians. Relative file names are resolved against the scenario file's folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from baseloc_core.types import FloatArray, make_transform, rpy_matrix

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _Obstacle(_Model):
    name: str | None = Field(None, description="Name shown in figures and messages.")

    def transform(self) -> FloatArray:
        """World <- obstacle transform (4, 4)."""
        raise NotImplementedError


class BoxObstacle(_Obstacle):
    """An oriented box."""

    kind: Literal["box"] = "box"
    center: Vec3 = Field(description="Centre of the box in the world frame, metres.")
    size: Vec3 = Field(description="Full edge lengths along the box's own x, y, z axes, metres.")
    rpy: Vec3 = Field((0.0, 0.0, 0.0), description="Roll, pitch, yaw of the box, radians.")

    @model_validator(mode="after")
    def _positive(self) -> BoxObstacle:
        if min(self.size) <= 0:
            raise ValueError("every box edge length in 'size' must be greater than 0 m")
        return self

    def transform(self) -> FloatArray:
        return make_transform(rpy_matrix(self.rpy), self.center)


class CylinderObstacle(_Obstacle):
    """A solid cylinder; vertical unless ``rpy`` tilts it."""

    kind: Literal["cylinder"] = "cylinder"
    center: Vec3 = Field(description="Centre of the cylinder (mid-height on its axis), metres.")
    radius: float = Field(gt=0, description="Radius, metres.")
    length: float = Field(gt=0, description="Length along its axis (height), metres.")
    rpy: Vec3 = Field((0.0, 0.0, 0.0), description="Roll, pitch, yaw of the axis, radians.")

    @property
    def vertical(self) -> bool:
        return abs(self.rpy[0]) < 1e-12 and abs(self.rpy[1]) < 1e-12

    def transform(self) -> FloatArray:
        return make_transform(rpy_matrix(self.rpy), self.center)


class SphereObstacle(_Obstacle):
    """A solid ball."""

    kind: Literal["sphere"] = "sphere"
    center: Vec3 = Field(description="Centre, metres.")
    radius: float = Field(gt=0, description="Radius, metres.")

    def transform(self) -> FloatArray:
        return make_transform(np.eye(3), self.center)


class CapsuleObstacle(_Obstacle):
    """A segment swept by a ball (a pipe, a rail)."""

    kind: Literal["capsule"] = "capsule"
    a: Vec3 = Field(description="First end point of the axis segment, metres.")
    b: Vec3 = Field(description="Second end point of the axis segment, metres.")
    radius: float = Field(gt=0, description="Radius, metres.")

    def transform(self) -> FloatArray:
        a, b = np.asarray(self.a), np.asarray(self.b)
        axis = b - a
        n = float(np.linalg.norm(axis))
        z = axis / n if n > 0 else np.array([0.0, 0.0, 1.0])
        helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = np.cross(helper, z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        return make_transform(np.column_stack([x, y, z]), (a + b) / 2)

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.subtract(self.b, self.a)))


class MeshObstacle(_Obstacle):
    """A triangle mesh from a file (STL, OBJ, DAE, ... anything assimp reads)."""

    kind: Literal["mesh"] = "mesh"
    file: Path = Field(description="Mesh file; relative paths are taken from the scenario folder.")
    scale: Vec3 = Field((1.0, 1.0, 1.0), description="Scale per axis (mesh units to metres).")
    position: Vec3 = Field((0.0, 0.0, 0.0), description="Position of the mesh origin, metres.")
    rpy: Vec3 = Field((0.0, 0.0, 0.0), description="Roll, pitch, yaw of the mesh, radians.")

    def transform(self) -> FloatArray:
        return make_transform(rpy_matrix(self.rpy), self.position)


class PointCloudObstacle(_Obstacle):
    """A point cloud (PLY, XYZ text, or NPY of shape (n, 3)), occupied at a resolution."""

    kind: Literal["point_cloud"] = "point_cloud"
    file: Path = Field(description="Point file; relative paths are taken from the scenario folder.")
    resolution_m: float = Field(gt=0, description="Edge of an occupied octree leaf, metres.")
    position: Vec3 = Field((0.0, 0.0, 0.0), description="Position of the cloud origin, metres.")
    rpy: Vec3 = Field((0.0, 0.0, 0.0), description="Roll, pitch, yaw of the cloud, radians.")

    def transform(self) -> FloatArray:
        return make_transform(rpy_matrix(self.rpy), self.position)


Obstacle = Annotated[
    BoxObstacle
    | CylinderObstacle
    | SphereObstacle
    | CapsuleObstacle
    | MeshObstacle
    | PointCloudObstacle,
    Field(discriminator="kind"),
]


def _segments_cross(a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray) -> bool:
    """Whether segments ab and cd share a point (touching counts)."""

    def orient(p: FloatArray, q: FloatArray, r: FloatArray) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    def on(p: FloatArray, q: FloatArray, r: FloatArray) -> bool:  # r on segment pq
        lo, hi = np.minimum(p, q), np.maximum(p, q)
        return bool(np.all(lo <= r) and np.all(r <= hi))

    d1, d2 = orient(c, d, a), orient(c, d, b)
    d3, d4 = orient(a, b, c), orient(a, b, d)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 and d2 and d3 and d4:
        return True
    return (
        (d1 == 0 and on(c, d, a))
        or (d2 == 0 and on(c, d, b))
        or (d3 == 0 and on(a, b, c))
        or (d4 == 0 and on(a, b, d))
    )


class FloorRegion(_Model):
    """Where the mobile base may stand: a simple polygon on the floor."""

    polygon: list[Vec2] = Field(
        min_length=3,
        description="Vertices (x, y) of the polygon, metres, world frame, in order around "
        "it; its edges may not cross and it must enclose an area.",
    )

    @model_validator(mode="after")
    def _simple(self) -> FloorRegion:
        pts = np.asarray(self.polygon, dtype=float)
        x, y = pts[:, 0], pts[:, 1]
        area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
        if area <= 1e-12:
            raise ValueError("the polygon encloses no area; give its vertices in order around it")
        n = len(pts)
        for i in range(n):
            for j in range(i + 2, n):
                if i == 0 and j == n - 1:
                    continue  # neighbours through the closing edge
                if _segments_cross(pts[i], pts[(i + 1) % n], pts[j], pts[(j + 1) % n]):
                    raise ValueError(
                        f"edges {i}-{(i + 1) % n} and {j}-{(j + 1) % n} of the polygon cross; "
                        f"give the vertices in order around the region (a simple polygon)"
                    )
        return self

    def contains(self, x: float, y: float) -> bool:
        """Whether the point (x, y), metres, lies inside the polygon (even-odd rule)."""
        inside = False
        pts = self.polygon
        for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1], strict=True):
            if (y0 > y) != (y1 > y):
                cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
                if x < cross:
                    inside = not inside
        return inside

    def encloses(self, corners: FloatArray) -> bool:
        """Whether the convex polygon with vertices ``corners`` ``(m, 2)`` (x, y in metres,
        in order around it) lies inside the region.

        The region may be concave, so its corners inside are not enough: no edge of the
        region may cross an edge of the polygon, and no vertex of the region may lie inside
        the polygon (a notch reaching in through a corner). Only proper crossings count;
        a corner on the boundary is judged by ``contains``.
        """
        if not all(self.contains(float(x), float(y)) for x, y in corners):
            return False
        region = np.asarray(self.polygon, dtype=float)
        a0, a1 = region, np.roll(region, -1, axis=0)  # region edges (r, 2)
        b0, b1 = corners, np.roll(corners, -1, axis=0)  # polygon edges (m, 2)

        def side(p: FloatArray, q: FloatArray, r: FloatArray) -> FloatArray:
            """Sign of the turn p -> q -> r, broadcast."""
            d1, d2 = q - p, r - p
            return np.asarray(np.sign(d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]))

        ra0, ra1, rb0, rb1 = a0[:, None], a1[:, None], b0[None], b1[None]
        crosses = (side(ra0, ra1, rb0) * side(ra0, ra1, rb1) < 0) & (
            side(rb0, rb1, ra0) * side(rb0, rb1, ra1) < 0
        )
        if crosses.any():
            return False
        # a region vertex strictly inside the convex polygon: on the same side of every edge
        turns = side(b0[None], b1[None], region[:, None])  # (r, m)
        inside = np.all(turns > 0, axis=1) | np.all(turns < 0, axis=1)
        return not bool(inside.any())

    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the polygon, metres."""
        xs = [p[0] for p in self.polygon]
        ys = [p[1] for p in self.polygon]
        return min(xs), max(xs), min(ys), max(ys)


class Environment(_Model):
    """Obstacles and floor of a scenario."""

    obstacles: list[Obstacle] = Field(
        default_factory=list, description="Obstacles, in the world frame."
    )
    floor_region: FloorRegion | None = Field(
        None, description="Where the base may stand; anywhere on the floor when omitted."
    )
    floor_collision: bool = Field(
        True, description="Treat the floor (z <= 0) as an obstacle for the arm's links."
    )

    def obstacle_label(self, index: int) -> str:
        """A name for obstacle ``index`` in messages."""
        ob = self.obstacles[index]
        return ob.name or f"{ob.kind} #{index}"


class Footprint(_Model):
    """The mobile base body: a box standing on the floor, centred on the base pose."""

    length_m: float = Field(0.8, gt=0, description="Extent along the base heading x, metres.")
    width_m: float = Field(0.6, gt=0, description="Extent across the heading (y), metres.")
    height_m: float = Field(0.5, gt=0, description="Height of the body above the floor, metres.")

    def corners(self, x: float, y: float, yaw: float) -> FloatArray:
        """``(4, 2)`` floor corners (x, y), metres, world frame, of the body of a base at
        ``(x, y)`` heading ``yaw`` (radians), in order around the rectangle."""
        hl, hw = self.length_m / 2, self.width_m / 2
        local = np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])  # base frame M
        c, s = np.cos(yaw), np.sin(yaw)
        return np.asarray(local @ np.array([[c, s], [-s, c]]) + np.array([x, y]))

    def box_transform(self, world_T_base: FloatArray) -> FloatArray:
        """World <- footprint-box-centre transform for a base at ``world_T_base``."""
        local = make_transform(np.eye(3), [0.0, 0.0, self.height_m / 2])
        return world_T_base @ local

    @property
    def size(self) -> Vec3:
        return (self.length_m, self.width_m, self.height_m)
