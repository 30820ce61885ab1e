"""Spheres whose union holds a Coal collision geometry, for the prefilter of ``coal``.

What must be held is what Coal tests: every triangle of a mesh (Coal's meshes are triangle
soups, so their surface), the whole solid of a primitive. The geometry is cut into convex
pieces, each given by points whose convex hull holds it: the triangles of a mesh, split at
their edge midpoints until no edge is longer than ``1 / (2 count)`` of the mesh's largest
extent; the cells of a box; octagonal prisms around slices of a cylinder or capsule (the
capsule within the cylinder of its full length; the octagon's inscribed circle is the
radius). A sphere is convex, so a sphere holding the points of a piece holds the piece. The
pieces are grouped by k-means (Lloyd's algorithm, seeded by farthest-point sampling) on their
centroids, and each group is bounded by the ball centred on its points' bounding box, of
radius the distance of its farthest point. A sphere geometry is its own cover; any other
shape is covered as its local bounding box.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any

import coal
import numpy as np

from baseloc_core.types import FloatArray, IntArray

_LLOYD_ITERATIONS = 50


@dataclass(frozen=True)
class SphereCover:
    """Spheres holding one geometry, in one frame (metres).

    Attributes
    ----------
    centres, radii:
        ``(k, 3)`` centres and ``(k,)`` radii of spheres whose union holds the geometry.
    ball_centre, ball_radius:
        ``(3,)`` centre and radius of one ball holding the geometry.
    """

    centres: FloatArray
    radii: FloatArray
    ball_centre: FloatArray
    ball_radius: float

    def moved(self, transform: FloatArray) -> SphereCover:
        """The cover seen from a frame in which this one sits at ``transform`` (4, 4)."""
        rot, shift = transform[:3, :3], transform[:3, 3]
        return SphereCover(
            self.centres @ rot.T + shift,
            self.radii,
            rot @ self.ball_centre + shift,
            self.ball_radius,
        )


def sphere_cover(geometry: Any, count: int) -> SphereCover:
    """``count`` spheres (some may repeat) holding ``geometry``, in the geometry's frame."""
    if isinstance(geometry, coal.Sphere):
        radius = float(geometry.radius)
        return SphereCover(np.zeros((count, 3)), np.full(count, radius), np.zeros(3), radius)
    pieces = _pieces(geometry, count)
    ball_centre, ball_radius = _ball(pieces.reshape(-1, 3))
    labels = _kmeans(pieces.mean(axis=1), count)
    balls = [_ball(pieces[labels == j].reshape(-1, 3)) for j in np.unique(labels)]
    balls += balls[-1:] * (count - len(balls))
    return SphereCover(
        np.array([c for c, _ in balls]), np.array([r for _, r in balls]), ball_centre, ball_radius
    )


def _pieces(geometry: Any, count: int) -> FloatArray:
    """``(n, p, 3)`` points of the convex pieces of ``geometry``, metres, its frame."""
    if isinstance(geometry, coal.BVHModelBase):
        vertices = np.asarray(geometry.vertices(), dtype=float)
        triangles = np.array(
            [[geometry.tri_indices(i)[k] for k in range(3)] for i in range(geometry.num_tris)],
            dtype=np.int64,
        ).reshape(-1, 3)
        size = float(np.max(np.ptp(vertices, axis=0)))
        return _split(vertices[triangles], size / (2 * count))
    if isinstance(geometry, coal.Cylinder | coal.Capsule):
        radius, half = float(geometry.radius), float(geometry.halfLength)
        if isinstance(geometry, coal.Capsule):
            half += radius
        angles = (np.arange(8) + 0.5) * (math.pi / 4)
        ring = np.column_stack([np.cos(angles), np.sin(angles)]) * (radius / math.cos(math.pi / 8))
        heights = np.linspace(-half, half, _slices(2 * half, 2 * radius, count) + 1)
        slabs = [
            np.vstack([np.column_stack([ring, np.full(8, z)]) for z in (z0, z1)])
            for z0, z1 in itertools.pairwise(heights)
        ]
        return np.array(slabs)
    if isinstance(geometry, coal.Box):
        high = np.asarray(geometry.halfSide, dtype=float)
        low = -high
    else:
        geometry.computeLocalAABB()
        low = np.asarray(geometry.aabb_local.min_, dtype=float)
        high = np.asarray(geometry.aabb_local.max_, dtype=float)
    side = high - low
    thinnest = max(float(side.min()), float(side.max()) / (2 * count))
    cuts = [
        np.linspace(lo, hi, _slices(s, thinnest, count) + 1)
        for lo, hi, s in zip(low, high, side, strict=True)
    ]
    cells = [
        list(itertools.product(*((c[i], c[i + 1]) for c, i in zip(cuts, index, strict=True))))
        for index in itertools.product(*(range(len(c) - 1) for c in cuts))
    ]
    return np.array(cells, dtype=float)


def _slices(length: float, width: float, count: int) -> int:
    """Slices of about ``width`` along ``length``, at most ``2 count``."""
    if width <= 0.0:
        return 1
    return int(min(max(round(length / width), 1), 2 * count))


def _split(triangles: FloatArray, longest: float) -> FloatArray:
    """Triangles ``(n, 3, 3)`` split in four at their edge midpoints until no edge is longer
    than ``longest``; the pieces cover the same surface."""
    done = []
    while len(triangles):
        edges = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2).max(axis=1)
        small = edges <= longest
        done.append(triangles[small])
        a, b, c = (triangles[~small][:, k] for k in range(3))
        ab, bc, ca = (a + b) / 2, (b + c) / 2, (c + a) / 2
        quads = [(a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca)]
        triangles = np.stack([np.stack(t, axis=1) for t in quads], axis=1).reshape(-1, 3, 3)
    return np.concatenate(done)


def _kmeans(points: FloatArray, count: int) -> IntArray:
    """Labels ``(n,)`` of at most ``count`` groups of ``points`` (Lloyd's algorithm)."""
    first = int(np.argmax(np.sum((points - points.mean(axis=0)) ** 2, axis=1)))
    seeds = [first]
    near = np.sum((points - points[first]) ** 2, axis=1)
    for _ in range(1, min(count, len(points))):
        seeds.append(int(np.argmax(near)))
        near = np.minimum(near, np.sum((points - points[seeds[-1]]) ** 2, axis=1))
    means = points[seeds]
    labels = np.full(len(points), -1, dtype=np.int64)
    for _ in range(_LLOYD_ITERATIONS):
        # nearest mean: |p - u|^2 = |p|^2 - 2 p.u + |u|^2, and |p|^2 is the same for all u
        new = np.argmin(np.sum(means**2, axis=1) - 2.0 * points @ means.T, axis=1)
        if np.array_equal(new, labels):
            break
        labels = new
        sizes = np.bincount(labels, minlength=len(means))
        for axis in range(3):
            sums = np.bincount(labels, weights=points[:, axis], minlength=len(means))
            means[:, axis] = np.where(sizes > 0, sums / np.maximum(sizes, 1), means[:, axis])
    return labels


def _ball(points: FloatArray) -> tuple[FloatArray, float]:
    """A ball holding ``points`` ``(n, 3)``: the middle of their bounding box, the distance
    of the farthest one."""
    centre = (points.min(axis=0) + points.max(axis=0)) / 2
    return centre, float(np.sqrt(np.max(np.sum((points - centre) ** 2, axis=1))))
