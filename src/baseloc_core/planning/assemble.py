"""Turning chosen stage decisions into a ``Plan``: joint paths, gaps and their reasons."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from baseloc_core.planning.stage import StageOutcome, StageSolver
from baseloc_core.types import BasePose, Gap, NodeStatus, Stage

_REASON_TEXT = {
    NodeStatus.OUT_OF_REACH: "no IK solution within the joint limits",
    NodeStatus.COLLISION: "every IK solution collides",
    NodeStatus.BRANCH_BREAK: "collision-free solutions exist but no branch runs through "
    "without a jump",
    NodeStatus.BASE_INFEASIBLE: "the base cannot stand there (footprint collides or leaves "
    "the floor region)",
}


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
