"""Morton (Z-order) codes of a regular 3D grid of cells, and face neighbours among them.

A linear octree (Gargantini 1982, "An effective way to represent quadtrees", CACM 25(12))
stores only its leaves, each as the Morton code of its integer cell index ``(i, j, k)``:
the bits of the three indices interleaved, bit ``b`` of ``i`` (x) at code bit ``3b``,
of ``j`` (y) at ``3b + 1``, of ``k`` (z) at ``3b + 2`` -- the libmorton convention. With
21 bits per axis a code fits 63 bits of a ``uint64``. Sorting leaves by code orders them
along the Z curve, so any code is found in a sorted array by binary search.

Interleaving is done with the "magic bits" method: the 21 bits of an index are spread
three apart by five shift-or-mask rounds (shifts 32, 16, 8, 4, 2; each mask keeps the
bits that land in their final groups), and gathered back by the reverse rounds. All
operands, masks and shift counts are ``np.uint64``: mixing a signed integer into a
``uint64`` operation makes numpy promote to float64 and silently lose bits.

Neighbours are found without decoding, by *dilated integer* arithmetic (Tropf & Herzog
1981, "Multidimensional range search in dynamically balanced trees", Angewandte
Informatik 2; Schrack 1992, "Finding neighbors of equal size in linear quadtrees and
octrees in constant time", CVGIP: Image Understanding 55(3)). The x index is stored in
the bits of ``X_BITS`` (a "dilated" integer). To add 1 to it, set every other bit to 1 so
that the carry runs across them: ``((code | ~X_BITS) + 1) & X_BITS``; to subtract 1, clear
them so that the borrow runs across them: ``((code & X_BITS) - 1) & X_BITS``. The y and z
bits are kept as they were. The same holds for y and z with their masks.
"""

from __future__ import annotations

import numpy as np

from baseloc_core.types import BoolArray, FloatArray, IntArray, UIntArray

BITS_PER_AXIS = 21
"""Bits of each cell index in a code."""
MAX_INDEX = (1 << BITS_PER_AXIS) - 1
"""Largest cell index a code holds on any axis (2,097,151)."""

_U = np.uint64
_SHIFTS = (_U(32), _U(16), _U(8), _U(4), _U(2))
# _MASKS[r] holds the bits of a 21-bit index after r spreading rounds.
_MASKS = (
    _U(0x00000000001FFFFF),
    _U(0x001F00000000FFFF),
    _U(0x001F0000FF0000FF),
    _U(0x100F00F00F00F00F),
    _U(0x10C30C30C30C30C3),
    _U(0x1249249249249249),
)

X_BITS = _MASKS[-1]
"""Code bits that hold the x index (bits 0, 3, 6, ..., 60)."""
AXIS_BITS = (X_BITS, X_BITS << _U(1), X_BITS << _U(2))
"""Code bits of the x, y and z index."""


def _spread(v: UIntArray) -> UIntArray:
    v = v & _MASKS[0]
    for shift, mask in zip(_SHIFTS, _MASKS[1:], strict=True):
        v = (v | (v << shift)) & mask
    return v


def _compact(v: UIntArray) -> UIntArray:
    v = v & _MASKS[-1]
    for shift, mask in zip(reversed(_SHIFTS), reversed(_MASKS[:-1]), strict=True):
        v = (v ^ (v >> shift)) & mask
    return v


def encode(indices: IntArray) -> UIntArray:
    """Morton codes of integer cell indices.

    Parameters
    ----------
    indices:
        ``(n, 3)`` cell indices ``(i, j, k)`` along x, y, z, each in ``[0, MAX_INDEX]``.

    Returns
    -------
    numpy.ndarray
        ``(n,)`` uint64 codes (x in bit 0, y in bit 1, z in bit 2).

    Raises
    ------
    ValueError
        When an index is negative or above ``MAX_INDEX``.
    """
    ijk = np.asarray(indices)
    if ijk.size and (ijk.min() < 0 or ijk.max() > MAX_INDEX):
        raise ValueError(f"Morton cell indices must lie in [0, {MAX_INDEX}]")
    u: UIntArray = ijk.astype(np.uint64)
    codes: UIntArray = _spread(u[:, 0]) | (_spread(u[:, 1]) << _U(1)) | (_spread(u[:, 2]) << _U(2))
    return codes


def decode(codes: UIntArray) -> IntArray:
    """Integer cell indices ``(n, 3)`` (int64) of Morton codes ``(n,)``; inverse of ``encode``."""
    c = np.asarray(codes, dtype=np.uint64)
    out = np.stack([_compact(c >> _U(axis)) for axis in range(3)], axis=1)
    return out.astype(np.int64)


def face_neighbour(codes: UIntArray, axis: int, step: int) -> tuple[UIntArray, BoolArray]:
    """Codes of the face neighbours one cell away along an axis, without decoding.

    Parameters
    ----------
    codes:
        ``(n,)`` uint64 Morton codes.
    axis:
        0, 1 or 2 for x, y, z.
    step:
        +1 or -1: the neighbour on the upper or the lower side.

    Returns
    -------
    neighbours:
        ``(n,)`` uint64 codes of the neighbours (dilated add or subtract, module docstring).
    inside:
        ``(n,)`` True where the neighbour lies in the code range (index stays within
        ``[0, MAX_INDEX]``); elsewhere ``neighbours`` is meaningless.
    """
    c = np.asarray(codes, dtype=np.uint64)
    own = AXIS_BITS[axis]
    others = ~own
    bits = c & own
    if step == 1:
        moved = ((c | others) + _U(1)) & own
        inside = bits != own
    elif step == -1:
        moved = (bits - _U(1)) & own
        inside = bits != _U(0)
    else:
        raise ValueError(f"step must be +1 or -1, not {step}")
    return (c & others) | moved, inside


def face_adjacency(codes: UIntArray) -> IntArray:
    """Every pair of cells that share a face, by neighbour search among sorted codes.

    Each cell's upper neighbour along x, y and z is computed in Morton space
    (``face_neighbour``) and looked up in the sorted codes with ``np.searchsorted``; the
    lower neighbours need no search, since they find the same pairs from the other cell.
    All cells are at one octree level, so a found code is a true face neighbour.

    Parameters
    ----------
    codes:
        ``(n,)`` uint64 Morton codes, pairwise distinct.

    Returns
    -------
    numpy.ndarray
        ``(e, 2)`` int64 index pairs ``(i, j)`` into ``codes``, ``i < j``, sorted
        lexicographically; each pair appears once.
    """
    c = np.asarray(codes, dtype=np.uint64)
    order = np.argsort(c, kind="stable")
    ordered = c[order]
    found: list[IntArray] = []
    for axis in range(3):
        neighbours, inside = face_neighbour(c, axis, 1)
        at = np.minimum(np.searchsorted(ordered, neighbours), len(c) - 1)
        hit = inside & (ordered[at] == neighbours)
        i = np.flatnonzero(hit)
        j = order[at[hit]]
        found.append(np.stack([np.minimum(i, j), np.maximum(i, j)], axis=1))
    pairs = np.concatenate(found).astype(np.int64)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def grid_coordinates(points: FloatArray, cell_size: float) -> FloatArray:
    """Positions in units of cells: ``points / cell_size``, snapped onto near boundaries.

    Cell ``(i, j, k)`` is the box ``[i, i + 1) x [j, j + 1) x [k, k + 1)`` in these units,
    so a world coordinate ``c`` lies in cell ``floor(c / cell_size)``. A coordinate within
    ``1e-9`` cells of an integer is set to that integer, so that a point meant to lie on a
    cell boundary (``0.3`` at a ``0.1`` m cell size, whose quotient is
    ``2.9999999999999996``) is treated as lying on it.

    Parameters
    ----------
    points:
        ``(n, 3)`` positions, metres (world frame).
    cell_size:
        Edge length of a cell, metres.

    Returns
    -------
    numpy.ndarray
        ``(n, 3)`` positions in cells.
    """
    u = np.asarray(points, dtype=float) / cell_size
    nearest = np.rint(u)
    return np.where(np.abs(u - nearest) <= 1e-9, nearest, u)
