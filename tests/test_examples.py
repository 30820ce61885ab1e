"""The shipped examples plan to complete coverage and pass their own verification.

These are the README's and docs' claims about examples/: a UR5 welding a seam around two
workbenches in pose mode, and a Panda following a seam over a bench. Each plans in tens of
seconds (the performance benchmarks time them; nothing here asserts a time).
"""

from __future__ import annotations

import pytest

from baseloc_core.config import load_scenario
from baseloc_core.scenario import Run

from .conftest import EXAMPLES


@pytest.mark.parametrize(
    ("name", "max_stops"),
    [("ur5_workbench_seam", 8), ("panda_bench_seam", 5), ("paper_1996_free", 6)],
)
def test_example_plans_completely(name: str, max_stops: int) -> None:
    scenario = load_scenario(EXAMPLES / f"{name}.yaml")
    run = Run.build(scenario)
    plan = run.plan()
    assert plan.complete, [(g.t_start, g.t_end, g.detail) for g in plan.gaps]
    assert 1 <= len(plan.stages) <= max_stops
    report = run.verify(plan)
    assert report["ok"], report
    assert plan.stages[0].t_start == 0.0
    assert plan.stages[-1].t_end == pytest.approx(plan.path_length)
