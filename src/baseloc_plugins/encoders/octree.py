"""The task path as the leaves of a linear octree (paper section 2.1).

The path is voxelised at one octree level: the leaves are the cells of edge
``cell_size_m`` that the polyline passes through, found with a 3D DDA (Amanatides & Woo
1987, "A fast voxel traversal algorithm for ray tracing", Eurographics) and stored as
Morton codes (Gargantini 1982; see ``morton``).

Voxelisation rules
------------------
* Cell ``(i, j, k)`` is ``[i, i+1) x [j, j+1) x [k, k+1)`` in units of cells: world
  coordinates are divided by the cell size (``morton.grid_coordinates``) and floored, so
  a point on a boundary belongs to the cell above it. Every point strictly inside the
  stretch of path a cell holds lies in that cell by this rule; so does the first vertex.
* Along a segment the DDA leaves a cell where the path reaches its boundary: at
  coordinate ``i + 1`` going up, at ``i`` going down (the point on the boundary still
  belongs to cell ``i``, so a path that starts on a boundary and goes down spends zero
  length in its first cell).
* A crossing exactly at a segment's end is not taken; the next segment decides. It
  crosses at its start if it goes on upward or runs along the boundary it arrived on,
  and not if it turns back, so a path that only touches a face does not visit the cell
  behind it, and the last cell holds the path's end point.
* Crossings of two or three boundaries at the same parameter are taken one axis at a
  time, x before y before z, so the intermediate cells (of zero path length) are
  included and consecutive cells always share a face (a 6-connected supercover).
* A cell holds the arc-length range between the crossing that enters it and the one
  that leaves it, so consecutive ranges meet exactly and they run from 0 to L.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from baseloc_core.errors import ConfigError
from baseloc_core.interfaces import EncoderTags, SpaceEncoder
from baseloc_core.types import FloatArray, IntArray, TaskCells, TaskPath, UIntArray
from baseloc_plugins.encoders import morton


def voxelise(u: FloatArray, arc: FloatArray) -> tuple[IntArray, FloatArray]:
    """Cells a polyline passes through, in path order, with the arc lengths of crossings.

    Vectorised over segments and crossings: the cell each segment ends in is known from
    its end point alone, which fixes the boundaries each segment crosses; those crossings
    are then sorted by (segment, parameter, axis).

    Parameters
    ----------
    u:
        ``(p, 3)`` polyline vertices in units of cells (``morton.grid_coordinates``).
    arc:
        ``(p,)`` arc length of every vertex, metres.

    Returns
    -------
    cells:
        ``(n, 3)`` int64 cell indices in path order; consecutive ones share a face.
    t_cross:
        ``(n - 1,)`` arc length (metres) at which the path passes from cell ``c`` to
        ``c + 1``, non-decreasing.
    """
    a, b = u[:-1], u[1:]
    d = b - a
    # Each segment ends in the cell of its end point, except that a crossing exactly at
    # the end is not taken (going up onto a boundary, it stays in the cell below).
    end = np.where(d > 0, np.ceil(b) - 1.0, np.floor(b)).astype(np.int64)
    start = np.vstack([np.floor(u[:1]).astype(np.int64), end[:-1]])
    steps = (end - start).ravel()
    counts = np.abs(steps)
    seg, axis = np.divmod(np.repeat(np.arange(steps.size), counts), 3)
    rank = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    up = steps[seg * 3 + axis] > 0
    boundary = start[seg, axis] + np.where(up, rank + 1, -rank)
    # On an axis the segment does not move along, the only crossing is the step at its
    # start onto the boundary it lies on (boundary == a there, so s = 0).
    span = d[seg, axis]
    s = (boundary - a[seg, axis]) / np.where(span == 0, 1.0, span)
    order = np.lexsort((axis, s, seg))
    seg, axis, s, up = seg[order], axis[order], s[order], up[order]
    delta = np.zeros((len(s) + 1, 3), dtype=np.int64)
    delta[0] = start[0]
    delta[np.arange(1, len(s) + 1), axis] = np.where(up, 1, -1)
    cells = np.cumsum(delta, axis=0)
    t_cross = arc[seg] + s * (arc[seg + 1] - arc[seg])
    return cells, t_cross


def voxelise_reference(u: FloatArray, arc: FloatArray) -> tuple[IntArray, FloatArray]:
    """Plain-loop 3D DDA (Amanatides & Woo 1987); same contract and result as ``voxelise``.

    Walks each segment from the current cell. On each axis the next boundary up is
    ``cell + 1``, crossed if it lies strictly before the segment's end point, or at its
    start when the segment runs along it (floor convention); the next boundary down is
    ``cell``, crossed if it lies strictly above the end point. The nearest crossing
    (lowest axis on ties) is stepped through, until none is left.
    """
    cell = [int(np.floor(c)) for c in u[0]]
    cells, t_cross = [tuple(cell)], []
    for m in range(len(u) - 1):
        a, b = u[m], u[m + 1]
        while True:
            best: tuple[float, int, int] | None = None
            for ax in range(3):
                if b[ax] > a[ax] and cell[ax] + 1 < b[ax]:
                    s, step = (cell[ax] + 1 - a[ax]) / (b[ax] - a[ax]), 1
                elif b[ax] == a[ax] and cell[ax] + 1 == a[ax]:
                    s, step = 0.0, 1
                elif b[ax] < a[ax] and cell[ax] > b[ax]:
                    s, step = (cell[ax] - a[ax]) / (b[ax] - a[ax]), -1
                else:
                    continue
                if best is None or s < best[0]:
                    best = (float(s), ax, step)
            if best is None:
                break
            s, ax, step = best
            cell[ax] += step
            cells.append(tuple(cell))
            t_cross.append(float(arc[m] + s * (arc[m + 1] - arc[m])))
    return np.array(cells, dtype=np.int64), np.array(t_cross, dtype=float)


def _check_extent(u: FloatArray, cell_size: float) -> None:
    """Refuse a path whose cells, taken from the smallest index, overflow 21 bits."""
    span = np.floor(u.max(axis=0)) - np.floor(u.min(axis=0)) + 1
    if span.max() > morton.MAX_INDEX + 1:
        axis = "xyz"[int(np.argmax(span))]
        needed = cell_size * span.max() / (morton.MAX_INDEX + 1)
        raise ConfigError(
            f"The task path is too large for the octree resolution: it spans {span.max():.0f} "
            f"cells along {axis} at cell_size_m = {cell_size} m, more than the "
            f"{morton.MAX_INDEX + 1} a Morton code holds (21 bits per axis). "
            f"Use a cell_size_m of at least {needed:.3g} m, or split the task path."
        )


def _check_single_visits(
    cells: IntArray, codes: UIntArray, t_lo: FloatArray, t_hi: FloatArray, path: TaskPath, h: float
) -> None:
    """Refuse a path that comes back into a cell it has left, naming the first place."""
    order = np.argsort(codes, kind="stable")
    repeat = np.flatnonzero(codes[order][1:] == codes[order][:-1])
    if repeat.size == 0:
        return
    first, again = order[repeat], order[repeat + 1]
    k = int(np.argmin(again))
    left, back = float(t_hi[first[k]]), float(t_lo[again[k]])
    centre = ", ".join(f"{c:g}" for c in (cells[first[k]] + 0.5) * h)
    n_cells = np.unique(codes[order][repeat]).size
    closed = bool(np.array_equal(path.points[0], path.points[-1]))
    why = (
        "The task path is closed (its last vertex is its first), so it comes back into the "
        "cell it starts in. "
        if closed
        else ""
    )
    fix = (
        f"End the path short of its start (more than {np.sqrt(3) * h:.3g} m, a cell "
        "diagonal, away), or use a smaller cell_size_m."
        if closed
        else f"Use a smaller cell_size_m (now {h:g} m) than the distance at which the path "
        "comes back near itself."
    )
    raise ConfigError(
        f"{why}The task path re-enters a cell it has left: it leaves the cell centred at "
        f"({centre}) m at t = {left:.6g} m and comes back at t = {back:.6g} m "
        f"({n_cells} cell{'s' if n_cells > 1 else ''} entered more than once). An octree "
        f"cell holds one contiguous stretch of the path. {fix}"
    )


class OctreeEncoder(SpaceEncoder):
    """Leaves of a linear octree at one level along the path, in Morton code.

    Cells are ordered by arc length. Codes are taken relative to the smallest cell index
    of the path on each axis (``floor(centres / cell_size_m)`` minus ``decode(codes)``
    gives that origin back), so the path may span 2**21 cells per axis wherever it lies.
    Supercover cells at corner and edge crossings hold zero path length but count with
    their full volume; their representative point is the crossing point, on their
    boundary.

    Each cell holds one contiguous stretch of the path: a path that comes back into a cell
    it has left (it approaches itself closer than about the cell size) is refused with a
    ``ConfigError`` naming where. A closed loop (last vertex == first) comes back into its
    first cell, so it is refused too, unless the whole loop lies in one cell.
    """

    name: ClassVar[str] = "octree"

    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid", frozen=True)

        cell_size_m: float = Field(
            0.25,
            gt=0.0,
            description="Edge length of a leaf cell, metres. Cells are aligned with world "
            "multiples of it. Default 0.25 m.",
        )

    params: Params

    def tags(self) -> EncoderTags:
        return EncoderTags(unique_codes=True, contiguous=True)

    def encode(self, path: TaskPath) -> TaskCells:
        h = self.params.cell_size_m
        pts = np.asarray(path.points, dtype=float)
        u = morton.grid_coordinates(pts, h)
        _check_extent(u, h)
        arc = path.arc_lengths
        cells, t_cross = voxelise(u, arc)
        t_lo = np.concatenate([[0.0], t_cross])
        t_hi = np.concatenate([t_cross, [arc[-1]]])
        origin = cells.min(axis=0)
        codes = morton.encode(cells - origin)
        _check_single_visits(cells, codes, t_lo, t_hi, path, h)
        # Each cell is represented by the path point in the middle of its stretch, except
        # the first and last cells: the path's own ends, so that a plan that covers every
        # cell reaches both ends exactly (the motion check verifies the rest).
        t_ref = 0.5 * (t_lo + t_hi)
        t_ref[0], t_ref[-1] = 0.0, float(arc[-1])
        n = len(codes)
        return TaskCells(
            codes=codes,
            centres=(cells.astype(np.float64) + 0.5) * h,
            sizes=np.full(n, h),
            volumes=np.full(n, h**3),
            t_lo=t_lo,
            t_hi=t_hi,
            points=path.point_at(t_ref),
            t_ref=t_ref,
            adjacency=morton.face_adjacency(codes),
            path_length=float(arc[-1]),
            rotations=path.rotation_at(t_ref),
        )
