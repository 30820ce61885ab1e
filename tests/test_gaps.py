"""Gap reasons tell physics from search misses; stops that add nothing are dropped."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from baseloc_core.config import parse_scenario
from baseloc_core.planning.assemble import drop_redundant_stages
from baseloc_core.scenario import Run, load_builtin
from baseloc_core.types import BasePose, NodeStatus, Plan, Stage

from .conftest import ROOT, wenger_robot


def _stage(index: int, lo: float, hi: float) -> Stage:
    return Stage(
        index=index,
        base=BasePose(0.0, float(index), 0.0),
        t_start=lo,
        t_end=hi,
        cells=np.array([index]),
        branch=np.array([0]),
        joint_path=np.zeros((1, 3)),
        volume=0.1,
    )


def test_a_stop_that_adds_nothing_is_dropped() -> None:
    plan = Plan(
        stages=[_stage(1, 0.0, 5.0), _stage(2, 2.0, 4.0), _stage(3, 4.5, 9.0)],
        gaps=[],
        path_length=9.0,
    )
    out = drop_redundant_stages(plan)
    assert [(s.t_start, s.t_end) for s in out.stages] == [(0.0, 5.0), (4.5, 9.0)]
    assert [s.index for s in out.stages] == [1, 2]
    assert out.statistics["redundant_stages_dropped"] == 1
    assert out.complete
    kept = Plan(stages=[_stage(1, 0.0, 5.0), _stage(2, 4.0, 9.0)], gaps=[], path_length=9.0)
    assert drop_redundant_stages(kept) is kept


def _starved(max_stages: int) -> dict[str, Any]:
    """The paper scenario with too few stages allowed: what is left is a search limit."""
    doc: dict[str, Any] = load_builtin().model_dump(mode="json")
    doc["name"] = "starved"
    doc["planner"]["max_stages"] = max_stages
    doc["output"]["dir"] = None
    return doc


def test_uncovered_but_coverable_stretch_is_a_search_miss() -> None:
    run = Run.build(parse_scenario(_starved(2), "<starved>", ROOT))
    plan = run.plan()
    assert not plan.complete and len(plan.stages) == 2
    missed = [g for g in plan.gaps if g.reason == NodeStatus.SEARCH_MISSED]
    assert missed, [(g.reason, g.detail) for g in plan.gaps]
    assert "continuous collision-free branch" in missed[0].detail
    assert "planner.max_stages" in missed[0].detail
    assert plan.statistics["gap_probe_evaluations"] > 0


def test_physical_gap_stays_physical() -> None:
    """A stretch no base can reach keeps its reason, and says the probes agree."""
    doc = {
        "name": "climb",
        "robot": wenger_robot(),
        "task": {"polyline": [[1.5, 0, 1.2], [1.5, 0, 9.0]]},
        "encoder": {"plugin": "octree", "params": {"cell_size_m": 0.2}},
        "planner": {"max_stages": 3},
    }
    run = Run.build(parse_scenario(doc, "<climb>", ROOT))
    plan = run.plan()
    top = max(plan.gaps, key=lambda g: g.t_end)
    assert top.reason == NodeStatus.OUT_OF_REACH
    assert "bases probed around it does better" in top.detail


@pytest.mark.parametrize("margin", [0.01, 0.2])
def test_floor_region_barely_larger_than_the_base(margin: float) -> None:
    """The only feasible bases are within a few centimetres of one spot: the search must
    start there (candidates and bounds come from the region shrunk by the footprint), not
    give up on a plateau of infeasible bases and call the path physically uncoverable."""
    doc: dict[str, Any] = load_builtin("paper_1996").model_dump(mode="json")
    doc["name"] = "narrow_floor"
    doc["environment"]["obstacles"] = []
    doc["output"]["dir"] = None
    doc["task"]["polyline"] = [[45.0, 31.25, 1.2], [41.0, 31.25, 1.2]]
    fp = doc["robot"]["footprint"]
    x0, y0 = 43.0 - fp["length_m"] / 2 - margin, 29.46 - fp["width_m"] / 2 - margin
    x1, y1 = 43.0 + fp["length_m"] / 2 + margin, 29.46 + fp["width_m"] / 2 + margin
    doc["environment"]["floor_region"] = {"polygon": [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]}
    run = Run.build(parse_scenario(doc, "<narrow floor>", ROOT))
    plan = run.plan()
    assert plan.complete and len(plan.stages) == 1


def test_a_search_miss_never_claims_a_physically_blocked_crossing() -> None:
    """Two thin plates across the path, between the cell points of 0.8 m cells: the tool
    cannot pass them, so no gap labelled search_missed may contain a crossing (the probe's
    best base is motion-checked, and only what it verifiably covers is a search miss)."""
    from baseloc_core.config import load_scenario

    sc = load_scenario(ROOT / "examples" / "paper_1996_free.yaml")
    doc: dict[str, Any] = sc.model_dump(mode="json")
    doc["output"]["dir"] = None
    doc["encoder"]["params"]["cell_size_m"] = 0.8
    doc["environment"]["obstacles"] = [
        {"kind": "box", "name": f"plate {x}", "center": [x, 31.25, 1.5], "size": [0.05, 3, 3]}
        for x in (40.0, 39.2)
    ]
    run = Run.build(parse_scenario(doc, "<plates>", ROOT))
    plan = run.plan()
    crossings = [45.0 - 40.0, 45.0 - 39.2]  # arc lengths where the path meets the plates
    assert not plan.complete
    for g in plan.gaps:
        if g.reason == NodeStatus.SEARCH_MISSED:
            assert not any(g.t_start < t < g.t_end for t in crossings), g
    for t in crossings:  # and each crossing is in a gap: nothing covers it
        assert any(g.t_start <= t <= g.t_end for g in plan.gaps), t
