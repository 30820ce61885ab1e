"""The motion check: stages re-tracked densely between cell points, intervals cut to what
passes, and what loses all cover reported as a gap with its reason."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from baseloc_core.config import parse_scenario
from baseloc_core.environment import Environment
from baseloc_core.motion import MotionChecker, MotionSettings
from baseloc_core.registry import load_plugin
from baseloc_core.scenario import Run, load_builtin
from baseloc_core.types import IKTargets, NodeStatus, Plan, invert_transform

from .conftest import ROOT, wenger_robot

_PROBE: dict[str, Any] = {}


@pytest.fixture(scope="module")
def paper() -> tuple[Run, Plan]:
    """The paper scenario planned without the motion check (cell points only)."""
    sc = load_builtin()
    sc = sc.model_copy(
        update={"capability": sc.capability.model_copy(update={"motion_check": False})}
    )
    run = Run.build(sc)
    return run, run.plan()


def _link_points(run: Run, q: np.ndarray, base: Any) -> np.ndarray:
    """World positions of points along every capsule axis, ``(m, shapes * 5, 3)``."""
    geo = run.robot.geometry()
    frames = run.robot.link_frames(q)  # (m, F, 4, 4) in the arm frame
    world_T_arm = base.transform() @ run.robot.mount
    out = []
    for shape in geo.shapes:
        if shape.kind != "capsule":
            continue
        for s in np.linspace(0.0, 1.0, 5):
            p = (1 - s) * np.asarray(shape.p0) + s * np.asarray(shape.p1)
            f = frames[:, shape.frame]
            out.append(np.einsum("mij,j->mi", f[:, :3, :3], p) + f[:, :3, 3])
    pts = np.stack(out, axis=1)
    return pts @ world_T_arm[:3, :3].T + world_T_arm[:3, 3]


def test_dense_motion_of_the_paper_plan(paper: tuple[Run, Plan]) -> None:
    run, plan = paper
    checked = MotionChecker(run.robot, run.collision, run.path, run.cells).check_plan(plan)
    assert checked.complete and len(checked.stages) == len(plan.stages)
    settings = MotionSettings()
    for st in checked.stages:
        assert st.motion_t is not None and st.motion_q is not None
        t, q = st.motion_t, st.motion_q
        assert t[0] == st.t_start and t[-1] == st.t_end and np.all(np.diff(t) > 0)
        # every sample reproduces the path at its arc length, in the arm frame
        arm_T_world = invert_transform(st.base.transform() @ run.robot.mount)
        target = run.path.point_at(t) @ arm_T_world[:3, :3].T + arm_T_world[:3, 3]
        assert np.abs(run.robot.forward(q)[:, :3, 3] - target).max() < 1e-9
        assert not run.collision.in_collision(q, st.base).any()
        assert np.abs(np.diff(q, axis=0)).max() <= settings.jump_rad
        # the cell points' joint vectors are among the samples (the same branch)
        for row in st.joint_path:
            assert np.abs(q - row).max(axis=1).min() < 1e-9
    # the planner's intervals are cell edges; the checked ones lie inside them
    for a, b in zip(plan.stages, checked.stages, strict=True):
        assert a.t_start - 1e-12 <= b.t_start and b.t_end <= a.t_end + 1e-12


def test_collision_between_cell_points_cuts_the_stage(paper: tuple[Run, Plan]) -> None:
    """A small ball the arm sweeps through between two cell points: the planner's cell
    checks miss it, the motion check finds it, cuts the stage and reports the gap."""
    run, plan = paper
    free = MotionChecker(run.robot, run.collision, run.path, run.cells).check_plan(plan)
    radius = 0.03
    probe = None
    for st in free.stages:
        assert st.motion_q is not None and st.motion_t is not None
        cell_pts = _link_points(run, st.joint_path, st.base).reshape(-1, 3)
        dense = _link_points(run, st.motion_q, st.base)
        inner = (st.motion_t > st.t_start + 0.5) & (st.motion_t < st.t_end - 0.5)
        for i in np.nonzero(inner)[0]:
            for p in dense[i]:
                if np.linalg.norm(cell_pts - p, axis=1).min() > 0.1 + radius + 0.05:
                    probe = (st, p, float(st.motion_t[i]))
                    break
            if probe is not None:
                break
        if probe is not None:
            break
    assert probe is not None, "no link point between cell points far from every cell pose"
    stage, centre, t_hit = probe
    env = run.scenario.environment.model_dump()
    env["obstacles"].append(
        {"kind": "sphere", "name": "probe", "center": centre.tolist(), "radius": radius}
    )
    _PROBE["env"] = env
    collision = load_plugin("baseloc.collision_backends", "primitives", {})
    collision.prepare(run.robot, run.scenario.robot.footprint, Environment.model_validate(env))
    # what the planner checks, one pose per cell, is still free ...
    for st in plan.stages:
        assert not collision.in_collision(st.joint_path, st.base).any()
    # ... but the motion between them is not
    checked = MotionChecker(run.robot, collision, run.path, run.cells).check_plan(plan)
    new = next(s for s in checked.stages if s.index == stage.index)
    assert not (new.t_start <= t_hit <= new.t_end)
    assert new.motion_q is not None
    assert not collision.in_collision(new.motion_q, new.base).any()
    hits = [g for g in checked.gaps if g.reason == NodeStatus.COLLISION]
    if hits:  # not covered by a neighbouring stage: a gap with its reason
        assert not checked.complete
        assert any(g.t_start <= t_hit + 0.05 and g.t_end >= t_hit - 0.05 for g in hits)
        assert "between the cell points" in hits[0].detail


def test_end_beyond_reach_is_cut_exactly() -> None:
    """A path that climbs past the arm's highest point. The planner stops at the last cell
    whose point it can reach; a stage claimed up to the next cell's far edge (as a cell
    edge claim would be) is cut back by the motion check to where IK really ends."""
    doc = {
        "name": "climb",
        "robot": wenger_robot(),
        "task": {"polyline": [[1.5, 0, 1.2], [1.5, 0, 1.2 + 4.6]]},
        "encoder": {"plugin": "octree", "params": {"cell_size_m": 0.2}},
        "planner": {"max_stages": 2},
    }
    run = Run.build(parse_scenario(doc, "<climb>", ROOT))
    plan = run.plan()
    assert not plan.complete
    assert max(plan.gaps, key=lambda g: g.t_end).reason == NodeStatus.OUT_OF_REACH
    last = max(plan.stages, key=lambda s: s.t_end)
    arm_T_world = invert_transform(last.base.transform() @ run.robot.mount)

    def reachable(t: float) -> bool:
        p = run.path.point_at(np.array([t])) @ arm_T_world[:3, :3].T + arm_T_world[:3, 3]
        return bool(run.robot.solve_ik(IKTargets(p)).valid.any())

    beyond = int(np.searchsorted(run.cells.t_hi, last.t_end + 1e-9))  # the next cell
    claimed = replace(last, t_end=float(run.cells.t_hi[beyond]))
    assert not reachable(claimed.t_end)
    over = replace(plan, stages=[claimed], gaps=[])
    checked = MotionChecker(run.robot, run.collision, run.path, run.cells).check_plan(over)
    end = checked.stages[0].t_end
    assert last.t_end - 1e-9 <= end < claimed.t_end
    assert reachable(end) and not reachable(end + 0.01)  # within 1 cm of the true end
    gap = checked.gaps[-1]
    assert gap.reason == NodeStatus.OUT_OF_REACH and "cannot reach" in gap.detail
    assert gap.t_start == pytest.approx(end) and gap.t_end == pytest.approx(claimed.t_end)


def test_joints_with_stops_are_shifted_by_whole_turns_into_their_limits() -> None:
    """A joint compared modulo 2 pi but with real stops (a UR joint limited to +-2 pi):
    the stage is moved by whole turns into the limits; a joint without stops is not."""
    from types import SimpleNamespace

    two_pi = 2 * np.pi
    robot = SimpleNamespace(
        joint_limits=(np.array([-two_pi, -np.pi]), np.array([two_pi, np.pi])),
        continuous_joints=np.array([False, True]),
        task_mode="position",
    )
    checker = MotionChecker(robot, None, None, None)  # type: ignore[arg-type]
    q = np.array([[-7.0, 4.0], [-6.6, 4.2], [-6.4, 4.4]])  # joint 1 below -2 pi
    is_cell = np.array([True, False, True])
    shift = checker._turns(q, is_cell)
    assert shift[0] == pytest.approx(two_pi) and shift[1] == 0.0
    assert checker.within_limits(q + shift).all()
    assert not checker.within_limits(q).any()
    # a path longer than the range cannot fit: the shift keeps the cell points inside
    long = np.array([[-6.0, 0.0], [0.0, 0.0], [6.0, 0.0], [8.0, 0.0]])
    shift = checker._turns(long, np.array([True, True, True, False]))
    assert shift[0] == 0.0
    assert checker.within_limits(long + shift).tolist() == [True, True, True, False]


def test_planner_avoids_a_collision_between_cell_points(paper: tuple[Run, Plan]) -> None:
    """With the motion check inside the DP, the ball of the test above is planned around:
    every stage's motion is free of it, and the plan is complete."""
    if "env" not in _PROBE:
        test_collision_between_cell_points_cuts_the_stage(paper)
    sc = load_builtin()
    sc = sc.model_copy(update={"environment": Environment.model_validate(_PROBE["env"])})
    run = Run.build(sc)
    plan = run.plan()
    assert plan.complete, [(g.t_start, g.t_end, g.detail) for g in plan.gaps]
    for st in plan.stages:
        assert st.motion_q is not None
        assert not run.collision.in_collision(st.motion_q, st.base).any()
