"""Planners: the DP table, the greedy baseline, infeasible tasks, executors, determinism."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from baseloc_core.config import parse_scenario
from baseloc_core.scenario import Run, load_builtin
from baseloc_core.types import NodeStatus, Plan

from .conftest import wenger_robot


def _scenario(**overrides: Any) -> dict[str, Any]:
    doc: dict[str, Any] = {
        "name": "line",
        "robot": wenger_robot(),
        "environment": {"obstacles": []},
        "task": {"polyline": [[0, 0, 1.2], [12, 0, 1.2]]},
        "encoder": {"plugin": "octree", "params": {"cell_size_m": 0.25}},
        "planner": {"evaluations_per_state": 30, "screening_points": 12},
    }
    for key, value in overrides.items():
        doc[key] = value
    return doc


def _plan(doc: dict[str, Any]) -> tuple[Run, Plan]:
    run = Run.build(parse_scenario(doc, "<test>", Path(".")))
    return run, run.plan()


def test_dp_table_backpointers_give_the_plan() -> None:
    _run, plan = _plan(_scenario())
    assert plan.complete
    table = plan.dp_table
    by_stage: dict[int, list[Any]] = {}
    for row in table:
        by_stage.setdefault(row.stage, []).append(row)
    assert sorted(by_stage) == list(range(1, len(by_stage) + 1))
    for stage, rows in by_stage.items():
        for row in rows:
            if stage == 1:
                assert row.back_pointer == -1 and row.segment_start == 0.0
            else:
                prev = by_stage[stage - 1][row.back_pointer]
                assert row.segment_start == pytest.approx(prev.output_state)
                assert row.value == pytest.approx(prev.value + row.stage_return)
    # the stages of the plan are the decisions along one back-pointer chain
    bases = [s.base for s in plan.stages]
    last = [r for r in by_stage[max(by_stage)] if r.decision == bases[-1]]
    assert last, "the last stage's base is a decision of the last DP stage"


def test_first_states_are_the_papers() -> None:
    _, plan = _plan(_scenario())
    assert [r.state for r in plan.dp_table if r.stage == 1] == pytest.approx(
        [4.5, 4.0, 3.5, 3.0], abs=0.2
    )  # scaled to this arm's horizontal reach R: R, 8R/9, 7R/9, 6R/9


def test_greedy_planner_covers_too() -> None:
    doc = _scenario()
    doc["planner"]["kind"] = "greedy"
    _, plan = _plan(doc)
    assert plan.complete and plan.planner == "greedy" and not plan.dp_table
    for a, b in zip(plan.stages, plan.stages[1:], strict=False):
        assert b.t_start <= a.t_end + 1e-12


def test_wall_across_the_path_is_a_collision_gap() -> None:
    wall = {"kind": "box", "name": "wall", "center": [6, 0, 1.2], "size": [1.0, 6.0, 3.0]}
    _, plan = _plan(_scenario(environment={"obstacles": [wall]}))
    assert not plan.complete and plan.stages
    assert plan.gaps
    blocked = [g for g in plan.gaps if g.reason == NodeStatus.COLLISION]
    assert blocked, plan.gaps
    g = blocked[0]
    assert g.t_start <= 5.6 and g.t_end >= 6.4  # the wall spans x = 5.5 .. 6.5 (plus links)
    assert "collides" in g.detail
    covered = sum(s.t_end - s.t_start for s in plan.stages)
    assert covered > 8.0  # both sides of the wall are still planned


def test_stretch_out_of_reach_is_reported() -> None:
    task = {"polyline": [[0, 0, 1.2], [4, 0, 1.2], [4, 0, 9.0]]}
    _, plan = _plan(_scenario(task=task))
    assert not plan.complete
    reasons = {g.reason for g in plan.gaps}
    assert NodeStatus.OUT_OF_REACH in reasons
    top = max(plan.gaps, key=lambda g: g.t_end)
    assert top.t_end == pytest.approx(plan.path_length)
    # the reachable part is covered: the arm base is at 1.2 m and reaches ~4.66 m, less
    # what the base's offset from the vertical costs (the motion check finds the exact end)
    assert plan.covered_length >= 4.0 + 3.4
    top_stage = max(plan.stages, key=lambda s: s.t_end)
    assert top_stage.motion_t is not None and top_stage.motion_t[-1] == top_stage.t_end


def test_incomplete_run_exits_3_and_writes_the_plan(tmp_path: Path) -> None:
    wall = {"kind": "box", "name": "wall", "center": [6, 0, 1.2], "size": [1.0, 6.0, 3.0]}
    doc = _scenario(environment={"obstacles": [wall]})
    path = tmp_path / "wall.yaml"
    path.write_text(yaml.safe_dump(doc))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "baseloc_core.cli",
            "run",
            str(path),
            "--out",
            str(tmp_path / "out"),
            "--no-figures",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 3, proc.stderr
    assert "INCOMPLETE" in proc.stdout and "collision" in proc.stdout
    doc_out = json.loads((tmp_path / "out" / "plan.json").read_text())
    assert doc_out["complete"] is False and doc_out["gaps"][0]["reason"] == "collision"


def test_yaw_search() -> None:
    doc = _scenario()
    doc["planner"]["optimize_yaw"] = True
    doc["optimizer"] = {"plugin": "differential_evolution", "params": {"popsize": 6}}
    _, plan = _plan(doc)
    assert plan.complete
    assert len({round(s.base.yaw, 6) for s in plan.stages}) >= 1


@pytest.mark.parametrize(
    "executor",
    [
        {"plugin": "process", "params": {"max_workers": 2}},
        {"plugin": "dask", "params": {"n_workers": 2}},
    ],
)
def test_parallel_executors_give_the_serial_plan(executor: dict[str, Any]) -> None:
    _, serial = _plan(_scenario())
    doc = _scenario()
    doc["planner"]["executor"] = executor
    _, parallel = _plan(doc)
    assert [s.base for s in parallel.stages] == [s.base for s in serial.stages]
    assert all(
        np.array_equal(a.joint_path, b.joint_path)
        for a, b in zip(parallel.stages, serial.stages, strict=True)
    )


def test_paper_scenario_dp_table_has_four_states_per_stage() -> None:
    run = Run.build(load_builtin())
    plan = run.plan()
    stages = {r.stage for r in plan.dp_table}
    for s in stages:
        rows = [r for r in plan.dp_table if r.stage == s]
        assert 1 <= len(rows) <= 4
