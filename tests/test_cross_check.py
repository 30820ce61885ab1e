"""Two independent stacks agree on the paper scenario.

``analytic_3r`` + ``primitives`` (closed-form IK, numpy distances) against ``pinocchio`` +
``coal`` run on the URDF that ``baseloc export-urdf`` writes for the same arm (numerical
multi-start IK, Coal's narrow phase on exact capsules): the same IK solution sets (1e-6
rad, order-free, modulo 2 pi) and the same covered stretches, at the plan's stage bases
and at random bases around the path.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from baseloc_core.config import parse_scenario
from baseloc_core.scenario import Run, load_builtin
from baseloc_core.types import BasePose, CapabilityMap, Plan


@pytest.fixture(scope="module")
def stacks(tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, Run, Plan]:
    tmp = tmp_path_factory.mktemp("urdf")
    urdf, srdf = tmp / "wenger.urdf", tmp / "wenger.srdf"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "baseloc_core.cli",
            "export-urdf",
            "--out",
            str(urdf),
            "--srdf",
            str(srdf),
        ],
        check=True,
        capture_output=True,
    )
    scenario = load_builtin()
    analytic = Run.build(scenario)
    doc = scenario.model_dump(mode="json")
    doc["robot"]["plugin"] = "pinocchio"
    doc["robot"]["params"] = {
        "urdf": str(urdf),
        "srdf": str(srdf),
        "tool_frame": analytic.robot.urdf().tool_frame,
        "task": "position",
        "mount": scenario.robot.params["mount"],
        "max_solutions": 4,
        "multistart_every": 1,
    }
    doc["collision"] = {"plugin": "coal", "params": {}}
    numerical = Run.build(parse_scenario(doc, "<cross-check>", Path(".")))
    return analytic, numerical, analytic.plan()


def _bases(plan: Plan) -> list[BasePose]:
    rng = np.random.default_rng(7)
    around = [BasePose(*rng.uniform([22.0, 24.0, 0.0], [46.0, 36.0, 0.0])) for _ in range(12)]
    return [s.base for s in plan.stages] + around


def _solution_sets_equal(a: CapabilityMap, b: CapabilityMap) -> None:
    for i in range(a.n_cells):
        qa = a.q[i][np.isfinite(a.q[i, :, 0])]
        qb = b.q[i][np.isfinite(b.q[i, :, 0])]
        assert len(qa) == len(qb), f"cell {i}: {len(qa)} vs {len(qb)} solutions"
        for q in qa:
            gap = np.abs((qb - q + math.pi) % (2 * math.pi) - math.pi).max(axis=1)
            assert gap.min() < 1e-6, f"cell {i}: solution {q} not found numerically"


def _stretches(m: CapabilityMap) -> set[tuple[int, int]]:
    starts = m.free.copy()
    rows, cols = np.nonzero(m.next_node >= 0)
    starts[rows + 1, m.next_node[rows, cols]] = False
    r, c = np.nonzero(starts)
    return {(int(i), int(m.run_end[i, j])) for i, j in zip(r, c, strict=True)}


def test_same_ik_solution_sets(stacks: tuple[Run, Run, Plan]) -> None:
    analytic, numerical, plan = stacks
    n = len(analytic.cells)
    for base in _bases(plan):
        _solution_sets_equal(
            analytic.evaluator.evaluate(base, 0, n), numerical.evaluator.evaluate(base, 0, n)
        )


def test_same_covered_stretches(stacks: tuple[Run, Run, Plan]) -> None:
    analytic, numerical, plan = stacks
    n = len(analytic.cells)
    covered = 0
    for base in _bases(plan):
        ma = analytic.evaluator.evaluate(base, 0, n)
        mb = numerical.evaluator.evaluate(base, 0, n)
        np.testing.assert_array_equal(ma.free.sum(axis=1), mb.free.sum(axis=1))
        np.testing.assert_array_equal(ma.cell_status, mb.cell_status)
        assert _stretches(ma) == _stretches(mb)
        assert ma.value() == pytest.approx(mb.value())
        covered += int(ma.free.any())
    assert covered >= len(plan.stages)  # the comparison is not vacuous


def test_stage_joint_paths_reproduced(stacks: tuple[Run, Run, Plan]) -> None:
    """Each stage of the analytic plan is a chain of the numerical stack too."""
    analytic, numerical, plan = stacks
    for st in plan.stages:
        m = numerical.evaluator.evaluate(st.base, 0, len(analytic.cells))
        for k, cell in enumerate(st.cells):
            qs = m.q[cell][m.free[cell]]
            gap = np.abs((qs - st.joint_path[k] + math.pi) % (2 * math.pi) - math.pi).max(axis=1)
            assert gap.min() < 1e-6
