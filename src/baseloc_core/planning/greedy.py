"""The greedy baseline: each stage reaches as far as it can from where the last one ended.

Stage i starts at a_i (0 for the first) and maximises the output state s~ (eq. 7) among
bases whose branch covers a_i; the next stage starts at s~. No states, no look-ahead:
what the DP of the paper is compared against.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from baseloc_core.planning.assemble import Decision, gaps_of, stages_of
from baseloc_core.planning.dp import JobRunner, Progress
from baseloc_core.planning.stage import StageSolver
from baseloc_core.types import Plan


def plan_greedy(
    solver: StageSolver,
    stride: float,
    max_stages: int,
    n_starts: int,
    run_jobs: JobRunner,
    progress: Progress | None = None,
) -> Plan:
    """Greedy stages of at most ``stride`` metres of segment each (then extended by s~)."""
    say = progress or (lambda _msg: None)
    cells = solver.cells
    length = cells.path_length
    tol = 1e-9 * max(length, 1.0)
    t_start = time.perf_counter()
    a_t = 0.0
    decisions: list[Decision] = []
    n_evals = 0
    for stage in range(1, max_stages + 1):
        s_t = min(a_t + stride, length)
        a, s = solver.start_cell(a_t), cells.cell_at(s_t)
        screened = solver.screen(a, s)
        n_evals += len(screened)
        # rank and search on the segment to the path's end: the farthest reach wins
        far = len(cells) - 1
        job = solver.job([(a, 0.0)], s, screened, n_starts, start_t=[a_t])
        job = replace(job, end_cell=max(s, min(far, job.range_stop - 1)))
        (out,) = run_jobs([job])
        n_evals += out.n_evals
        v = out.value
        decisions.append(Decision(out, a, job.end_cell, job.range_start))
        progressed = v.first_cell >= 0 and v.output_state > a_t + tol
        a_t = v.output_state if progressed else s_t
        say(f"stage {stage}: reached {a_t:.2f} of {length:.2f} m")
        if a_t >= length - tol:
            break
    stages = stages_of(solver, decisions)
    gaps = gaps_of(solver, decisions, stages)
    return Plan(
        stages=stages,
        gaps=gaps,
        path_length=length,
        statistics={
            "cost_evaluations": n_evals,
            "wall_time_s": {"planning": time.perf_counter() - t_start},
            "cells": int(np.size(cells.t_lo)),
        },
        planner="greedy",
    )
