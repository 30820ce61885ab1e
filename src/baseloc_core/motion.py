"""The motion check: does the arm really follow the path *between* the cell points?

The planner (like the paper) checks reach, collisions and branch continuity at one
representative point per task cell, and a stage's interval runs from its first cell's start
to its last cell's end. Between two cell points the arm moves; at the interval's ends it
must still reach the path. The motion check re-tracks every stage's branch densely along
the path — IK at sub-steps so that no joint moves more than ``max_step_rad`` between
samples, each solution chosen on the branch (nearest to the joint path interpolated between
the cells), every sample checked for collisions — and shrinks the stage's interval to the
stretch that passes, so a plan never claims what was not checked. What it cuts off becomes
a gap with its reason, unless another stage covers it.

Everything here is vectorised over the samples of a stage: one IK call and one collision
call per refinement round.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from baseloc_core.capability import TWO_PI, joint_step, modulo_turn
from baseloc_core.interfaces import CollisionBackend, KinematicModel
from baseloc_core.types import (
    BasePose,
    FloatArray,
    Gap,
    IKTargets,
    IntArray,
    NodeStatus,
    Plan,
    Stage,
    TaskCells,
    TaskPath,
    invert_transform,
)

_REASON = {
    NodeStatus.OUT_OF_REACH: "the arm cannot reach the path there (no IK solution on the "
    "stage's branch within the joint limits)",
    NodeStatus.COLLISION: "the arm collides there, between the cell points the planner checked",
    NodeStatus.BRANCH_BREAK: "the stage's branch cannot be followed there without a jump",
}


@dataclass(frozen=True)
class MotionSettings:
    """How densely stages are re-tracked.

    Attributes
    ----------
    max_step_rad:
        Largest joint motion between consecutive samples, radians.
    jump_factor:
        A step larger than ``jump_factor * max_step_rad`` after all refinements is a branch
        break (the nearest solution is on another branch).
    max_rounds:
        Rounds of refinement (each halves the spacing where a step is too large).
    boundary_samples, boundary_rounds:
        An interval end between a passing and a failing sample is placed by
        ``boundary_rounds`` rounds of ``boundary_samples`` samples each: to 1/1024 of the
        sub-step with the defaults.
    """

    max_step_rad: float = 0.05
    jump_factor: float = 3.0
    max_rounds: int = 5
    boundary_samples: int = 31
    boundary_rounds: int = 2

    @property
    def jump_rad(self) -> float:
        """The largest joint motion between two samples that is not a branch break."""
        return self.jump_factor * self.max_step_rad


@dataclass(frozen=True)
class StageMotion:
    """The dense re-tracking of one stage.

    Attributes
    ----------
    t:
        ``(m,)`` arc lengths of the samples, metres, increasing, within the verified
        interval (its ends included).
    q:
        ``(m, dof)`` joint vectors at the samples, radians, unwrapped along the motion.
    t_start, t_end:
        The verified interval, metres.
    failure_start, failure_end:
        Why the planned interval was cut, per side: ``(reason, t)`` or ``None``.
    shift:
        ``(dof,)`` whole turns (radians) added to joints that are compared modulo 2 pi
        but have stops, to bring the stage inside their limits; zero elsewhere.
    """

    t: FloatArray
    q: FloatArray
    t_start: float
    t_end: float
    failure_start: tuple[NodeStatus, float] | None
    failure_end: tuple[NodeStatus, float] | None
    shift: FloatArray


class MotionChecker:
    """Re-tracks stages densely with a scenario's own kinematic model and collision backend."""

    def __init__(
        self,
        robot: KinematicModel,
        collision: CollisionBackend,
        path: TaskPath,
        cells: TaskCells,
        settings: MotionSettings | None = None,
    ):
        self.robot, self.collision, self.path, self.cells = robot, collision, path, cells
        self.settings = settings or MotionSettings()
        lower, upper = robot.joint_limits
        self.lower, self.upper = np.asarray(lower, float), np.asarray(upper, float)
        self.wraps = modulo_turn(robot)
        # compared modulo 2 pi, but with real stops: each stage is shifted by whole turns
        # into the limits, and cut where it cannot fit
        self.stops = self.wraps & ~np.asarray(robot.continuous_joints, dtype=bool)
        self.hard = ~np.asarray(robot.continuous_joints, dtype=bool)
        self.pose = robot.task_mode == "pose"
        self.n_samples = 0

    # ------------------------------------------------------------------ samples

    def solve(self, stage: Stage, t: FloatArray, guess: FloatArray) -> tuple[FloatArray, IntArray]:
        """Joint vectors on the stage's branch at arc lengths ``t`` (the valid solution
        nearest to ``guess``, unwrapped next to it) and each sample's status: FREE,
        OUT_OF_REACH (no solution) or COLLISION."""
        self.n_samples += len(t)
        world_T_arm = stage.base.transform() @ self.robot.mount
        arm_T_world = invert_transform(world_T_arm)
        pts = self.path.point_at(t) @ arm_T_world[:3, :3].T + arm_T_world[:3, 3]
        rots = None
        if self.pose:
            world_rots = self.path.rotation_at(t)
            assert world_rots is not None
            rots = np.einsum("ij,njk->nik", arm_T_world[:3, :3], world_rots)
        sols = self.robot.solve_ik(IKTargets(pts, rots), seeds=guess[:, None, :])
        d = sols.q - guess[:, None, :]
        if self.wraps.any():
            d[..., self.wraps] -= np.rint(d[..., self.wraps] / TWO_PI) * TWO_PI
        dist = np.where(sols.valid, np.abs(np.nan_to_num(d, nan=np.inf)).max(axis=2), np.inf)
        pick = np.argmin(dist, axis=1)
        rows = np.arange(len(t))
        reached = np.isfinite(dist[rows, pick])
        q = guess.copy()
        q[reached] = guess[reached] + d[rows[reached], pick[reached]]
        status = np.full(len(t), int(NodeStatus.OUT_OF_REACH), dtype=np.int64)
        status[reached] = int(NodeStatus.FREE)
        if reached.any():
            idx = np.nonzero(reached)[0]
            hit = np.asarray(self.collision.in_collision(q[idx], stage.base), dtype=bool)
            status[idx[hit]] = int(NodeStatus.COLLISION)
        return q, status

    def within_limits(self, q: FloatArray) -> np.ndarray:
        """``(m,)`` True where every joint with stops is inside its limits."""
        h = self.hard
        lo, hi = self.lower[h] - 1e-9, self.upper[h] + 1e-9
        return np.asarray(np.all((q[:, h] >= lo) & (q[:, h] <= hi), axis=1))

    def _turns(self, q: FloatArray, is_cell: np.ndarray) -> FloatArray:
        """Per joint, the whole-turn shift (radians, a multiple of 2 pi; zero for joints
        without stops or not compared modulo 2 pi) that puts the most samples of a stage
        inside the limits, cell points counting most."""
        shift = np.zeros(q.shape[1])
        weight = np.where(is_cell, 1000.0, 1.0)
        for j in np.nonzero(self.stops)[0]:
            v = q[:, j]
            k_lo = int(np.floor((self.lower[j] - v.max()) / TWO_PI)) - 1
            k_hi = int(np.ceil((self.upper[j] - v.min()) / TWO_PI)) + 1
            best = (-1.0, 0.0)
            for k in range(k_lo, k_hi + 1):
                w = v + k * TWO_PI
                inside = (w >= self.lower[j] - 1e-9) & (w <= self.upper[j] + 1e-9)
                score = float(weight[inside].sum()) - 1e-6 * abs(k)  # fewest turns on ties
                if score > best[0]:
                    best = (score, k * TWO_PI)
            shift[j] = best[1]
        return shift

    def _initial(self, stage: Stage) -> tuple[FloatArray, FloatArray, np.ndarray]:
        """Arc lengths and guesses of the first samples: the interval ends, the cell points
        and enough sub-steps between them for ``max_step_rad``; and which are cell points."""
        t_cells = self.cells.t_ref[stage.cells]
        knots = np.unique(np.concatenate([[stage.t_start], t_cells, [stage.t_end]]))
        guess = interpolate(knots, t_cells, stage.joint_path)
        steps = np.abs(np.diff(guess, axis=0)).max(axis=1) if len(knots) > 1 else np.zeros(0)
        n_sub = np.maximum(1, np.ceil(steps / self.settings.max_step_rad)).astype(int)
        parts = [np.linspace(knots[i], knots[i + 1], n + 1)[:-1] for i, n in enumerate(n_sub)]
        t = np.concatenate([*parts, knots[-1:]])
        is_cell = np.isin(t, t_cells)
        return t, interpolate(t, t_cells, stage.joint_path), is_cell

    # ------------------------------------------------------------------- tracking

    def track(self, stage: Stage) -> StageMotion:
        """Re-track one stage densely; the verified interval and the samples in it."""
        st = self.settings
        t, guess, is_cell = self._initial(stage)
        q, status = self.solve(stage, t, guess)
        # Refine where a step between two reached samples is larger than max_step_rad:
        # halve those intervals, each new sample guessed between its neighbours.
        for _ in range(st.max_rounds):
            steps = self._steps(q)
            both = (status[:-1] != NodeStatus.OUT_OF_REACH) & (
                status[1:] != NodeStatus.OUT_OF_REACH
            )
            coarse = np.nonzero(both & (steps > st.max_step_rad))[0]
            if coarse.size == 0:
                break
            t_new = 0.5 * (t[coarse] + t[coarse + 1])
            q_new, s_new = self.solve(stage, t_new, 0.5 * (q[coarse] + q[coarse + 1]))
            order = np.argsort(np.concatenate([t, t_new]), kind="stable")
            t = np.concatenate([t, t_new])[order]
            q = np.concatenate([q, q_new])[order]
            status = np.concatenate([status, s_new])[order]
            is_cell = np.concatenate([is_cell, np.zeros(len(t_new), dtype=bool)])[order]
        shift = self._turns(q, is_cell)
        q = q + shift
        status[(status == NodeStatus.FREE) & ~self.within_limits(q)] = int(NodeStatus.OUT_OF_REACH)
        ok = status == NodeStatus.FREE
        edge_ok = self._steps(q) <= st.jump_rad
        lo, hi = _best_run(ok, edge_ok, is_cell, t)
        t_run, q_run = t[lo : hi + 1], q[lo : hi + 1]
        fail_start = fail_end = None
        if lo > 0:
            reason = (
                status[lo - 1] if status[lo - 1] != NodeStatus.FREE else NodeStatus.BRANCH_BREAK
            )
            tb, qb = self._boundary(stage, t[lo], q[lo], t[lo - 1])
            t_run, q_run = np.concatenate([tb[::-1], t_run]), np.concatenate([qb[::-1], q_run])
            fail_start = (NodeStatus(int(reason)), float(t[lo - 1]))
        if hi < len(t) - 1:
            reason = (
                status[hi + 1] if status[hi + 1] != NodeStatus.FREE else NodeStatus.BRANCH_BREAK
            )
            tb, qb = self._boundary(stage, t[hi], q[hi], t[hi + 1])
            t_run, q_run = np.concatenate([t_run, tb]), np.concatenate([q_run, qb])
            fail_end = (NodeStatus(int(reason)), float(t[hi + 1]))
        keep = np.concatenate([[True], np.diff(t_run) > 0])
        t_run, q_run = t_run[keep], q_run[keep]
        return StageMotion(
            t_run, q_run, float(t_run[0]), float(t_run[-1]), fail_start, fail_end, shift
        )

    def track_chain(
        self, base: BasePose, first: int, last: int, nodes: IntArray, q: FloatArray
    ) -> StageMotion:
        """``track`` of a chain that is not yet a stage: cells ``first..last`` (absolute),
        their IK solution indices ``nodes`` and unwrapped joint path ``q``, at ``base``."""
        span = np.arange(first, last + 1)
        trial = Stage(
            index=0,
            base=base,
            t_start=float(self.cells.t_lo[first]),
            t_end=float(self.cells.t_hi[last]),
            cells=span,
            branch=nodes,
            joint_path=q,
            volume=float(self.cells.volumes[span].sum()),
        )
        return self.track(trial)

    def _steps(self, q: FloatArray) -> FloatArray:
        if len(q) < 2:
            return np.zeros(0)
        return np.asarray(joint_step(q[:-1], q[1:], np.zeros(q.shape[1], dtype=bool)))

    def _boundary(
        self, stage: Stage, t_ok: float, q_ok: FloatArray, t_bad: float
    ) -> tuple[FloatArray, FloatArray]:
        """Place an interval end between a passing and a failing sample: a few rounds of
        ``boundary_samples`` samples at once (one IK and one collision call per round), each
        round narrowing to the first failing sample. Returns the passing points found, from
        ``t_ok`` towards ``t_bad``, each within the jump bound of the one before; the end is
        located to ``(t_bad - t_ok) / (boundary_samples + 1) ** boundary_rounds``."""
        st = self.settings
        ts: list[FloatArray] = []
        qs: list[FloatArray] = []
        for _ in range(st.boundary_rounds):
            grid = np.linspace(t_ok, t_bad, st.boundary_samples + 2)[1:-1]
            q, status = self.solve(stage, grid, np.repeat(q_ok[None], len(grid), axis=0))
            good = (status == NodeStatus.FREE) & self.within_limits(q)
            prev = np.vstack([q_ok[None], q[:-1]])
            good &= np.abs(q - prev).max(axis=1) <= st.jump_rad
            n = int(np.argmin(good)) if not good.all() else len(grid)
            if n:
                ts.append(grid[:n])
                qs.append(q[:n])
                t_ok, q_ok = float(grid[n - 1]), q[n - 1]
            if n == len(grid):
                break  # everything up to the failing sample passes: done
            t_bad = float(grid[n])
        if not ts:
            return np.zeros(0), np.zeros((0, len(q_ok)))
        return np.concatenate(ts), np.concatenate(qs)

    # ------------------------------------------------------------------------ plan

    def check_plan(self, plan: Plan) -> Plan:
        """The plan with every stage's interval cut to what its dense re-tracking verified,
        its motion attached, and the stretches that lost all cover as gaps."""
        stages: list[Stage] = []
        cut: list[tuple[float, float, NodeStatus, str]] = []
        for s in plan.stages:
            m = self.track(s)
            inside = (self.cells.t_ref[s.cells] >= m.t_start - 1e-12) & (
                self.cells.t_ref[s.cells] <= m.t_end + 1e-12
            )
            kept = s.cells[inside]
            new = replace(
                s,
                t_start=m.t_start,
                t_end=m.t_end,
                cells=kept,
                branch=s.branch[inside],
                joint_path=s.joint_path[inside] + m.shift,
                volume=float(self.cells.volumes[kept].sum()),
                motion_t=m.t,
                motion_q=m.q,
            )
            stages.append(new)
            where = (
                f"Stage {s.index} (base at ({s.base.x:.2f}, {s.base.y:.2f}) m), re-tracked densely"
            )
            if m.failure_start is not None:
                reason, t_fail = m.failure_start
                cut.append(
                    (
                        s.t_start,
                        m.t_start,
                        reason,
                        f"{where}: {_REASON[reason]} (t = {t_fail:.3f} m).",
                    )
                )
            if m.failure_end is not None:
                reason, t_fail = m.failure_end
                cut.append(
                    (m.t_end, s.t_end, reason, f"{where}: {_REASON[reason]} (t = {t_fail:.3f} m).")
                )
        gaps = list(plan.gaps)
        for lo, hi, reason, detail in cut:
            for a, b in _uncovered(lo, hi, stages, gaps):
                gaps.append(Gap(t_start=a, t_end=b, reason=reason, detail=detail))
        gaps = _merge(sorted(gaps, key=lambda g: g.t_start))
        out = replace(plan, stages=stages, gaps=gaps)
        out.statistics = dict(plan.statistics)
        out.statistics["motion_samples"] = self.n_samples
        return out


def interpolate(t: FloatArray, t_cells: FloatArray, q_cells: FloatArray) -> FloatArray:
    """The cell joint path interpolated linearly in t, and extrapolated along the branch's
    tangent beyond the first and last cell points. ``(len(t), dof)``, radians."""
    if len(t_cells) == 1:
        return np.repeat(q_cells[:1], len(t), axis=0)
    out = np.empty((len(t), q_cells.shape[1]))
    for j in range(q_cells.shape[1]):
        out[:, j] = np.interp(t, t_cells, q_cells[:, j])
    lo, hi = t < t_cells[0], t > t_cells[-1]
    if lo.any():
        slope = (q_cells[1] - q_cells[0]) / max(float(t_cells[1] - t_cells[0]), 1e-12)
        out[lo] = q_cells[0] + (t[lo] - t_cells[0])[:, None] * slope
    if hi.any():
        slope = (q_cells[-1] - q_cells[-2]) / max(float(t_cells[-1] - t_cells[-2]), 1e-12)
        out[hi] = q_cells[-1] + (t[hi] - t_cells[-1])[:, None] * slope
    return out


def _best_run(
    ok: np.ndarray, edge_ok: np.ndarray, is_cell: np.ndarray, t: FloatArray
) -> tuple[int, int]:
    """First and last sample of the run of passing samples (joined by passing steps) that
    holds the most cell points; ties go to the longer run."""
    best = (-1, -1.0, 0, 0)
    i, n = 0, len(ok)
    while i < n:
        if not ok[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and ok[j + 1] and edge_ok[j]:
            j += 1
        key = (int(is_cell[i : j + 1].sum()), float(t[j] - t[i]))
        if key > best[:2]:
            best = (*key, i, j)
        i = j + 1
    if best[0] < 0:  # nothing passes: keep the first sample so the caller has a point
        return 0, 0
    return best[2], best[3]


def _merge(gaps: list[Gap]) -> list[Gap]:
    """Gaps in t order with touching gaps of the same reason joined (the longer one's
    detail is kept)."""
    out: list[Gap] = []
    for g in gaps:
        prev = out[-1] if out else None
        if prev is not None and prev.reason == g.reason and g.t_start <= prev.t_end + 1e-9:
            longer = prev if prev.t_end - prev.t_start >= g.t_end - g.t_start else g
            out[-1] = replace(longer, t_start=prev.t_start, t_end=max(prev.t_end, g.t_end))
        else:
            out.append(g)
    return out


def _uncovered(
    lo: float, hi: float, stages: list[Stage], gaps: list[Gap]
) -> list[tuple[float, float]]:
    """Pieces of [lo, hi] covered by no stage interval and no existing gap."""
    pieces = [(lo, hi)]
    for a, b in [(s.t_start, s.t_end) for s in stages] + [(g.t_start, g.t_end) for g in gaps]:
        nxt = []
        for x, y in pieces:
            if b <= x or a >= y:
                nxt.append((x, y))
                continue
            if a > x:
                nxt.append((x, a))
            if b < y:
                nxt.append((b, y))
        pieces = nxt
    return [(x, y) for x, y in pieces if y - x > 1e-9]
