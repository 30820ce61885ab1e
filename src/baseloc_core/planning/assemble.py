"""Turning chosen stage decisions into a ``Plan``: joint paths, gaps and their reasons."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from baseloc_core.planning.stage import StageOutcome, StageSolver
from baseloc_core.types import BasePose, CapabilityMap, Gap, NodeStatus, Plan, Stage

_REASON_TEXT = {
    NodeStatus.OUT_OF_REACH: "no IK solution within the joint limits",
    NodeStatus.COLLISION: "every IK solution collides",
    NodeStatus.BRANCH_BREAK: "collision-free solutions exist but no branch runs through "
    "without a jump",
    NodeStatus.BASE_INFEASIBLE: "the base cannot stand there (footprint collides or leaves "
    "the floor region)",
}

_SEARCH_HINT = (
    "raise planner.max_stages, planner.evaluations_per_state, planner.n_states or "
    "planner.screening_points, or try another optimizer"
)


@dataclass(frozen=True)
class Decision:
    """A stage decision on the chosen sequence: the base, what it covers, and why not more.

    ``outcome`` is what the stage problem returned (its joint path and the status of every
    evaluated cell); the segment is ``segment_start..segment_end`` and the evaluated cells
    start at ``range_start``.
    """

    outcome: StageOutcome
    segment_start: int
    segment_end: int
    range_start: int

    @property
    def base(self) -> BasePose:
        return self.outcome.base


def stages_of(solver: StageSolver, decisions: list[Decision]) -> list[Stage]:
    """The stages of the decisions that cover something, with their joint paths."""
    out: list[Stage] = []
    cells = solver.cells
    for d in decisions:
        v = d.outcome.value
        if v.first_cell < 0:
            continue
        span = np.arange(v.first_cell, v.last_cell + 1)
        out.append(
            Stage(
                index=len(out) + 1,
                base=d.base,
                t_start=float(cells.t_lo[v.first_cell]),
                t_end=float(cells.t_hi[v.last_cell]),
                cells=span,
                branch=d.outcome.nodes,
                joint_path=d.outcome.joint_path,
                volume=float(cells.volumes[span].sum()),
            )
        )
    return out


def gaps_of(solver: StageSolver, decisions: list[Decision], stages: list[Stage]) -> list[Gap]:
    """Uncovered stretches, each with the reason seen from the nearest stage base."""
    cells = solver.cells
    n = len(cells)
    covered = np.zeros(n, dtype=bool)
    for st in stages:
        covered[st.cells] = True
    if covered.all():
        return []
    reasons = np.full(n, -1, dtype=np.int64)
    where: list[str] = [""] * n
    for cell in np.nonzero(~covered)[0].tolist():
        best: tuple[float, int, str] | None = None
        for d in decisions:
            status_row = d.outcome.cell_status
            if not (d.range_start <= cell < d.range_start + len(status_row)):
                continue
            inside = d.segment_start <= cell <= d.segment_end
            dist = (
                0.0
                if inside
                else float(min(abs(cell - d.segment_start), abs(cell - d.segment_end)))
            )
            status = NodeStatus(int(status_row[cell - d.range_start]))
            if status == NodeStatus.FREE:
                status = NodeStatus.BRANCH_BREAK
            label = f"Seen from the base at ({d.base.x:.2f}, {d.base.y:.2f}) m"
            if best is None or dist < best[0]:
                best = (dist, int(status), label)
        if best is None:
            reasons[cell] = NodeStatus.OUT_OF_REACH
            where[cell] = "Beyond the reach of every base tried"
        else:
            reasons[cell] = best[1]
            where[cell] = best[2]
    gaps: list[Gap] = []
    i = 0
    while i < n:
        if covered[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and not covered[j + 1] and reasons[j + 1] == reasons[i]:
            j += 1
        reason = NodeStatus(int(reasons[i]))
        gaps.append(
            Gap(
                t_start=float(cells.t_lo[i]),
                t_end=float(cells.t_hi[j]),
                reason=reason,
                detail=f"{where[i]}: {_REASON_TEXT[reason]}.",
            )
        )
        i = j + 1
    return gaps


def probe_gaps(solver: StageSolver, plan: Plan) -> Plan:
    """Tell physical gaps from search misses.

    A gap's reason is first read from the nearest stage base. Here every gap that holds
    cell points is probed from the screening pattern of candidate bases around it. The
    base whose continuous collision-free branch follows the most of the gap's cells is
    tried as a stage: with the motion check on, its branch is re-tracked densely between
    the cells too. The stretch of the gap it verifiably covers becomes ``SEARCH_MISSED``
    (naming that base) when it holds at least half of the gap's cells; the rest of the gap
    keeps its physical reason. Otherwise the detail says that none of the probed bases
    does better.
    """
    if not plan.gaps:
        return plan
    cells = solver.cells
    out: list[Gap] = []
    n_probes = 0
    for g in plan.gaps:
        in_gap = (cells.t_ref >= g.t_start - 1e-12) & (cells.t_ref <= g.t_end + 1e-12)
        inside = np.nonzero(in_gap)[0]
        if inside.size == 0:
            out.append(g)
            continue
        a, s = int(inside[0]), int(inside[-1])
        best: tuple[int, BasePose, CapabilityMap, int, int] | None = None
        probes = solver.candidates(a, s)
        for base in probes:
            n_probes += 1
            cmap = solver.evaluator.evaluate(base, a, s + 1)
            starts = np.arange(cmap.n_cells)[:, None]
            runs = np.where(cmap.run_end >= 0, cmap.run_end - starts + 1, 0)
            if not runs.size:
                continue
            i, j = np.unravel_index(int(np.argmax(runs)), runs.shape)
            longest = int(runs[i, j])  # cells on one continuous branch
            if best is None or longest > best[0]:
                best = (longest, base, cmap, int(i), int(j))
        coverable = best is not None and best[0] > 0 and 2 * best[0] >= inside.size
        covered = _verified_cover(solver, best) if best is not None and coverable else None
        if best is not None and covered is not None:
            lo, hi = max(covered[0], g.t_start), min(covered[1], g.t_end)
            b = best[1]
            missed = replace(
                g,
                t_start=lo,
                t_end=hi,
                reason=NodeStatus.SEARCH_MISSED,
                detail=f"From the base at ({b.x:.2f}, {b.y:.2f}) m the arm follows "
                f"{best[0]} of its {inside.size} cells on one continuous collision-free "
                f"branch, but no stage of the plan covers them (a miss of the search: "
                f"{_SEARCH_HINT}). {g.detail}",
            )
            if lo > g.t_start + 1e-9:
                out.append(replace(g, t_end=lo))
            out.append(missed)
            if hi < g.t_end - 1e-9:
                out.append(replace(g, t_start=hi))
        else:
            out.append(
                replace(
                    g,
                    detail=f"{g.detail.rstrip('.')}; none of {len(probes)} bases probed "
                    f"around it does better.",
                )
            )
    result = replace(plan, gaps=out)
    result.statistics = dict(plan.statistics)
    result.statistics["gap_probe_evaluations"] = n_probes
    return result


def _verified_cover(
    solver: StageSolver, best: tuple[int, BasePose, CapabilityMap, int, int]
) -> tuple[float, float] | None:
    """The arc-length stretch the probe's best branch covers: its cells' stretch, cut by
    the motion check when the solver has one; ``None`` when nothing of it passes."""
    longest, base, cmap, i, j = best
    cells = solver.cells
    off = cmap.cells_start
    first, last = off + i, off + i + longest - 1
    if solver.motion is None:
        return float(cells.t_lo[first]), float(cells.t_hi[last])
    nodes, q = solver.chain(cmap, first, j, last)
    m = solver.motion.track_chain(base, first, last, nodes, q)
    return (m.t_start, m.t_end) if m.t_end > m.t_start else None


def drop_redundant_stages(plan: Plan) -> Plan:
    """The plan without stages whose whole interval the other stages already cover (a
    stop that adds nothing is not worth making); stages are renumbered."""
    stages = list(plan.stages)
    changed = True
    while changed:
        changed = False
        for i, st in enumerate(stages):
            others = [o for j, o in enumerate(stages) if j != i]
            if others and _covered_by(st.t_start, st.t_end, others):
                del stages[i]
                changed = True
                break
    if len(stages) == len(plan.stages):
        return plan
    renumbered = [replace(st, index=k + 1) for k, st in enumerate(stages)]
    result = replace(plan, stages=renumbered)
    result.statistics = dict(plan.statistics)
    result.statistics["redundant_stages_dropped"] = len(plan.stages) - len(stages)
    return result


def _covered_by(lo: float, hi: float, stages: list[Stage]) -> bool:
    reach = lo
    for a, b in sorted((s.t_start, s.t_end) for s in stages):
        if a > reach + 1e-12:
            break
        reach = max(reach, b)
        if reach >= hi - 1e-12:
            return True
    return reach >= hi - 1e-12
