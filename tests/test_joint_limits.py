"""Joint limits end to end: continuous joints (a range of 2 pi or more) and hard limits.

``analytic_3r`` treats a joint whose range spans a full turn as continuous: the planner
compares it modulo 2 pi and unwraps it along a stage, and ``urdf()`` writes it as a
``continuous`` joint. A narrower range is a hard limit that every planned joint angle
respects. The scenario: an arc of 5.8 rad around a base confined to a small floor region,
so that joint 1 has to sweep more than its [-2, 2] rad range.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from baseloc_core.config import parse_scenario
from baseloc_core.scenario import Run
from baseloc_core.types import Plan, continuous_joints
from baseloc_core.verify import verify_plan

from .conftest import wenger_robot

NARROW_Q1 = ([-2.0, -math.pi, -math.pi], [2.0, math.pi, math.pi])
FREE = ([-math.pi] * 3, [math.pi] * 3)


def _scenario(lower: list[float], upper: list[float]) -> dict[str, Any]:
    angles = np.linspace(-2.9, 2.9, 59)
    arc = [[3.0 * math.cos(a), 3.0 * math.sin(a), 1.2] for a in angles]
    return {
        "name": "arc",
        "robot": wenger_robot(joint_lower=lower, joint_upper=upper),
        "environment": {
            "obstacles": [],
            "floor_region": {"polygon": [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]},
        },
        "task": {"polyline": arc},
        "encoder": {"plugin": "octree", "params": {"cell_size_m": 0.25}},
        "planner": {"evaluations_per_state": 30, "screening_points": 12},
    }


def _plan(limits: tuple[list[float], list[float]]) -> tuple[Run, Plan]:
    run = Run.build(parse_scenario(_scenario(*limits), "<joint limits>", Path(".")))
    return run, run.plan()


@pytest.fixture(scope="module")
def narrow() -> tuple[Run, Plan]:
    return _plan(NARROW_Q1)


def test_every_planned_joint_angle_is_within_narrow_limits(narrow: tuple[Run, Plan]) -> None:
    run, plan = narrow
    assert plan.complete and len(plan.stages) >= 2  # one base cannot sweep 5.8 rad
    lower, upper = run.robot.joint_limits
    assert continuous_joints(lower, upper).tolist() == [False, True, True]
    for st in plan.stages:
        assert np.all(st.joint_path[:, 0] >= -2.0) and np.all(st.joint_path[:, 0] <= 2.0)
    check = verify_plan(
        plan, run.robot, run.collision, run.cells, run.scenario.capability.continuity_gain_rad_per_m
    )
    assert check["ok"] and all(s["limit_violations"] == 0 for s in check["stages"])


def test_the_limit_binds_continuous_joint_1_goes_beyond() -> None:
    """With joint 1 continuous the same task is planned with angles outside [-2, 2], so
    the narrow test above is not passing vacuously; unwrapped angles may leave [-pi, pi]."""
    run, plan = _plan(FREE)
    assert plan.complete
    lower, upper = run.robot.joint_limits
    assert continuous_joints(lower, upper).all()
    q1 = np.concatenate([st.joint_path[:, 0] for st in plan.stages])
    assert np.abs(q1).max() > 2.0
    steps = np.concatenate(
        [np.abs(np.diff(st.joint_path, axis=0)).max(axis=1) for st in plan.stages]
    )
    assert steps.max() < math.pi  # unwrapped: no jump of a full turn inside a stage


def _joint_types(urdf_xml: str) -> dict[str, tuple[str, Any]]:
    out = {}
    for joint in ET.fromstring(urdf_xml).iter("joint"):
        limit = joint.find("limit")
        bounds = None
        if limit is not None and "lower" in limit.attrib:
            bounds = (float(limit.attrib["lower"]), float(limit.attrib["upper"]))
        out[joint.attrib["name"]] = (joint.attrib["type"], bounds)
    return out


def test_urdf_export_agrees_with_the_planner(narrow: tuple[Run, Plan]) -> None:
    run, _ = narrow
    types = _joint_types(run.robot.urdf().urdf_xml)
    assert types["joint1"] == ("revolute", (-2.0, 2.0))
    assert types["joint2"] == types["joint3"] == ("continuous", None)
    free = Run.build(parse_scenario(_scenario(*FREE), "<joint limits>", Path(".")))
    assert {k: v[0] for k, v in _joint_types(free.robot.urdf().urdf_xml).items()} == {
        "joint1": "continuous",
        "joint2": "continuous",
        "joint3": "continuous",
        "tool_joint": "fixed",
    }


def test_pinocchio_reads_the_export_with_the_same_continuous_joints(
    narrow: tuple[Run, Plan], tmp_path: Path
) -> None:
    pytest.importorskip("pinocchio")
    from baseloc_core.registry import load_plugin

    analytic = narrow[0].robot
    desc = analytic.urdf()
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(desc.urdf_xml)
    numerical = load_plugin(
        "baseloc.kinematic_models",
        "pinocchio",
        {"urdf": str(urdf), "tool_frame": desc.tool_frame, "task": "position"},
    )
    lower, upper = numerical.joint_limits
    np.testing.assert_array_equal(
        continuous_joints(lower, upper), continuous_joints(*analytic.joint_limits)
    )
    assert (lower[0], upper[0]) == (-2.0, 2.0)
    q = np.array([[1.9, 2.5, -3.0], [-1.5, -3.1, 3.1]])
    np.testing.assert_allclose(numerical.forward(q), analytic.forward(q), atol=1e-12)


def _ur5_joint_limited(motion_check: bool) -> dict[str, Any]:
    """A UR5 whose joints stop at +-pi, welding a 1.2 m seam tool-down, with a wall that
    puts its base where joint 1 works near +-pi."""
    return {
        "name": "ur5_jl",
        "robot": {
            "plugin": "pinocchio",
            "params": {
                "robot": "ur5_joint_limited",
                "task": "pose",
                "mount": {"xyz_m": [0.0, 0.0, 0.75]},
            },
            "footprint": {"length_m": 0.5, "width_m": 0.4, "height_m": 0.6},
        },
        "collision": {"plugin": "coal"},
        "environment": {
            "obstacles": [
                {"kind": "box", "name": "wall", "center": [0.6, 0, 1], "size": [0.6, 4, 2]}
            ]
        },
        "task": {"polyline": [[0, -0.6, 0.87], [0, 0.6, 0.87]], "tool_rpy": [math.pi, 0, 0]},
        "encoder": {"plugin": "octree", "params": {"cell_size_m": 0.05}},
        "capability": {"continuity_gain_rad_per_m": 20.0, "motion_check": motion_check},
        "optimizer": {
            "plugin": "nelder_mead",
            "params": {"n_starts": 1, "initial_step": 0.15, "xatol": 0.005},
        },
        "planner": {"n_states": 2, "evaluations_per_state": 20, "screening_points": 8},
    }


@pytest.mark.parametrize("motion_check", [True, False])
def test_stops_at_plus_minus_pi_are_not_wrapped_across(motion_check: bool) -> None:
    """The planner must not join +3.1 and -3.1 rad of a joint that stops at +-pi as
    neighbours (that is almost a full turn), so the plan stays inside the URDF limits,
    complete and verified, with or without the motion check."""
    doc = _ur5_joint_limited(motion_check)
    run = Run.build(parse_scenario(doc, "<ur5 joint limited>", Path(".")))
    assert not run.robot.continuous_joints.any()
    plan = run.plan()
    assert plan.complete
    lower, upper = run.robot.joint_limits
    for st in plan.stages:
        rows = [st.joint_path] + ([st.motion_q] if st.motion_q is not None else [])
        for q in rows:
            assert np.all(q >= lower - 1e-9) and np.all(q <= upper + 1e-9)
    assert run.verify(plan)["ok"]


def test_verification_checks_the_tool_orientation_of_pose_tasks() -> None:
    """Turning the UR5's last joint keeps the tool point (it lies on that axis) but not the
    tool orientation: verification must see it, in the cell joint path and the motion."""
    from dataclasses import replace

    run = Run.build(parse_scenario(_ur5_joint_limited(True), "<ur5>", Path(".")))
    plan = run.plan()
    report = run.verify(plan)
    assert report["ok"] and report["stages"][0]["max_orientation_error_rad"] < 1e-6
    st = plan.stages[0]
    assert st.motion_q is not None
    turn = np.zeros(run.robot.dof)
    turn[-1] = 0.1
    bad = replace(st, joint_path=st.joint_path + turn, motion_q=st.motion_q + turn)
    report = run.verify(replace(plan, stages=[bad]))
    row = report["stages"][0]
    assert not report["ok"]
    assert row["max_position_error_m"] < 1e-6  # the point is still reached...
    assert row["max_orientation_error_rad"] == pytest.approx(0.1, abs=1e-6)  # ...not the pose
    assert row["motion"]["max_orientation_error_rad"] == pytest.approx(0.1, abs=1e-6)


def test_pose_task_on_a_five_joint_arm_is_refused() -> None:
    from baseloc_core.errors import ConfigError
    from baseloc_core.registry import load_plugin

    with pytest.raises(ConfigError, match=r"has 5 joints .* fewer than the 6 a pose task needs"):
        load_plugin("baseloc.kinematic_models", "pinocchio", {"robot": "so101", "task": "pose"})
