"""Multistage dynamic programming over base poses (paper section 3, eqs. 3-14; section 4.1).

The task is a serial decision system. Stage i has

* input states s_i -- the end of the segment the stage optimises (a small grid of arc
  lengths per stage),
* a decision d_i -- the base pose,
* a return r_i(s_i, d_i) -- the t-connected volume of the segment [a, s_i] (eq. 6), with
  the penalty lambda when the segment start a is not covered (eq. 13), which makes
  consecutive stages overlap,
* an output state s~_i -- the largest arc length the chosen branch reaches (eq. 7).

The segment start of a state is the output state of its predecessor (the previous
stage's state it is linked to). The recursion (eqs. 11-12) keeps, for every state, the
best accumulated return over its predecessors, its decision d* and a back-pointer:

    f_1(s) = max_d r_1(0, s; d)
    f_i(s) = max_{p in S_(i-1)} [ f_(i-1)(p) + max_d r_i(s~(p), s; d) ]

The maxima over d and over p commute, so each state needs one search: the stage problem
maximises ``max_p [f_(i-1)(p) + r_i(s~(p), s; d)]`` over d (``StageJob``), which every
capability map answers for all predecessors at once. Stage 1's states are
``first_states``; stage i's states are ``n_states`` values evenly
spread over [max s~ + alpha_min, max s~ + alpha_max] (section 4.1). Stages are added until
some output state reaches the path's end L; backtracking the pointers from the best such
state gives the sequence of bases. When nothing covers a segment, its state resumes at the
segment end, so the search always advances and the stretch becomes a gap of the plan.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from baseloc_core.planning.assemble import Decision, gaps_of, stages_of
from baseloc_core.planning.stage import StageJob, StageOutcome, StageSolver
from baseloc_core.types import DPEntry, Plan

JobRunner = Callable[[list[StageJob]], list[StageOutcome]]
Progress = Callable[[str], None]


@dataclass(frozen=True)
class DPSettings:
    """State grid of the multistage planner (all lengths in metres of arc length).

    Attributes
    ----------
    first_states:
        Stage-1 input states.
    alpha_min, alpha_max:
        Range of the next states' increments over the largest output state.
    n_states:
        States per stage.
    max_stages:
        Stop (with an incomplete plan) after this many stages.
    n_starts:
        Optimizer start points per stage problem.
    """

    first_states: tuple[float, ...]
    alpha_min: float
    alpha_max: float
    n_states: int
    max_stages: int
    n_starts: int


@dataclass
class _Row:
    entry: DPEntry
    decision: Decision
    resume: float  # where successors' segments start (s~, or s when nothing was covered)


def plan_dp(
    solver: StageSolver,
    settings: DPSettings,
    run_jobs: JobRunner,
    progress: Progress | None = None,
) -> Plan:
    """The multistage plan of the task (see the module docstring)."""
    say = progress or (lambda _msg: None)
    cells = solver.cells
    length = cells.path_length
    tol = 1e-9 * max(length, 1.0)
    t_start = time.perf_counter()
    screening_time = 0.0
    optimise_time = 0.0
    n_evals = 0
    table: list[list[_Row]] = []
    prev: list[_Row] = []
    finished: list[int] = []
    for stage in range(1, settings.max_stages + 1):
        if stage == 1:
            raw = np.asarray(settings.first_states, dtype=float)
        else:
            top = max(r.resume for r in prev)
            raw = np.linspace(top + settings.alpha_min, top + settings.alpha_max, settings.n_states)
        states = sorted({float(min(s, length)) for s in raw}, reverse=True)
        preds: list[tuple[int, float, float]] = (
            [(-1, 0.0, 0.0)]
            if stage == 1
            else [
                (i, r.resume, r.entry.value) for i, r in enumerate(prev) if r.resume < length - tol
            ]
        )
        eligible = [(s, [p for p in preds if s > p[1] + tol]) for s in states]
        eligible = [(s, ps) for s, ps in eligible if ps]
        if not eligible:
            break
        a_lo = min(solver.start_cell(p[1]) for _, ps in eligible for p in ps)
        t0 = time.perf_counter()
        screened = solver.screen(a_lo, max(cells.cell_at(s) for s, _ in eligible))
        screening_time += time.perf_counter() - t0
        n_evals += len(screened)
        jobs = [
            solver.job(
                [(solver.start_cell(p[1]), p[2]) for p in ps],
                cells.cell_at(s),
                screened,
                settings.n_starts,
                start_t=[p[1] for p in ps],
            )
            for s, ps in eligible
        ]
        say(
            f"stage {stage}: {len(jobs)} states x {len(preds)} predecessors, "
            f"{len(jobs)} base searches"
        )
        t0 = time.perf_counter()
        outcomes = run_jobs(jobs)
        optimise_time += time.perf_counter() - t0
        rows: list[_Row] = []
        for (s, ps), job, out in zip(eligible, jobs, outcomes, strict=True):
            n_evals += out.n_evals
            p = ps[out.predecessor]
            v = out.value
            progressed = v.first_cell >= 0 and v.output_state > p[1] + tol
            entry = DPEntry(
                stage=stage,
                state=s,
                segment_start=p[1],
                decision=out.base,
                value=p[2] + v.objective,
                stage_return=v.objective,
                output_state=v.output_state if progressed else p[1],
                start_included=v.start_included,
                back_pointer=p[0],
                n_evals=out.n_evals,
            )
            a = job.start_cells[out.predecessor]
            decision = Decision(out, a, job.end_cell, job.range_start)
            rows.append(_Row(entry, decision, v.output_state if progressed else s))
        table.append(rows)
        best_reach = max(r.entry.output_state for r in rows)
        say(f"stage {stage}: best output state {best_reach:.2f} of {length:.2f} m")
        finished = [i for i, r in enumerate(rows) if r.resume >= length - tol]
        if finished:
            break
        prev = rows
    # backtrack from the best finished state (or the farthest one if none finished)
    last = table[-1] if table else []
    chain: list[_Row] = []
    if last:
        pool = finished or list(range(len(last)))
        idx = max(pool, key=lambda i: (last[i].entry.value, last[i].resume, -i))
        for stage_rows in reversed(table):
            row = stage_rows[idx]
            chain.append(row)
            idx = row.entry.back_pointer
        chain.reverse()
    decisions = [r.decision for r in chain]
    t0 = time.perf_counter()
    stages = stages_of(solver, decisions)
    gaps = gaps_of(solver, decisions, stages)
    assemble_time = time.perf_counter() - t0
    return Plan(
        stages=stages,
        gaps=gaps,
        path_length=length,
        dp_table=[r.entry for rows in table for r in rows],
        statistics={
            "cost_evaluations": n_evals,
            "dp_stages": len(table),
            "wall_time_s": {
                "screening": screening_time,
                "optimization": optimise_time,
                "assembly": assemble_time,
                "planning": time.perf_counter() - t_start,
            },
        },
        planner="dp",
    )
