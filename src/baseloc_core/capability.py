"""Task capability at a base pose (paper section 2.2, eqs. 1-2) and the stage cost (eq. 13).

For a base pose b, every task cell gets all its IK solutions; the collision-free ones are
the nodes of a graph; nodes of consecutive cells are joined when the arm can pass from one
to the other without a jump (t-connectivity, Wenger & Chedmail 1991):

* every joint moves by at most ``continuity_gain_rad_per_m`` x cell size (continuous
  joints, whose range spans a full turn, are compared modulo 2 pi);
* the Jacobian determinant keeps its sign, where the model reports it (a change of sign
  means a singularity lies between the two configurations). The sign is never used as a
  posture label: the paper's arm is cuspidal;
* matching is one-to-one: the closest admissible pairs are joined first (greedy).

Chains of joined nodes are the t-connected portions CFtraj(b); the covered stretch of a
chain runs from its first cell to its last. F(b) (eq. 2) is the largest chain volume.

``CapabilityEvaluator`` is the fast, vectorised implementation;
``ReferenceCapabilityEvaluator`` computes the same thing with plain loops, one target and
one configuration at a time, and tests prove they agree.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from baseloc_core.environment import FloorRegion, Footprint
from baseloc_core.interfaces import CollisionBackend, KinematicModel
from baseloc_core.types import (
    BasePose,
    CapabilityMap,
    FloatArray,
    IKTargets,
    IntArray,
    NodeStatus,
    TaskCells,
    continuous_joints,
    invert_transform,
)

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ContinuityRule:
    """When two IK solutions of neighbouring cells are joined.

    Attributes
    ----------
    gain_rad_per_m:
        Largest joint change allowed per metre of cell size, rad/m.
    use_singularity_sign:
        Refuse joins across a sign change of det J (when the model reports it).
    """

    gain_rad_per_m: float = 4.0
    use_singularity_sign: bool = True


@dataclass(frozen=True)
class SegmentValue:
    """The stage cost of one segment at one base (paper eqs. 6, 7, 13).

    Attributes
    ----------
    objective:
        r - lambda * [start missed]: what the stage optimizer maximises.
    stage_return:
        r: volume (m^3) of the covered cells of the segment [a, s] in the chosen chain.
    output_state:
        s~: arc length (m) where the chosen chain ends (may lie beyond s).
    start_included:
        Whether the chain covers the segment start (eq. 13's mandatory inclusion).
    first_cell, last_cell, node:
        Absolute index of the chain's first and last cell and its node at the first cell;
        ``first_cell = -1`` when nothing is covered.
    """

    objective: float
    stage_return: float
    output_state: float
    start_included: bool
    first_cell: int
    last_cell: int
    node: int


def wraps_full_turn(lower: FloatArray, upper: FloatArray) -> np.ndarray:
    """Per joint: True when its range spans a full turn, i.e. the joint is continuous
    (``baseloc_core.types.continuous_joints``): compared modulo 2 pi and unwrapped along
    joint paths, which may then leave ``[lower, upper]``."""
    return continuous_joints(lower, upper)


def modulo_turn(robot: KinematicModel) -> np.ndarray:
    """Per joint: True when the planner compares its angles modulo 2 pi and unwraps them
    along a stage. That is every continuous joint (``robot.continuous_joints``), and every
    joint with stops whose range exceeds a full turn (a UR joint's +-2 pi: a stage unwrapped
    this way still fits its limits after a shift by whole turns, which the motion check
    makes). A joint with stops and a range of one turn (the +-pi of a joint-limited arm)
    is compared as it is: going from +3.1 to -3.1 rad means turning almost all the way
    round, not 0.08 rad."""
    lower, upper = (np.asarray(v, dtype=float) for v in robot.joint_limits)
    continuous = np.asarray(robot.continuous_joints, dtype=bool)
    wide = (upper - lower) > TWO_PI + 1e-6
    return np.asarray(continuous | wide)


def joint_step(qa: FloatArray, qb: FloatArray, wraps: np.ndarray) -> FloatArray:
    """Largest absolute joint difference between ``qa`` and ``qb`` (broadcast over leading
    axes, joints last), radians; joints flagged in ``wraps`` are compared modulo 2 pi."""
    d = qb - qa
    if wraps.all():  # d - 2 pi round(d / 2 pi) lies in [-pi, pi]; rint is cheaper than mod
        d -= np.rint(d * (1.0 / TWO_PI)) * TWO_PI
    elif wraps.any():
        d[..., wraps] -= np.rint(d[..., wraps] * (1.0 / TWO_PI)) * TWO_PI
    np.abs(d, out=d)
    out = d[..., 0].copy()
    for j in range(1, d.shape[-1]):
        np.maximum(out, d[..., j], out=out)
    return out


def unwrap_path(q: FloatArray, wraps: np.ndarray) -> FloatArray:
    """Make a ``(c, dof)`` joint path continuous on the joints that wrap."""
    out = q.copy()
    for i in range(1, len(out)):
        d = out[i] - out[i - 1]
        d = np.where(wraps, (d + math.pi) % TWO_PI - math.pi, d)
        out[i] = out[i - 1] + d
    return out


class _EvaluatorBase:
    """What both evaluators share: the targets in the world frame and the base checks."""

    def __init__(
        self,
        robot: KinematicModel,
        collision: CollisionBackend,
        cells: TaskCells,
        rule: ContinuityRule,
        floor_region: FloorRegion | None = None,
        *,
        footprint: Footprint | None = None,
    ) -> None:
        self.robot = robot
        self.collision = collision
        self.cells = cells
        self.rule = rule
        self.floor_region = floor_region
        self.footprint = footprint
        self.wraps = modulo_turn(robot)
        self.mount = robot.mount
        self.reach = float(robot.reach_m)
        self.k = int(robot.max_solutions)
        self.dof = int(robot.dof)
        self.pose_task = robot.task_mode == "pose"
        if self.pose_task and cells.rotations is None:
            from baseloc_core.errors import ConfigError

            raise ConfigError(
                f"task: the robot '{robot.name}' is in pose mode, so the task needs a tool "
                f"orientation: set task.tool_rpy or give roll, pitch, yaw columns in task.file."
            )
        self.use_sign = rule.use_singularity_sign and robot.tags().singularity_sign
        # consecutive cells may be joined only when they share a face
        n = len(cells)
        self.consecutive_adjacent = np.zeros(max(n - 1, 0), dtype=bool)
        adj = cells.adjacency
        if len(adj):
            consecutive = adj[:, 1] == adj[:, 0] + 1
            self.consecutive_adjacent[adj[consecutive, 0]] = True
        self.step_bound = rule.gain_rad_per_m * np.maximum(cells.sizes[:-1], cells.sizes[1:])
        self.n_evaluations = 0

    def base_feasible(self, base: BasePose) -> bool:
        """The base stands inside the floor region and its body is clear of obstacles.

        With a ``footprint``, its whole rectangle (turned by the base yaw) must lie inside
        the floor region; without one, the base is taken as a point at its centre.
        """
        if self.floor_region is not None:
            if self.footprint is None:
                inside = self.floor_region.contains(base.x, base.y)
            else:
                inside = self.floor_region.encloses(self.footprint.corners(*base.as_tuple()))
            if not inside:
                return False
        return bool(self.collision.footprint_free(base))

    def targets_in_arm_frame(
        self, base: BasePose, start: int, stop: int
    ) -> tuple[FloatArray, FloatArray | None]:
        """Cell points (and rotations) of cells ``start:stop`` in the arm base frame A."""
        world_T_arm = base.transform() @ self.mount
        arm_T_world = invert_transform(world_T_arm)
        pts = self.cells.points[start:stop] @ arm_T_world[:3, :3].T + arm_T_world[:3, 3]
        rots = None
        if self.pose_task:
            assert self.cells.rotations is not None
            rots = np.einsum("ij,njk->nik", arm_T_world[:3, :3], self.cells.rotations[start:stop])
        return pts, rots

    def _infeasible_map(self, base: BasePose, start: int, stop: int) -> CapabilityMap:
        c = stop - start
        return CapabilityMap(
            base=base,
            cells_start=start,
            cells_stop=stop,
            q=np.full((c, self.k, self.dof), np.nan),
            free=np.zeros((c, self.k), dtype=bool),
            cell_status=np.full(c, NodeStatus.BASE_INFEASIBLE, dtype=np.int8),
            next_node=np.full((max(c - 1, 0), self.k), -1, dtype=np.int64),
            run_end=np.full((c, self.k), -1, dtype=np.int64),
            cum_volume=np.concatenate([[0.0], np.cumsum(self.cells.volumes[start:stop])]),
        )

    def evaluate(self, base: BasePose, start: int = 0, stop: int | None = None) -> CapabilityMap:
        raise NotImplementedError

    def segment_value(
        self, cmap: CapabilityMap, a: int, s: int, penalty: float, reach_weight: float = 0.0
    ) -> SegmentValue:
        """Stage cost of the segment of cells ``a..s`` (absolute, inclusive) from ``cmap``.

        The chosen chain is the one through the segment start with the largest return, or,
        when no chain covers the start, the chain of the segment with the largest return,
        penalised by ``penalty`` (eq. 13). Returns count only the cells up to ``s``; the
        output state is where the chain really ends (eq. 7). Ties between equal returns
        are broken by the output state: the objective adds ``reach_weight`` (m^3 per
        metre) times the arc length the chain reaches beyond the segment start; with a
        weight below one cell volume per path length this never outweighs a cell.
        """
        off = cmap.cells_start
        ra, rs = a - off, s - off
        t_hi = self.cells.t_hi
        t_a = float(self.cells.t_lo[a])
        if 0 <= ra < cmap.n_cells:
            free_a = np.nonzero(cmap.free[ra])[0]
            if free_a.size:
                ends = cmap.run_end[ra, free_a]
                vols = cmap.cum_volume[np.minimum(ends, rs) + 1] - cmap.cum_volume[ra]
                j = int(np.argmax(vols + reach_weight * t_hi[off + ends]))
                r, reached = float(vols[j]), float(t_hi[off + ends[j]])
                return SegmentValue(
                    objective=r + reach_weight * (reached - t_a),
                    stage_return=r,
                    output_state=reached,
                    start_included=True,
                    first_cell=a,
                    last_cell=off + int(ends[j]),
                    node=int(free_a[j]),
                )
        # no chain through the start: best chain starting inside the segment
        lo, hi = max(ra, 0), min(rs, cmap.n_cells - 1)
        if lo <= hi:
            starts = cmap.free[lo : hi + 1].copy()
            # chain starts: free nodes without a predecessor inside [lo, hi]
            if hi > lo:
                nxt = cmap.next_node[lo:hi]
                rows, cols = np.nonzero(nxt >= 0)
                starts[rows + 1, nxt[rows, cols]] = False
            rows, cols = np.nonzero(starts)
            if rows.size:
                ends = cmap.run_end[lo + rows, cols]
                vols = cmap.cum_volume[np.minimum(ends, rs) + 1] - cmap.cum_volume[lo + rows]
                j = int(np.argmax(vols + reach_weight * t_hi[off + ends]))
                r, reached = float(vols[j]), float(t_hi[off + ends[j]])
                return SegmentValue(
                    objective=r + reach_weight * (reached - t_a) - penalty,
                    stage_return=r,
                    output_state=reached,
                    start_included=False,
                    first_cell=off + lo + int(rows[j]),
                    last_cell=off + int(ends[j]),
                    node=int(cols[j]),
                )
        return SegmentValue(-penalty, 0.0, t_a, False, -1, -1, -1)


class CapabilityEvaluator(_EvaluatorBase):
    """Vectorised evaluation of eq. (1) over cells and IK branches.

    Work per call: cull cells beyond the arm's reach, one batched ``solve_ik``, one batched
    ``in_collision`` over every valid solution, a ``(c-1, k, k)`` joint-step tensor with a
    vectorised greedy matching, and pointer doubling for chain ends. Recent results are
    kept in a small cache keyed by base pose and cell range.
    """

    def __init__(
        self,
        robot: KinematicModel,
        collision: CollisionBackend,
        cells: TaskCells,
        rule: ContinuityRule,
        floor_region: FloorRegion | None = None,
        cache_size: int = 256,
        *,
        footprint: Footprint | None = None,
    ) -> None:
        super().__init__(robot, collision, cells, rule, floor_region, footprint=footprint)
        self._cache: OrderedDict[tuple[float, float, float, int, int], CapabilityMap] = (
            OrderedDict()
        )
        self._cache_size = cache_size
        self._seeds: FloatArray | None = None
        self.accepts_seeds = robot.tags().accepts_seeds

    def evaluate(self, base: BasePose, start: int = 0, stop: int | None = None) -> CapabilityMap:
        """The capability map of cells ``start:stop`` at ``base``."""
        stop = len(self.cells) if stop is None else stop
        key = (base.x, base.y, base.yaw, start, stop)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        cmap = self._evaluate(base, start, stop)
        self._cache[key] = cmap
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return cmap

    def _evaluate(self, base: BasePose, start: int, stop: int) -> CapabilityMap:
        self.n_evaluations += 1
        if not self.base_feasible(base):
            return self._infeasible_map(base, start, stop)
        c, k, dof = stop - start, self.k, self.dof
        pts, rots = self.targets_in_arm_frame(base, start, stop)
        reachable = np.einsum("ij,ij->i", pts, pts) <= self.reach * self.reach
        idx = np.nonzero(reachable)[0]
        q = np.full((c, k, dof), np.nan)
        valid = np.zeros((c, k), dtype=bool)
        if idx.size:
            seeds = None
            if self.accepts_seeds and self._seeds is not None:
                seeds = self._seeds[start:stop][idx]
            sols = self.robot.solve_ik(
                IKTargets(pts[idx], None if rots is None else rots[idx], path_ordered=True),
                seeds=seeds,
            )
            q[idx] = sols.q
            valid[idx] = sols.valid
            if self.accepts_seeds:
                self._remember_seeds(start, stop, q, valid)
        free = valid.copy()
        rows, cols = np.nonzero(valid)
        if rows.size:
            hits = self.collision.in_collision(q[rows, cols], base)
            free[rows[hits], cols[hits]] = False
        status = np.where(
            free.any(axis=1),
            NodeStatus.FREE,
            np.where(valid.any(axis=1), NodeStatus.COLLISION, NodeStatus.OUT_OF_REACH),
        ).astype(np.int8)
        sign = None
        if self.use_sign and rows.size:
            sign = np.zeros((c, k), dtype=np.int8)
            sign[rows, cols] = self.robot.singularity_sign(q[rows, cols])
        next_node = self._match(q, free, sign, start, stop)
        run_end = self._run_ends(next_node, free)
        return CapabilityMap(
            base=base,
            cells_start=start,
            cells_stop=stop,
            q=q,
            free=free,
            cell_status=status,
            next_node=next_node,
            run_end=run_end,
            cum_volume=np.concatenate([[0.0], np.cumsum(self.cells.volumes[start:stop])]),
        )

    def forget(self) -> None:
        """Drop warm-start seeds and, for models that use seeds, the cached maps.

        With a seeded (numerical) model a map depends on the bases evaluated before it;
        forgetting at the start of every stage problem makes each problem's result a
        function of its inputs alone, so serial and parallel runs give the same plan.
        """
        self._seeds = None
        if self.accepts_seeds:
            self._cache.clear()

    def _remember_seeds(self, start: int, stop: int, q: FloatArray, valid: np.ndarray) -> None:
        if self._seeds is None:
            self._seeds = np.full((len(self.cells), self.k, self.dof), np.nan)
        keep = valid.any(axis=1)
        block = np.where(valid[..., None], q, np.nan)
        self._seeds[start:stop][keep] = block[keep]

    def _match(
        self,
        q: FloatArray,
        free: np.ndarray,
        sign: np.ndarray | None,
        start: int,
        stop: int,
    ) -> IntArray:
        c, k = free.shape
        next_node = np.full((max(c - 1, 0), k), -1, dtype=np.int64)
        if c < 2:
            return next_node
        pair = free[:-1, :, None] & free[1:, None, :]
        pair &= self.consecutive_adjacent[start : stop - 1, None, None]
        if not pair.any():
            return next_node
        with np.errstate(invalid="ignore"):
            step = joint_step(q[:-1, :, None, :], q[1:, None, :, :], self.wraps)
        pair &= step <= self.step_bound[start : stop - 1, None, None]
        if sign is not None:
            pair &= sign[:-1, :, None] == sign[1:, None, :]
        cost = np.where(pair, step, np.inf).reshape(c - 1, k * k)
        live = np.nonzero(np.isfinite(cost).any(axis=1))[0]
        cost = cost[live]
        for _ in range(k):
            flat = np.argmin(cost, axis=1)
            ok = np.isfinite(cost[np.arange(len(live)), flat])
            if not ok.any():
                break
            rows = np.nonzero(ok)[0]
            a, b = np.divmod(flat[rows], k)
            next_node[live[rows], a] = b
            view = cost.reshape(len(live), k, k)
            view[rows, a, :] = np.inf
            view[rows, :, b] = np.inf
        return next_node

    @staticmethod
    def _run_ends(next_node: IntArray, free: np.ndarray) -> IntArray:
        c, k = free.shape
        ids = np.arange(c * k).reshape(c, k)
        succ = ids.copy()
        if c > 1:
            linked = next_node >= 0
            succ[:-1][linked] = (ids[1:, :1] + next_node)[linked]
        flat = succ.ravel()
        for _ in range(max(1, math.ceil(math.log2(max(c, 2))))):
            flat = flat[flat]
        end_cell = (flat // k).reshape(c, k)
        return np.where(free, end_cell, -1).astype(np.int64)


class ReferenceCapabilityEvaluator(_EvaluatorBase):
    """The same capability map as ``CapabilityEvaluator``, computed plainly.

    One ``solve_ik`` call per cell, one ``in_collision`` call per configuration, nested
    loops for the matching, and chains followed node by node. Slow and obviously correct;
    kept for tests and for the speed ratio the benchmarks report.
    """

    def evaluate(self, base: BasePose, start: int = 0, stop: int | None = None) -> CapabilityMap:
        stop = len(self.cells) if stop is None else stop
        self.n_evaluations += 1
        if not self.base_feasible(base):
            return self._infeasible_map(base, start, stop)
        c, k, dof = stop - start, self.k, self.dof
        pts, rots = self.targets_in_arm_frame(base, start, stop)
        q = np.full((c, k, dof), np.nan)
        free = np.zeros((c, k), dtype=bool)
        status = np.zeros(c, dtype=np.int8)
        sign = np.zeros((c, k), dtype=np.int8)
        for i in range(c):
            status[i] = NodeStatus.OUT_OF_REACH
            if float(np.linalg.norm(pts[i])) > self.reach:
                continue
            rot = None if rots is None else rots[i : i + 1]
            sols = self.robot.solve_ik(IKTargets(pts[i : i + 1], rot))
            any_valid = False
            for j in range(k):
                if not sols.valid[0, j]:
                    continue
                any_valid = True
                q[i, j] = sols.q[0, j]
                collides = bool(self.collision.in_collision(sols.q[0, j][None], base)[0])
                free[i, j] = not collides
                if self.use_sign:
                    sign[i, j] = self.robot.singularity_sign(sols.q[0, j][None])[0]
            if free[i].any():
                status[i] = NodeStatus.FREE
            elif any_valid:
                status[i] = NodeStatus.COLLISION
        next_node = np.full((max(c - 1, 0), k), -1, dtype=np.int64)
        for i in range(c - 1):
            if not self.consecutive_adjacent[start + i]:
                continue
            candidates = []
            for a in range(k):
                for b in range(k):
                    if not (free[i, a] and free[i + 1, b]):
                        continue
                    if self.use_sign and sign[i, a] != sign[i + 1, b]:
                        continue
                    step = float(joint_step(q[i, a], q[i + 1, b], self.wraps))
                    if step <= self.step_bound[start + i]:
                        candidates.append((step, a * k + b, a, b))
            taken_a: set[int] = set()
            taken_b: set[int] = set()
            for _, _, a, b in sorted(candidates):
                if a not in taken_a and b not in taken_b:
                    next_node[i, a] = b
                    taken_a.add(a)
                    taken_b.add(b)
        run_end = np.full((c, k), -1, dtype=np.int64)
        for i in range(c):
            for j in range(k):
                if not free[i, j]:
                    continue
                cell, node = i, j
                while cell < c - 1 and next_node[cell, node] >= 0:
                    node = int(next_node[cell, node])
                    cell += 1
                run_end[i, j] = cell
        cum = [0.0]
        for v in self.cells.volumes[start:stop]:
            cum.append(cum[-1] + float(v))
        return CapabilityMap(
            base=base,
            cells_start=start,
            cells_stop=stop,
            q=q,
            free=free,
            cell_status=status,
            next_node=next_node,
            run_end=run_end,
            cum_volume=np.array(cum),
        )
