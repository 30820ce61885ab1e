"""Read point clouds: PLY (ASCII and binary), XYZ text, NPY.

Only the point positions are read (the ``x``, ``y``, ``z`` properties of a PLY ``vertex``
element, the first three columns of an XYZ file, the first three columns of an NPY
array); rows with a non-finite coordinate (NaN holes of organised clouds) are dropped.
Coordinates are returned as they are stored, in the cloud's own frame, in metres.

The PLY format is the one of Greg Turk's "The PLY polygon file format" (1994) as used by
the Stanford 3D scanning repository and by PCL/Open3D: a text header ``ply`` /
``format ascii|binary_little_endian|binary_big_endian 1.0`` / ``element`` and
``property`` lines / ``end_header``, then the element data in header order.
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO

import numpy as np

from baseloc_core.types import FloatArray

SUFFIXES = (".ply", ".xyz", ".txt", ".npy")
"""File name endings understood by ``read_points`` (case-insensitive)."""

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


class PointCloudError(ValueError):
    """A point file cannot be read; the message says what is wrong with it."""


def read_points(path: Path) -> FloatArray:
    """Points of a PLY, XYZ (or .txt) or NPY file.

    Parameters
    ----------
    path:
        The file; its ending selects the format (see ``SUFFIXES``).

    Returns
    -------
    numpy.ndarray
        ``(n, 3)`` float64 points in the file's frame, metres (or whatever unit the file
        uses), ``n >= 1``, all finite.

    Raises
    ------
    FileNotFoundError
        When ``path`` is not a file.
    PointCloudError
        When the file is not a readable cloud of that format, or holds no finite point.
    """
    if not path.is_file():
        raise FileNotFoundError(f"'{path}' does not exist or is not a file")
    suffix = path.suffix.lower()
    if suffix == ".ply":
        points = _read_ply(path)
    elif suffix in (".xyz", ".txt"):
        points = _read_xyz(path)
    elif suffix == ".npy":
        points = _read_npy(path)
    else:
        raise PointCloudError(
            f"'{path}' has the ending '{path.suffix}'; point clouds are read from "
            f"{', '.join(SUFFIXES)} files"
        )
    points = points[np.all(np.isfinite(points), axis=1)]
    if points.shape[0] == 0:
        raise PointCloudError(f"'{path}' holds no point with finite coordinates")
    return np.ascontiguousarray(points, dtype=np.float64)


def _read_npy(path: Path) -> FloatArray:
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as err:
        raise PointCloudError(f"'{path}' is not a plain NPY array: {err}") from err
    if data.ndim != 2 or data.shape[1] < 3 or not np.issubdtype(data.dtype, np.number):
        raise PointCloudError(
            f"'{path}' holds an array of shape {data.shape} and type {data.dtype}; expected "
            f"numbers of shape (n, 3) (x, y, z per row)"
        )
    return np.asarray(data[:, :3], dtype=np.float64)


def _read_xyz(path: Path) -> FloatArray:
    rows = []
    with path.open(encoding="utf-8", errors="replace") as fh:
        for number, line in enumerate(fh, start=1):
            text = line.split("#", 1)[0].replace(",", " ").split()
            if not text:
                continue
            try:
                rows.append([float(v) for v in text[:3]])
            except ValueError as err:
                raise PointCloudError(
                    f"'{path}', line {number}: {err}; expected x y z numbers per line"
                ) from err
            if len(text) < 3:
                raise PointCloudError(
                    f"'{path}', line {number} has {len(text)} value(s); expected x y z"
                )
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def _read_ply(path: Path) -> FloatArray:
    with path.open("rb") as fh:
        fmt, elements = _ply_header(fh, path)
        points: FloatArray | None = None
        for name, count, props in elements:
            is_vertex = name == "vertex"
            if is_vertex:
                missing = {"x", "y", "z"} - {p[0] for p in props}
                if missing:
                    raise PointCloudError(
                        f"'{path}': the vertex element has no {', '.join(sorted(missing))} property"
                    )
            if fmt == "ascii":
                table = _ply_ascii_element(fh, path, name, count, props, keep=is_vertex)
            else:
                table = _ply_binary_element(fh, path, name, count, props, fmt, keep=is_vertex)
            if is_vertex:
                assert table is not None
                columns = [p[0] for p in props]
                points = table[:, [columns.index(c) for c in ("x", "y", "z")]]
                break
    if points is None:
        raise PointCloudError(f"'{path}' has no vertex element")
    return points


_PlyProperty = tuple[str, str, str | None]  # (name, value type, list count type or None)
_PlyElement = tuple[str, int, list[_PlyProperty]]


def _ply_header(fh: BinaryIO, path: Path) -> tuple[str, list[_PlyElement]]:
    if fh.readline().strip() != b"ply":
        raise PointCloudError(f"'{path}' does not start with 'ply'; it is not a PLY file")
    fmt: str | None = None
    elements: list[_PlyElement] = []
    while True:
        raw = fh.readline()
        if not raw:
            raise PointCloudError(f"'{path}': the PLY header has no 'end_header' line")
        words = raw.decode("ascii", errors="replace").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "end_header":
            break
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            if words[1] == "list" and len(words) == 5:
                count_type = _ply_type(words[2], path)
                elements[-1][2].append((words[4], _ply_type(words[3], path), count_type))
            elif len(words) == 3:
                elements[-1][2].append((words[2], _ply_type(words[1], path), None))
            else:
                raise PointCloudError(f"'{path}': malformed PLY header line {raw!r}")
        else:
            raise PointCloudError(f"'{path}': malformed PLY header line {raw!r}")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise PointCloudError(
            f"'{path}': PLY format {fmt!r}; expected ascii, binary_little_endian or "
            f"binary_big_endian"
        )
    return fmt, elements


def _ply_type(name: str, path: Path) -> str:
    if name not in _PLY_TYPES:
        raise PointCloudError(f"'{path}': unknown PLY property type '{name}'")
    return name


def _ply_ascii_element(
    fh: BinaryIO, path: Path, name: str, count: int, props: list[_PlyProperty], keep: bool
) -> FloatArray | None:
    has_list = any(p[2] is not None for p in props)
    if keep and has_list:
        raise PointCloudError(f"'{path}': the vertex element has a list property")
    rows = []
    for i in range(count):
        words = fh.readline().split()
        if not words:
            raise PointCloudError(f"'{path}': element '{name}' ends after {i} of {count} rows")
        if has_list:
            continue  # one row per line: an element with lists before the vertices is skipped
        if len(words) < len(props):
            raise PointCloudError(f"'{path}': row {i} of element '{name}' is too short")
        if keep:
            rows.append([float(w) for w in words[: len(props)]])
    return np.array(rows, dtype=np.float64).reshape(count, len(props)) if keep else None


def _ply_binary_element(
    fh: BinaryIO,
    path: Path,
    name: str,
    count: int,
    props: list[_PlyProperty],
    fmt: str,
    keep: bool,
) -> FloatArray | None:
    order = "<" if fmt == "binary_little_endian" else ">"
    if any(p[2] is not None for p in props):
        if keep:
            raise PointCloudError(f"'{path}': the vertex element has a list property")
        for _ in range(count):  # an element with lists before the vertices: skip row by row
            for _name, value_type, count_type in props:
                size = np.dtype(_PLY_TYPES[value_type]).itemsize
                if count_type is None:
                    fh.read(size)
                else:
                    count_dtype = np.dtype(order + _PLY_TYPES[count_type])
                    n = np.frombuffer(fh.read(count_dtype.itemsize), dtype=count_dtype)
                    fh.read(size * int(n[0]))
        return None
    dtype = np.dtype([(p[0], order + _PLY_TYPES[p[1]]) for p in props])
    buffer = fh.read(dtype.itemsize * count)
    if len(buffer) != dtype.itemsize * count:
        raise PointCloudError(
            f"'{path}': element '{name}' needs {dtype.itemsize * count} bytes, the file has "
            f"{len(buffer)}"
        )
    if not keep:
        return None
    table = np.frombuffer(buffer, dtype=dtype, count=count)
    return np.column_stack([table[p[0]].astype(np.float64) for p in props]).reshape(
        count, len(props)
    )
