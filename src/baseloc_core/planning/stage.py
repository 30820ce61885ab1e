"""One stage's base search: screen candidate bases, then run the stage optimizer.

A stage problem is "find the base pose that covers the most of the segment [a, s] while
covering its start" (paper eq. 13). The search space is the base x, y (and yaw when
asked) within the horizontal reach of the segment and inside the floor region.

Start points come from a deterministic screening: a fixed pattern of candidate bases on
both sides of the segment is evaluated once per stage, and every (start, end) pair ranks
them by its own cost to pick the optimizer's start points.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from baseloc_core.capability import CapabilityEvaluator, SegmentValue, unwrap_path
from baseloc_core.interfaces import StageOptimizer
from baseloc_core.motion import MotionChecker
from baseloc_core.types import BasePose, CapabilityMap, FloatArray, IntArray, TaskPath


@dataclass(frozen=True)
class SearchSettings:
    """How a stage is searched.

    Attributes
    ----------
    budget:
        Cost evaluations the optimizer may spend per stage problem (count).
    screening_points:
        Candidate bases per stage (count).
    optimize_yaw:
        Whether the base heading is a decision variable.
    yaw:
        Heading used when it is not, radians.
    penalty:
        lambda of eq. 13, m^3.
    reach_weight:
        Tie-break weight of the output state in the stage objective, m^3 per metre
        (see ``CapabilityEvaluator.segment_value``).
    seed:
        Seed for the optimizer.
    """

    budget: int
    screening_points: int
    optimize_yaw: bool
    yaw: float
    penalty: float
    reach_weight: float
    seed: int


@dataclass(frozen=True)
class StageJob:
    """A stage problem, ready to run anywhere (all fields are picklable).

    One state s of a stage, with all its predecessors: predecessor p offers the segment
    start ``start_cells[p]`` and the accumulated value ``offsets[p]`` (f of eq. 12). The
    problem maximises ``max_p (offsets[p] + J(b; start_cells[p], s))`` over bases b: as
    the maxima over b and over p commute, this is exactly the recursion of eqs. 11-12,
    with one search per state instead of one per (state, predecessor) pair.

    Attributes
    ----------
    start_cells:
        Absolute cell index of each predecessor's segment start a.
    offsets:
        Accumulated value of each predecessor (0 for the first stage).
    end_cell:
        Absolute cell index of the segment end s.
    range_start, range_stop:
        Cells evaluated at each candidate base.
    bounds:
        ``(d, 2)`` bounds of the decision (x, y[, yaw]).
    x0:
        Start points, best first.
    seed:
        Optimizer seed.
    start_t:
        Arc length (m) where each predecessor really ends (its verified output state);
        the motion check requires the stage's verified motion to start there or before.
        Empty: the start of the cell ``start_cells[p]``.
    """

    start_cells: tuple[int, ...]
    offsets: tuple[float, ...]
    end_cell: int
    range_start: int
    range_stop: int
    bounds: FloatArray
    x0: tuple[FloatArray, ...]
    seed: int
    start_t: tuple[float, ...] = ()


@dataclass(frozen=True)
class StageOutcome:
    """What a stage problem found, self-contained (the map it came from is not kept).

    Attributes
    ----------
    base:
        The decision d*.
    predecessor:
        Index (into the job's predecessors) of the one chosen.
    value:
        Its cost terms for that predecessor's segment.
    n_evals:
        Cost evaluations spent.
    status:
        How the optimizer stopped.
    nodes:
        ``(c,)`` IK solution index per cell of the chosen chain (empty if none).
    joint_path:
        ``(c, dof)`` joint vectors along the chain, radians, unwrapped.
    cell_status:
        ``(range_stop - range_start,)`` ``NodeStatus`` of every evaluated cell at ``base``.
    """

    base: BasePose
    predecessor: int
    value: SegmentValue
    n_evals: int
    status: str
    nodes: IntArray
    joint_path: FloatArray
    cell_status: NDArray[np.int8]


class StageSolver:
    """Builds and solves stage problems on one task.

    Parameters
    ----------
    evaluator:
        The capability evaluator of the scenario.
    optimizer:
        The stage optimizer.
    path:
        The task path (world frame).
    settings:
        Search settings.
    floor_bounds:
        ``(x_min, x_max, y_min, y_max)`` of the floor region, or ``None``.
    """

    def __init__(
        self,
        evaluator: CapabilityEvaluator,
        optimizer: StageOptimizer,
        path: TaskPath,
        settings: SearchSettings,
        floor_bounds: tuple[float, float, float, float] | None,
    ) -> None:
        self.evaluator = evaluator
        self.optimizer = optimizer
        self.path = path
        self.cells = evaluator.cells
        self.settings = settings
        self.floor_bounds = floor_bounds
        self.reach_h = self._horizontal_reach()
        self._weights = (settings.penalty, settings.reach_weight)
        self.motion: MotionChecker | None = None
        """When set, every stage problem's answer is cut to what its motion check verifies."""

    # ------------------------------------------------------------------ geometry
    def _horizontal_reach(self) -> float:
        """Horizontal reach of the arm at the height of the task, metres."""
        reach = self.evaluator.reach
        arm_z = float(self.evaluator.mount[2, 3])
        dz = float(np.min(np.abs(self.cells.points[:, 2] - arm_z)))
        return math.sqrt(max(reach * reach - dz * dz, 0.0)) or reach

    def base_of(self, x: FloatArray) -> BasePose:
        """The base pose of a decision vector."""
        yaw = float(x[2]) if self.settings.optimize_yaw else self.settings.yaw
        return BasePose(float(x[0]), float(x[1]), yaw)

    def decision_of(self, base: BasePose) -> FloatArray:
        if self.settings.optimize_yaw:
            return np.array([base.x, base.y, base.yaw])
        return np.array([base.x, base.y])

    def start_cell(self, t: float) -> int:
        """The cell a segment that must start at arc length ``t`` begins with.

        Without the motion check, the cell holding ``t`` (cells meet at their edges). With
        it, the last cell whose representative point lies at or before ``t``: the stage
        then has to reach a checked point no later than where its predecessor's verified
        motion ends, so the two motions overlap instead of missing each other by the
        fraction of a cell that lies between ``t`` and the next cell point.
        """
        if self.motion is None:
            return self.cells.cell_at(t)
        tol = 1e-9 * max(self.cells.path_length, 1.0)
        return max(0, int(np.searchsorted(self.cells.t_ref, t + tol, side="right")) - 1)

    def eval_range(self, a: int, s: int) -> tuple[int, int]:
        """Cells to evaluate for segment ``a..s``: from a to beyond s by the arm's span."""
        t_far = float(self.cells.t_hi[s]) + 2.0 * self.evaluator.reach
        stop = int(np.searchsorted(self.cells.t_lo, t_far, side="right"))
        return a, max(min(stop, len(self.cells)), s + 1)

    def bounds(self, a: int, s: int) -> FloatArray:
        """Decision bounds: the segment's bounding box grown by the horizontal reach."""
        pts = self.cells.points[a : s + 1]
        lo = pts[:, :2].min(axis=0) - self.reach_h
        hi = pts[:, :2].max(axis=0) + self.reach_h
        box = self._floor_box()
        if box is not None:
            x0, x1, y0, y1 = box
            lo = np.maximum(lo, [x0, y0])
            hi = np.minimum(hi, [x1, y1])
            hi = np.maximum(hi, lo)
        rows = [[lo[0], hi[0]], [lo[1], hi[1]]]
        if self.settings.optimize_yaw:
            rows.append([-math.pi, math.pi])
        return np.array(rows, dtype=float)

    def _floor_box(self) -> tuple[float, float, float, float] | None:
        """The floor region's bounding box shrunk by the base footprint's half-extents (at
        the fixed heading; by half its smaller side when the heading is searched): no base
        whose footprint stands in the region has its centre outside it."""
        if self.floor_bounds is None:
            return None
        x0, x1, y0, y1 = self.floor_bounds
        fp = self.evaluator.footprint
        if fp is None:
            mx = my = 0.0
        elif self.settings.optimize_yaw:
            mx = my = 0.5 * min(fp.length_m, fp.width_m)
        else:
            c, s = abs(math.cos(self.settings.yaw)), abs(math.sin(self.settings.yaw))
            mx = 0.5 * (c * fp.length_m + s * fp.width_m)
            my = 0.5 * (s * fp.length_m + c * fp.width_m)
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        return (min(x0 + mx, cx), max(x1 - mx, cx), min(y0 + my, cy), max(y1 - my, cy))

    # ------------------------------------------------------------------ screening
    def candidates(self, a: int, s: int) -> list[BasePose]:
        """A fixed pattern of candidate bases for segments starting near ``a`` and ending
        near ``s``: at several points along the stretch, at several distances on both
        sides of the path (in the floor plane), and, with yaw, at four headings."""
        n = max(self.settings.screening_points, 1)
        t0, t1 = float(self.cells.t_ref[a]), float(self.cells.t_ref[s])
        n_along = max(1, round(math.sqrt(n / 4)))
        n_across = max(1, n // (2 * n_along))
        ts = np.linspace(t0, t1, n_along + 2)[1:-1] if n_along > 1 else np.array([(t0 + t1) / 2])
        fractions = np.linspace(0.25, 0.85, n_across)
        eps = 1e-3 * max(t1 - t0, 1e-3)
        out: list[BasePose] = []
        box = self._floor_box()
        yaws = (
            [self.settings.yaw]
            if not self.settings.optimize_yaw
            else [-math.pi / 2, 0.0, math.pi / 2, math.pi]
        )
        for t in ts:
            p = self.path.point_at(np.array([t - eps, t, t + eps]))
            tangent = p[2, :2] - p[0, :2]
            norm = float(np.linalg.norm(tangent))
            tangent = tangent / norm if norm > 0 else np.array([1.0, 0.0])
            normal = np.array([-tangent[1], tangent[0]])
            for f in fractions:
                for side in (1.0, -1.0):
                    xy = p[1, :2] + side * f * self.reach_h * normal
                    if box is not None:  # a candidate off the floor is pulled onto it
                        xy = np.clip(xy, [box[0], box[2]], [box[1], box[3]])
                    out.extend(BasePose(float(xy[0]), float(xy[1]), y) for y in yaws)
        return out

    def screen(self, a: int, s: int) -> list[tuple[BasePose, CapabilityMap]]:
        """Evaluate the candidate bases of a stage over the cells ``a..`` beyond ``s``."""
        start, stop = self.eval_range(a, s)
        self.evaluator.forget()
        return [(b, self.evaluator.evaluate(b, start, stop)) for b in self.candidates(a, s)]

    def job(
        self,
        starts: list[tuple[int, float]],
        s: int,
        screened: list[tuple[BasePose, CapabilityMap]],
        n_starts: int,
        start_t: list[float] | None = None,
    ) -> StageJob:
        """The stage problem of state ``s`` with predecessors ``starts`` ((a, f) pairs), with
        start points ranked from ``screened``, evaluated over the screening's cells (every
        state of a stage shares them, so the same base is evaluated once per stage)."""
        a_min = min(a for a, _ in starts)
        # the screening's cell range: its maps answer the first evaluations from the cache
        start, stop = (
            (screened[0][1].cells_start, screened[0][1].cells_stop)
            if screened
            else (self.eval_range(a_min, s))
        )
        bounds = self.bounds(a_min, s)
        job = StageJob(
            tuple(a for a, _ in starts),
            tuple(f for _, f in starts),
            s,
            start,
            stop,
            bounds,
            (),
            self.settings.seed,
            tuple(start_t) if start_t is not None else (),
        )
        scored = []
        for order, (base, cmap) in enumerate(screened):
            if cmap.cells_start > a_min or cmap.cells_stop <= s:
                continue
            _, value, _ = self._best(job, cmap)
            scored.append((-value, order, base))
        scored.sort(key=lambda item: item[:2])
        x0 = [np.clip(self.decision_of(b), bounds[:, 0], bounds[:, 1]) for *_, b in scored]
        if not x0:
            x0 = [bounds.mean(axis=1)]
        return replace(job, x0=tuple(x0[: max(n_starts, 1)]))

    def _best(self, job: StageJob, cmap: CapabilityMap) -> tuple[int, float, SegmentValue]:
        """The best predecessor at one base: its index, ``f_p + J`` and its cost terms."""
        best: tuple[int, float, SegmentValue] | None = None
        for p, (a, offset) in enumerate(zip(job.start_cells, job.offsets, strict=True)):
            v = self.evaluator.segment_value(cmap, a, job.end_cell, *self._weights)
            total = offset + v.objective
            if best is None or total > best[1]:
                best = (p, total, v)
        assert best is not None
        return best

    def objective(self, job: StageJob) -> Callable[[FloatArray], float]:
        def f(x: FloatArray) -> float:
            cmap = self.evaluator.evaluate(self.base_of(x), job.range_start, job.range_stop)
            return self._best(job, cmap)[1]

        return f

    def solve(self, job: StageJob) -> StageOutcome:
        """Run the stage optimizer on a stage problem (a pure function of ``job``)."""
        self.evaluator.forget()
        res = self.optimizer.maximize(
            self.objective(job), job.bounds, list(job.x0), self.settings.budget, job.seed
        )
        base = self.base_of(res.x)
        cmap = self.evaluator.evaluate(base, job.range_start, job.range_stop)
        p, _, value = self._best(job, cmap)
        nodes = np.zeros(0, dtype=np.int64)
        q = np.zeros((0, self.evaluator.dof))
        if value.first_cell >= 0:
            nodes, q = self.chain(cmap, value.first_cell, value.node, value.last_cell)
            if self.motion is not None:
                value, nodes, q = self._motion_checked(job, p, base, value, nodes, q)
        return StageOutcome(
            base, p, value, res.n_evals, res.status.value, nodes, q, cmap.cell_status.copy()
        )

    def chain(
        self, cmap: CapabilityMap, first: int, node: int, last: int
    ) -> tuple[IntArray, FloatArray]:
        """The branch of ``cmap`` from node ``node`` of cell ``first`` to cell ``last``
        (absolute cell indices): its IK solution index per cell and its unwrapped joint
        path ``(c, dof)``, radians."""
        off = cmap.cells_start
        nodes = cmap.follow(first - off, node, last - off)
        q = unwrap_path(cmap.q[np.arange(first, last + 1) - off, nodes], self.evaluator.wraps)
        return nodes, q

    def _motion_checked(
        self,
        job: StageJob,
        p: int,
        base: BasePose,
        value: SegmentValue,
        nodes: IntArray,
        q: FloatArray,
    ) -> tuple[SegmentValue, IntArray, FloatArray]:
        """The chosen chain cut to what the motion check verifies between its cell points,
        so that the next stage starts where this one really ends (``output_state`` becomes
        the verified end) and the stage's return counts only the cells kept."""
        assert self.motion is not None
        cells = self.cells
        span = np.arange(value.first_cell, value.last_cell + 1)
        m = self.motion.track_chain(base, value.first_cell, value.last_cell, nodes, q)
        if (
            m.t_start <= cells.t_lo[value.first_cell] + 1e-12
            and m.t_end >= cells.t_hi[value.last_cell] - 1e-12
        ):
            return value, nodes, q
        t_ref = cells.t_ref[span]
        keep = (t_ref >= m.t_start - 1e-12) & (t_ref <= m.t_end + 1e-12)
        if not keep.any():
            empty = replace(value, first_cell=-1, last_cell=-1, stage_return=0.0)
            return empty, nodes[:0], q[:0]
        a = job.start_cells[p]
        lost = span[~keep]
        in_segment = lost[(lost >= a) & (lost <= job.end_cell)]
        lost_volume = float(cells.volumes[in_segment].sum())
        resume = job.start_t[p] if job.start_t else float(cells.t_lo[a])
        start_included = (
            value.start_included and bool(keep[span == a].all()) and m.t_start <= resume + 1e-9
        )
        penalty, reach_weight = self._weights
        objective = (
            value.objective
            - lost_volume
            - (penalty if value.start_included and not start_included else 0.0)
            - reach_weight * max(value.output_state - m.t_end, 0.0)
        )
        kept = span[keep]
        checked = SegmentValue(
            objective=objective,
            stage_return=value.stage_return - lost_volume,
            output_state=min(value.output_state, m.t_end),
            start_included=start_included,
            first_cell=int(kept[0]),
            last_cell=int(kept[-1]),
            node=int(nodes[keep][0]),
        )
        return checked, nodes[keep], q[keep]
