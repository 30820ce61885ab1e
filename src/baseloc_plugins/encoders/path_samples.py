"""The task path as evenly spaced arc-length samples: a baseline without an octree.

Each sample stands for a cube of edge ``spacing_m`` centred on it. Its arc-length range
runs from the midpoint with the previous sample to the midpoint with the next one (0 and
L at the ends), so ranges meet; neighbours are consecutive samples. Two samples may fall
in one grid cell, so codes are not unique.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from baseloc_core.errors import ConfigError
from baseloc_core.interfaces import EncoderTags, SpaceEncoder
from baseloc_core.types import TaskCells, TaskPath
from baseloc_plugins.encoders import morton


class PathSamplesEncoder(SpaceEncoder):
    """Samples at t = 0, L/(n-1), ..., L with n = ceil(L / spacing_m) + 1."""

    name: ClassVar[str] = "path_samples"

    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid", frozen=True)

        spacing_m: float = Field(
            0.25,
            gt=0.0,
            description="Largest arc-length spacing of the samples, metres; also the edge of "
            "the cube each sample stands for. Samples are spread evenly from 0 to L, so the "
            "actual spacing is L / ceil(L / spacing_m). Default 0.25 m.",
        )

    params: Params

    def tags(self) -> EncoderTags:
        return EncoderTags(unique_codes=False, contiguous=True)

    def encode(self, path: TaskPath) -> TaskCells:
        s = self.params.spacing_m
        pts = np.asarray(path.points, dtype=float)
        # The samples lie within the vertices' bounding box: check its extent first.
        corners = np.floor(morton.grid_coordinates(pts, s))
        span = float((corners.max(axis=0) - corners.min(axis=0)).max()) + 1
        if span > morton.MAX_INDEX + 1:
            raise ConfigError(
                f"The task path is too large for the sample spacing: it spans {span:.0f} "
                f"cells of spacing_m = {s} m along one axis, more than the "
                f"{morton.MAX_INDEX + 1} a Morton code holds (21 bits per axis). Use a "
                f"spacing_m of at least {s * span / (morton.MAX_INDEX + 1):.3g} m, or split "
                "the task path."
            )
        length = path.length
        # A ratio a rounding error above an integer must not add a sample.
        n = math.ceil(length / s - 1e-9) + 1
        t = np.linspace(0.0, length, n)
        mid = 0.5 * (t[:-1] + t[1:])
        t_lo = np.concatenate([[0.0], mid])
        t_hi = np.concatenate([mid, [length]])
        points = path.point_at(t)
        cells = np.floor(morton.grid_coordinates(points, s)).astype(np.int64)
        pairs = np.arange(n - 1, dtype=np.int64)
        return TaskCells(
            codes=morton.encode(cells - cells.min(axis=0)),
            centres=points,
            sizes=np.full(n, s),
            volumes=np.full(n, s**3),
            t_lo=t_lo,
            t_hi=t_hi,
            points=points,
            t_ref=t,
            adjacency=np.stack([pairs, pairs + 1], axis=1),
            path_length=length,
            rotations=path.rotation_at(t),
        )
