"""Which (configuration, collision pair) are certainly free, decided in numpy before Coal.

Every arm geometry carries a ``SphereCover`` (``_coal_spheres``) on a frame of the kinematic
model's ``link_frames``: one ball and ``k`` smaller spheres, each set holding the geometry.
The other side of a pair is an oriented box in the arm base frame A holding an obstacle,
the floor or the base footprint (``Boxes``), or another arm geometry's cover. A pair is
free for sure when the ball, or every one of the ``k`` spheres, is farther than
``clearance`` (the security margin plus a slack for rounding and Coal's tolerance) from the
box, or from the other geometry's ball or every one of its spheres: the geometries are
then farther apart than the margin. Nothing is ever decided to collide here; the pairs
left go to Coal.

The distance of a point ``p`` from a box is ``|max(|R^T (p - c)| - h, 0)|`` (the excess
of its box coordinates over the half sizes). Every test reads "farther than", so that a
configuration with a NaN coordinate is never cleared. Per call, in turn: all the sphere
centres of one geometry over the batch in one matrix product with the rows ``[R | t]`` of
its link frames; the balls of a geometry over the batch lie in the bounding box of their
centres grown by the radius, so a box or another geometry missing that is free for the
whole batch; then for the remaining combinations, each configuration's ball; where the
ball comes too close, the ``k`` spheres.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from baseloc_core.types import BoolArray, FloatArray, IntArray
from baseloc_plugins.collision._coal_spheres import SphereCover

_CHUNK = 1024
"""Configurations whose link frames are taken at a time (about 1 MB for a 6-joint arm)."""


@dataclass(frozen=True)
class ArmSpheres:
    """The sphere covers of the arm's geometries on the frames of ``link_frames``.

    ``frames``: ``(g,)`` index of the link frame of each geometry. ``maps``: ``(g, 3 (k +
    1), 12)``: ``maps[i]`` times the first three rows ``[R | t]`` of a link frame,
    flattened, are the coordinates in A of geometry ``i``'s ball then ``k`` spheres,
    ``(3, k + 1)`` flattened. ``radii``: ``(g, k + 1)``, the ball's first, metres.
    """

    frames: IntArray
    maps: FloatArray
    radii: FloatArray

    @classmethod
    def of(cls, frames: list[int], covers: list[SphereCover]) -> ArmSpheres:
        """Stack covers of the same sphere count, given in their link frames."""
        count = len(covers[0].radii) + 1 if covers else 1
        maps = np.zeros((len(covers), 3, count, 3, 4))
        for cover, out in zip(covers, maps, strict=True):
            centres = np.vstack([cover.ball_centre, cover.centres])
            for axis in range(3):
                out[axis, :, axis, :3] = centres
                out[axis, :, axis, 3] = 1.0
        radii = [np.concatenate([[c.ball_radius], c.radii]) for c in covers]
        return cls(
            np.array(frames, dtype=np.int64),
            maps.reshape(len(covers), 3 * count, 12),
            np.array(radii).reshape(len(covers), count),
        )


@dataclass(frozen=True)
class Boxes:
    """Oriented boxes, each holding one obstacle (or the floor, the footprint).

    ``axes``: ``(b, 3, 3)``, columns the box axes; ``centres`` ``(b, 3)`` and ``halves``
    ``(b, 3)`` (half sizes), metres; ``reach`` ``(b,)``: radius of a ball about the centre
    holding the obstacle, metres.
    """

    axes: FloatArray
    centres: FloatArray
    halves: FloatArray
    reach: FloatArray

    def moved(self, transform: FloatArray) -> Boxes:
        """The boxes seen from a frame in which their frame sits at ``transform`` (4, 4)."""
        rot, shift = transform[:3, :3], transform[:3, 3]
        return Boxes(rot @ self.axes, self.centres @ rot.T + shift, self.halves, self.reach)

    def __getitem__(self, rows: IntArray | slice) -> Boxes:
        return Boxes(self.axes[rows], self.centres[rows], self.halves[rows], self.reach[rows])

    def __add__(self, other: Boxes) -> Boxes:
        return Boxes(
            np.concatenate([self.axes, other.axes]),
            np.concatenate([self.centres, other.centres]),
            np.concatenate([self.halves, other.halves]),
            np.concatenate([self.reach, other.reach]),
        )


def sphere_centres(
    spheres: ArmSpheres, link_frames: Callable[[FloatArray], FloatArray], q: FloatArray
) -> list[FloatArray]:
    """Where the spheres are for a batch of configurations.

    Parameters
    ----------
    spheres:
        The arm's covers.
    link_frames:
        ``KinematicModel.link_frames``: ``(n, F, 4, 4)`` link frames in A of ``(n, dof)``
        joint vectors.
    q:
        ``(m, dof)`` joint vectors.

    Returns
    -------
    list
        Per geometry, ``(3, k + 1, m)``: coordinates in A (metres) of its ball, then its
        ``k`` spheres, at each configuration. Computed ``_CHUNK`` configurations at a time,
        so that their link frames are still in the cache.
    """
    m = q.shape[0]
    centres = [np.empty((w.shape[0], m)) for w in spheres.maps]
    for start in range(0, m, _CHUNK):
        frames = np.ascontiguousarray(link_frames(q[start : start + _CHUNK]))
        rows = frames.reshape(frames.shape[0], -1)
        for out, f, w in zip(centres, spheres.frames, spheres.maps, strict=True):
            np.matmul(w, rows[:, 16 * f : 16 * f + 12].T, out=out[:, start : start + len(rows)])
    return [c.reshape(3, -1, m) for c in centres]


def undecided(
    spheres: ArmSpheres,
    centres: list[FloatArray],
    boxes: Boxes,
    paired: BoolArray,
    self_pairs: IntArray,
    clearance: float,
) -> tuple[BoolArray, BoolArray]:
    """The pairs that may collide, for a batch of configurations.

    Parameters
    ----------
    spheres:
        The arm's covers.
    centres:
        Their centres over the batch (``sphere_centres``).
    boxes:
        ``b`` boxes in A.
    paired:
        ``(g, b)`` bool: geometry ``i`` is checked against box ``j``.
    self_pairs:
        ``(p, 2)`` indices of checked geometry pairs.
    clearance:
        Geometries farther apart than this (metres) are free.

    Returns
    -------
    tuple
        ``(g, b, m)`` and ``(p, m)`` bool, False where the pair is free for sure.
    """
    m = centres[0].shape[2] if centres else 0
    balls = [c[:, 0] for c in centres]
    low = np.array([b.min(axis=1) for b in balls]).reshape(-1, 3) - spheres.radii[:, :1]
    high = np.array([b.max(axis=1) for b in balls]).reshape(-1, 3) + spheres.radii[:, :1]

    box_open = np.zeros((len(balls), len(boxes.reach), m), dtype=bool)
    near_boxes = paired & _boxes_near(low, high, boxes, clearance)
    for g in np.flatnonzero(near_boxes.any(axis=1)):
        which = np.flatnonzero(near_boxes[g])
        reach = (spheres.radii[g] + clearance) ** 2
        close = ~(_box_gaps(balls[g], boxes[which]) > reach[0])
        for j, b in enumerate(which):
            near = np.flatnonzero(close[j])
            if near.size:
                points = np.take(centres[g][:, 1:], near, axis=2).reshape(3, -1)
                gaps = _box_gaps(points, boxes[b : b + 1]).reshape(-1, near.size)
                box_open[g, b, near] = ~np.all(gaps > reach[1:, None], axis=0)

    self_open = np.zeros((len(self_pairs), m), dtype=bool)
    apart = (low[:, None] - high[None] > clearance) | (low[None] - high[:, None] > clearance)
    for p, (g, h) in enumerate(self_pairs):
        if apart[g, h].any():
            continue
        reach = (spheres.radii[g][:, None] + spheres.radii[h][None] + clearance) ** 2
        near = np.flatnonzero(~(_norm2(balls[g] - balls[h]) > reach[0, 0]))
        if near.size:
            first = np.take(centres[g][:, 1:], near, axis=2)
            second = np.take(centres[h][:, 1:], near, axis=2)
            farther = _norm2(first[:, :, None] - second[:, None]) > reach[1:, 1:, None]
            self_open[p, near] = ~np.all(farther.reshape(-1, near.size), axis=0)
    return box_open, self_open


def _boxes_near(low: FloatArray, high: FloatArray, boxes: Boxes, clearance: float) -> BoolArray:
    """``(g, b)``: box ``b`` comes within ``clearance`` of the bounding box ``low, high``
    ``(g, 3)`` of geometry ``g`` over the batch (tested with the box's ball against the
    bounding box, and with the bounding box's ball against the box)."""
    outside = np.maximum(np.maximum(low[:, None] - boxes.centres, boxes.centres - high[:, None]), 0)
    far_ball = np.sum(outside**2, axis=2) > (boxes.reach + clearance) ** 2
    middle, half_diagonal = (low + high) / 2, np.linalg.norm(high - low, axis=1) / 2
    far_box = (half_diagonal[:, None] + clearance) ** 2 < _box_gaps(middle.T, boxes).T
    near: BoolArray = ~(far_ball | far_box)
    return near


def _box_gaps(points: FloatArray, boxes: Boxes) -> FloatArray:
    """``(b, n)`` squared distances of ``points`` ``(3, n)`` from each box."""
    axes = boxes.axes.transpose(0, 2, 1).reshape(-1, 3)  # row 3 j + a: axis a of box j
    offsets = np.einsum("bi,bia->ba", boxes.centres, boxes.axes).reshape(-1, 1)
    local = axes @ points - offsets
    np.abs(local, out=local)
    local -= boxes.halves.reshape(-1, 1)
    np.maximum(local, 0.0, out=local)
    return _norm2(local.reshape(len(boxes.reach), 3, -1).transpose(1, 0, 2))


def _norm2(vectors: FloatArray) -> FloatArray:
    """Squared norms of ``vectors`` ``(3, ...)`` (coordinates first)."""
    norm2: FloatArray = vectors[0] ** 2 + vectors[1] ** 2 + vectors[2] ** 2
    return norm2
