"""Morton arithmetic and the ``octree`` and ``path_samples`` space encoders."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pydantic
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from baseloc_core.errors import ConfigError
from baseloc_core.interfaces import SpaceEncoder
from baseloc_core.registry import load_plugin
from baseloc_core.types import FloatArray, IntArray, TaskCells, TaskPath, rot_z
from baseloc_plugins.encoders import morton
from baseloc_plugins.encoders.octree import OctreeEncoder, voxelise, voxelise_reference
from baseloc_plugins.encoders.path_samples import PathSamplesEncoder

REFERENCE = json.loads((Path(__file__).parent / "data" / "morton.json").read_text())
MAX = morton.MAX_INDEX
PAPER_PATH = np.array([[45.0, 0.0, 31.25], [25.0, 0.0, 31.25], [25.0, 0.0, 23.25]])


def interleave(i: int, j: int, k: int) -> int:
    """Morton code by the definition: bit b of i, j, k at bits 3b, 3b+1, 3b+2."""
    code = 0
    for b in range(morton.BITS_PER_AXIS):
        code |= ((i >> b) & 1) << (3 * b) | ((j >> b) & 1) << (3 * b + 1)
        code |= ((k >> b) & 1) << (3 * b + 2)
    return code


def cell_indices(cells: TaskCells) -> IntArray:
    """World-aligned integer index of every cell, from its centre and size."""
    return np.rint(cells.centres / cells.sizes[:, None] - 0.5).astype(np.int64)


def octree(cell_size: float) -> OctreeEncoder:
    return OctreeEncoder({"cell_size_m": cell_size})


# ------------------------------------------------------------------------- Morton codes

index = st.one_of(st.integers(0, MAX), st.sampled_from([0, 1, 2, MAX - 1, MAX]))
index_triples = st.lists(st.tuples(index, index, index), min_size=1, max_size=50)


@pytest.mark.parametrize(("ijk", "code"), REFERENCE["encode"], ids=str)
def test_encode_reference(ijk: list[int], code: int) -> None:
    got = morton.encode(np.array([ijk]))
    assert got.dtype == np.uint64
    assert int(got[0]) == code == interleave(*ijk)
    assert morton.decode(got).tolist() == [ijk]


@pytest.mark.parametrize("case", REFERENCE["neighbours"], ids=lambda c: c["direction"])
def test_neighbour_reference(case: dict[str, object]) -> None:
    direction = str(case["direction"])
    code = morton.encode(np.array([case["of"]]))
    assert int(code[0]) == case["code"]
    found, inside = morton.face_neighbour(code, "xyz".index(direction[1]), int(direction[0] + "1"))
    assert inside.tolist() == [True]
    assert int(found[0]) == case["neighbour_code"]


@given(index_triples)
def test_encode_decode_round_trip(triples: list[tuple[int, int, int]]) -> None:
    ijk = np.array(triples, dtype=np.int64)
    codes = morton.encode(ijk)
    assert codes.dtype == np.uint64
    assert [int(c) for c in codes] == [interleave(*t) for t in triples]
    assert np.array_equal(morton.decode(codes), ijk)


@given(index_triples, st.integers(0, 2), st.sampled_from([1, -1]))
def test_neighbour_arithmetic_matches_decode_shift_encode(
    triples: list[tuple[int, int, int]], axis: int, step: int
) -> None:
    ijk = np.array(triples, dtype=np.int64)
    found, inside = morton.face_neighbour(morton.encode(ijk), axis, step)
    shifted = ijk.copy()
    shifted[:, axis] += step
    expected_inside = (shifted[:, axis] >= 0) & (shifted[:, axis] <= MAX)
    assert np.array_equal(inside, expected_inside)
    assert np.array_equal(found[inside], morton.encode(shifted[expected_inside]))


def test_codes_hold_21_bits_per_axis() -> None:
    top = morton.encode(np.array([[MAX, MAX, MAX]]))
    assert int(top[0]) == 2**63 - 1
    for bad in ([MAX + 1, 0, 0], [0, -1, 0], [0, 0, 2**40]):
        with pytest.raises(ValueError, match="must lie in"):
            morton.encode(np.array([bad]))


def test_face_adjacency_matches_brute_force() -> None:
    rng = np.random.default_rng(3)
    box = np.stack(np.meshgrid(*[np.arange(6)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    ijk = box[rng.choice(len(box), 120, replace=False)] + np.array([0, MAX - 5, 7])
    pairs = morton.face_adjacency(morton.encode(ijk))
    brute = [
        [i, j]
        for i in range(len(ijk))
        for j in range(i + 1, len(ijk))
        if np.abs(ijk[i] - ijk[j]).sum() == 1
    ]
    assert pairs.dtype == np.int64
    assert pairs.tolist() == brute
    assert morton.face_adjacency(np.zeros(0, dtype=np.uint64)).shape == (0, 2)


def test_grid_coordinates_snap_onto_boundaries() -> None:
    u = morton.grid_coordinates(np.array([[0.3, 0.7, -0.3], [0.30001, 0.0, 1e-12]]), 0.1)
    assert u[0].tolist() == [3.0, 7.0, -3.0]
    assert u[1, 0] != 3.0
    assert u[1, 2] == 0.0


# --------------------------------------------------------------------- octree: reference


def test_reference_voxelisation() -> None:
    cells = octree(1.0).encode(TaskPath(PAPER_PATH))
    ijk = cell_indices(cells)
    assert len(cells) == 29
    assert ijk[0].tolist() == [45, 0, 31]
    assert ijk[-1].tolist() == [25, 0, 23]
    assert np.array_equal(np.floor(np.array([[45.0, 0, 31], [25.0, 0, 23]])), ijk[[0, -1]])
    # The path starts on the face x = 45 going down: zero length in the first cell.
    assert cells.t_lo[0] == cells.t_hi[0] == 0.0
    assert cells.t_hi[-1] == cells.path_length == 28.0
    u = morton.grid_coordinates(PAPER_PATH, 1.0)
    ref_cells, ref_t = voxelise_reference(u, TaskPath(PAPER_PATH).arc_lengths)
    assert np.array_equal(ref_cells, ijk)
    assert np.array_equal(ref_t, cells.t_lo[1:])


# --------------------------------------------------------------- octree: random polylines


def random_polyline(rng: np.random.Generator, *, monotone: bool, lattice: bool) -> FloatArray:
    """Polyline vertices in metres at a unit cell size.

    ``monotone``: every coordinate moves one way along the whole path (so it never comes
    back into a cell). ``lattice``: vertices on a half-cell lattice, so that vertices
    on boundaries, segments along faces and edges, and simultaneous crossings are common.
    """
    n = int(rng.integers(2, 9))
    steps = rng.normal(scale=2.5, size=(n - 1, 3))
    steps[rng.random(steps.shape) < 0.25] = 0.0
    if monotone:
        steps = np.abs(steps) * rng.choice([-1.0, 1.0], size=3)
    start = rng.uniform(-20.0, 20.0, size=3)
    if lattice:
        steps, start = np.round(steps * 2) / 2, np.round(start * 2) / 2
    steps = steps[np.abs(steps).sum(axis=1) > 0]
    if len(steps) == 0:
        steps = np.array([[1.5, 0.0, 0.0]])
    vertices: FloatArray = start + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    return vertices


@pytest.mark.parametrize("seed", range(60))
def test_vectorised_dda_matches_scalar_dda(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = random_polyline(rng, monotone=seed % 3 == 0, lattice=seed % 2 == 0)
    h = float(rng.choice([1.0, 0.5, 0.1, 0.37]))
    u = morton.grid_coordinates(pts, h)
    arc = TaskPath(pts).arc_lengths
    fast, slow = voxelise(u, arc), voxelise_reference(u, arc)
    assert np.array_equal(fast[0], slow[0])
    assert np.array_equal(fast[1], slow[1])


def check_cells(cells: TaskCells, path: TaskPath, h: float) -> None:
    """Structural guarantees of an octree encoding."""
    n = len(cells)
    ijk = cell_indices(cells)
    assert cells.codes.dtype == np.uint64
    assert len(np.unique(cells.codes)) == n
    assert np.array_equal(morton.decode(cells.codes), ijk - ijk.min(axis=0))
    assert np.allclose(cells.centres, (ijk + 0.5) * h)
    assert np.array_equal(cells.sizes, np.full(n, h))
    assert np.allclose(cells.volumes, h**3)
    # t-ranges: ordered, meeting exactly, from 0 to L
    assert cells.t_lo[0] == 0.0
    assert cells.t_hi[-1] == cells.path_length == path.length
    assert np.array_equal(cells.t_hi[:-1], cells.t_lo[1:])
    assert np.all(cells.t_lo <= cells.t_hi)
    # consecutive cells share a face
    assert np.all(np.abs(np.diff(ijk, axis=0)).sum(axis=1) == 1)
    # representative points: on the path at t_ref, inside their (closed) cells
    # (the middle of the cell's stretch; the path's own ends for the first and last cell)
    assert np.allclose(cells.t_ref[1:-1], 0.5 * (cells.t_lo + cells.t_hi)[1:-1])
    assert cells.t_ref[0] == 0.0 and cells.t_ref[-1] == cells.path_length
    assert np.allclose(cells.points, path.point_at(cells.t_ref), rtol=0, atol=1e-12)
    lo, hi = ijk * h, (ijk + 1) * h
    assert np.all(cells.points >= lo - 1e-9 * h) and np.all(cells.points <= hi + 1e-9 * h)
    # adjacency: brute-force face neighbours, containing every consecutive pair
    diff = np.abs(ijk[:, None, :] - ijk[None, :, :]).sum(axis=2)
    brute = np.argwhere(np.triu(diff == 1))
    assert np.array_equal(cells.adjacency, brute)
    pairs = {tuple(p) for p in cells.adjacency.tolist()}
    assert all((i, i + 1) in pairs for i in range(n - 1))


@pytest.mark.parametrize("seed", range(40))
def test_octree_against_dense_sampling(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    h = float(rng.choice([1.0, 0.5, 0.3]))
    path = TaskPath(random_polyline(rng, monotone=True, lattice=seed % 2 == 0))
    cells = octree(h).encode(path)
    check_cells(cells, path, h)
    ijk = cell_indices(cells)

    spacing = h / 200
    t = np.arange(0.37 * spacing, path.length, spacing)
    hit = np.floor(morton.grid_coordinates(path.point_at(t), h)).astype(np.int64)
    dda = {tuple(c) for c in ijk.tolist()}
    assert {tuple(c) for c in hit.tolist()} <= dda

    # Every sample strictly inside a cell's stretch lies in that cell (floor convention).
    owner = np.searchsorted(cells.t_hi, t)
    eps = 1e-9 * path.length
    interior = (t > cells.t_lo[owner] + eps) & (t < cells.t_hi[owner] - eps)
    assert np.array_equal(hit[interior], ijk[owner[interior]])

    # t-ranges agree with the samples to the sample spacing; cells that no sample hits
    # hold less than one spacing of path (corner and edge cases of the supercover).
    for i in range(len(cells)):
        mine = t[np.all(hit == ijk[i], axis=1)]
        if mine.size:
            assert cells.t_lo[i] - eps <= mine.min() <= cells.t_lo[i] + spacing + eps
            assert cells.t_hi[i] - spacing - eps <= mine.max() <= cells.t_hi[i] + eps
        else:
            assert cells.t_hi[i] - cells.t_lo[i] < spacing + eps


def test_touching_a_face_and_running_along_it() -> None:
    # Reaching x = 1 and turning back: the cell behind the face is not visited.
    touch = octree(1.0).encode(
        TaskPath(np.array([[0.5, 0.5, 0.5], [1.0, 0.5, 0.5], [0.5, 0.8, 0.5]]))
    )
    assert cell_indices(touch).tolist() == [[0, 0, 0]]
    # Reaching x = 1 and running along the face: that stretch is in the cell above.
    along = octree(1.0).encode(
        TaskPath(np.array([[0.5, 0.5, 0.5], [1.0, 0.5, 0.5], [1.0, 0.9, 0.5]]))
    )
    assert cell_indices(along).tolist() == [[0, 0, 0], [1, 0, 0]]
    assert along.t_hi[0] == along.t_lo[1] == 0.5
    # Ending on a boundary: the end point stays in the cell it arrived from.
    end = octree(1.0).encode(TaskPath(np.array([[0.5, 0.5, 0.5], [2.0, 0.5, 0.5]])))
    assert cell_indices(end).tolist() == [[0, 0, 0], [1, 0, 0]]
    # A path along x = 0.3 at 0.1 m cells runs in cells x = 3 (0.3 / 0.1 < 3 in floats).
    face = octree(0.1).encode(TaskPath(np.array([[0.3, 0.05, 0.05], [0.3, 0.25, 0.05]])))
    assert set(cell_indices(face)[:, 0].tolist()) == {3}


def test_diagonal_through_corners_is_face_connected() -> None:
    path = TaskPath(np.array([[0.0, 0.0, 0.0], [3.0, 3.0, 3.0]]))
    cells = octree(1.0).encode(path)
    check_cells(cells, path, 1.0)
    # Through each corner x, y and z are crossed at once: two zero-length cells between.
    assert cell_indices(cells)[:4].tolist() == [[0, 0, 0], [1, 0, 0], [1, 1, 0], [1, 1, 1]]
    assert len(cells) == 7
    assert np.count_nonzero(cells.t_hi == cells.t_lo) == 4


def test_rotations_follow_t_ref() -> None:
    rotations = np.stack([rot_z(0.1), rot_z(0.2), rot_z(0.3)])
    path = TaskPath(PAPER_PATH, rotations)
    cells = octree(1.0).encode(path)
    expected = path.rotation_at(cells.t_ref)
    assert cells.rotations is not None and expected is not None
    assert np.array_equal(cells.rotations, expected)
    assert octree(1.0).encode(TaskPath(PAPER_PATH)).rotations is None


def test_reentering_path_is_refused() -> None:
    hairpin = TaskPath(
        np.array([[0.5, 0.5, 0.5], [3.5, 0.5, 0.5], [3.5, 0.8, 0.5], [0.5, 0.8, 0.5]])
    )
    with pytest.raises(ConfigError, match=r"re-enters a cell it has left") as err:
        octree(1.0).encode(hairpin)
    message = str(err.value)
    assert "centred at (2.5, 0.5, 0.5) m at t = 2.5 m and comes back at t = 3.8 m" in message
    assert "3 cells entered more than once" in message
    assert "smaller cell_size_m (now 1 m)" in message
    # The same hairpin is fine once the cells are smaller than its width.
    check_cells(octree(0.1).encode(hairpin), hairpin, 0.1)


def test_closed_loop_is_refused_unless_inside_one_cell() -> None:
    square = TaskPath(
        np.array(
            [[0.5, 0.5, 0.5], [2.5, 0.5, 0.5], [2.5, 2.5, 0.5], [0.5, 2.5, 0.5], [0.5, 0.5, 0.5]]
        )
    )
    with pytest.raises(ConfigError, match=r"is closed .* End the path short of its start"):
        octree(1.0).encode(square)
    small = TaskPath(np.array([[0.2, 0.2, 0.5], [0.8, 0.2, 0.5], [0.5, 0.8, 0.5], [0.2, 0.2, 0.5]]))
    assert len(octree(1.0).encode(small)) == 1


def test_path_too_large_for_the_resolution() -> None:
    path = TaskPath(np.array([[0.0, 0.0, 0.0], [2.0 * (MAX + 1), 0.0, 0.0]]))
    with pytest.raises(ConfigError, match=r"too large .* 4194305 cells along x .* at least 2 m"):
        octree(1.0).encode(path)
    with pytest.raises(ConfigError, match=r"too large .* spacing_m of at least 2 m"):
        PathSamplesEncoder({"spacing_m": 1.0}).encode(path)


def test_degenerate_path_is_refused() -> None:
    for points in (np.zeros((1, 3)), np.array([[0, 0, 0], [1, np.nan, 0]]), np.zeros((3, 2))):
        with pytest.raises(ValueError, match="at least two finite"):
            TaskPath(points)


def test_long_path_encodes() -> None:
    """A 2 km path at 5 cm: tens of thousands of cells, contiguous and in t order (its
    speed is measured by the benchmarks, not asserted here)."""
    s = np.linspace(0.0, 1.0, 4001)  # monotone in x, y and z: it never comes back
    pts = np.stack([1900.0 * s, 600.0 * s + 50.0 * s**2, 1.0 + 2.0 * s], axis=1)
    path = TaskPath(pts)
    assert path.length > 2000.0
    cells = octree(0.05).encode(path)
    assert len(cells) > 40_000
    assert np.all(cells.t_lo[1:] == cells.t_hi[:-1])
    assert cells.t_hi[-1] == pytest.approx(path.length)


def test_params_and_tags() -> None:
    assert OctreeEncoder().params.cell_size_m > 0
    with pytest.raises(pydantic.ValidationError):
        OctreeEncoder({"cell_size_m": 0.0})
    with pytest.raises(pydantic.ValidationError):
        OctreeEncoder({"cell_size": 1.0})
    with pytest.raises(pydantic.ValidationError):
        PathSamplesEncoder({"spacing_m": -1.0})
    assert octree(1.0).tags().unique_codes
    assert octree(1.0).tags().contiguous
    assert not PathSamplesEncoder().tags().unique_codes
    assert PathSamplesEncoder().tags().contiguous


@pytest.mark.parametrize(
    ("name", "cls"), [("octree", OctreeEncoder), ("path_samples", PathSamplesEncoder)]
)
def test_registered(name: str, cls: type[SpaceEncoder]) -> None:
    encoder = load_plugin("baseloc.space_encoders", name, {})
    assert type(encoder) is cls
    assert cls.name == name


# --------------------------------------------------------------------------- path_samples


@pytest.mark.parametrize(
    ("points", "spacing", "n"),
    [
        (PAPER_PATH, 1.0, 29),
        (PAPER_PATH, 0.3, 95),
        (np.array([[0.0, 0, 0], [0.3, 0, 0]]), 0.1, 4),
        (np.array([[0.0, 0, 0], [0.05, 0, 0]]), 1.0, 2),
    ],
)
def test_path_samples(points: FloatArray, spacing: float, n: int) -> None:
    path = TaskPath(points)
    cells = PathSamplesEncoder({"spacing_m": spacing}).encode(path)
    length = path.length
    assert len(cells) == n == math.ceil(length / spacing - 1e-9) + 1
    assert cells.t_ref[0] == 0.0 and cells.t_ref[-1] == length
    assert np.allclose(np.diff(cells.t_ref), length / (n - 1))
    assert np.all(np.diff(cells.t_ref) <= spacing + 1e-12)
    assert cells.t_lo[0] == 0.0 and cells.t_hi[-1] == cells.path_length == length
    assert np.array_equal(cells.t_hi[:-1], cells.t_lo[1:])
    assert np.all((cells.t_lo <= cells.t_ref) & (cells.t_ref <= cells.t_hi))
    assert np.array_equal(cells.points, path.point_at(cells.t_ref))
    assert np.array_equal(cells.centres, cells.points)
    assert np.array_equal(cells.sizes, np.full(n, spacing))
    assert np.allclose(cells.volumes, spacing**3)
    assert cells.adjacency.tolist() == [[i, i + 1] for i in range(n - 1)]
    grid = np.floor(morton.grid_coordinates(cells.points, spacing)).astype(np.int64)
    assert np.array_equal(morton.decode(cells.codes), grid - grid.min(axis=0))
    assert cells.rotations is None


def test_path_samples_rotations() -> None:
    rotations = np.stack([rot_z(0.1), rot_z(0.2), rot_z(0.3)])
    path = TaskPath(PAPER_PATH, rotations)
    cells = PathSamplesEncoder({"spacing_m": 0.5}).encode(path)
    expected = path.rotation_at(cells.t_ref)
    assert cells.rotations is not None and expected is not None
    assert np.array_equal(cells.rotations, expected)


@settings(max_examples=30)
@given(st.floats(0.01, 5.0))
def test_path_samples_any_spacing(spacing: float) -> None:
    path = TaskPath(PAPER_PATH)
    cells = PathSamplesEncoder({"spacing_m": spacing}).encode(path)
    assert np.all(np.diff(cells.t_ref) <= spacing * (1 + 1e-9))
    assert len(cells) == math.ceil(path.length / spacing - 1e-9) + 1
