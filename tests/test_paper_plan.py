"""The paper scenario, planned and then checked independently of the planner.

The checks rebuild everything from the plan and the scenario: forward kinematics of the
analytic model at each cell, collisions with Coal directly on the arm's capsules (not
through either collision backend), joint limits, and continuity re-verified by solving IK
on a path eight times denser than the cells and following the branch sub-step by sub-step.
"""

from __future__ import annotations

import math

import coal
import numpy as np
import pytest

from baseloc_core.capability import joint_step, wraps_full_turn
from baseloc_core.config import load_scenario
from baseloc_core.environment import (
    BoxObstacle,
    CapsuleObstacle,
    CylinderObstacle,
    Environment,
    Footprint,
    SphereObstacle,
)
from baseloc_core.motion import MotionSettings
from baseloc_core.scenario import Run, load_builtin
from baseloc_core.types import BasePose, IKTargets, Plan, invert_transform

from .conftest import EXAMPLES


@pytest.fixture(scope="module")
def paper() -> tuple[Run, Plan]:
    run = Run.build(load_builtin())
    return run, run.plan()


@pytest.fixture(scope="module")
def paper_free() -> tuple[Run, Plan]:
    run = Run.build(load_scenario(EXAMPLES / "paper_1996_free.yaml"))
    return run, run.plan()


def _tf(m: np.ndarray) -> coal.Transform3s:
    return coal.Transform3s(np.ascontiguousarray(m[:3, :3]), np.ascontiguousarray(m[:3, 3]))


def _coal_obstacles(env: Environment) -> list[tuple[coal.CollisionGeometry, coal.Transform3s]]:
    out = []
    for ob in env.obstacles:
        if isinstance(ob, BoxObstacle):
            out.append((coal.Box(*ob.size), _tf(ob.transform())))
        elif isinstance(ob, CylinderObstacle):
            out.append((coal.Cylinder(ob.radius, ob.length), _tf(ob.transform())))
        elif isinstance(ob, SphereObstacle):
            out.append((coal.Sphere(ob.radius), _tf(ob.transform())))
        elif isinstance(ob, CapsuleObstacle):
            out.append((coal.Capsule(ob.radius, ob.length), _tf(ob.transform())))
        else:  # pragma: no cover - the paper scenario has none
            raise AssertionError(ob.kind)
    if env.floor_collision:
        out.append((coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0), coal.Transform3s()))
    return out


def _capsule(a: np.ndarray, b: np.ndarray, r: float) -> tuple[coal.Capsule, coal.Transform3s]:
    axis = b - a
    length = float(np.linalg.norm(axis))
    z = axis / length
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    rot = np.column_stack([x, np.cross(z, x), z])
    return coal.Capsule(r, length), coal.Transform3s(rot, (a + b) / 2)


def _collides(g1, t1, g2, t2) -> bool:  # type: ignore[no-untyped-def]
    res = coal.CollisionResult()
    return coal.collide(g1, t1, g2, t2, coal.CollisionRequest(), res) > 0


def _arm_collides(run: Run, q: np.ndarray, base: BasePose) -> list[str]:
    """Coal, directly: the arm's capsules vs obstacles, floor, base body, and self pairs."""
    robot = run.robot
    geo = robot.geometry()
    world_arm = base.transform() @ robot.mount
    frames = robot.link_frames(q[None])[0]
    caps = []
    for shape in geo.shapes:
        f = world_arm @ frames[shape.frame]
        a = f[:3, :3] @ np.asarray(shape.p0) + f[:3, 3]
        b = f[:3, :3] @ np.asarray(shape.p1) + f[:3, 3]
        caps.append(_capsule(a, b, shape.radius))
    hits = []
    obstacles = _coal_obstacles(run.scenario.environment)
    fp: Footprint = run.scenario.robot.footprint
    body = (coal.Box(*fp.size), _tf(fp.box_transform(base.transform())))
    for i, (g, t) in enumerate(caps):
        for j, (og, ot) in enumerate(obstacles):
            if _collides(g, t, og, ot):
                hits.append(f"shape {i} x obstacle {j}")
        if i not in geo.base_shapes and _collides(g, t, *body):
            hits.append(f"shape {i} x base body")
    for i, j in geo.self_collision_pairs:
        if _collides(*caps[i], *caps[j]):
            hits.append(f"self {i} x {j}")
    return hits


def _targets(run: Run, base: BasePose, pts: np.ndarray) -> np.ndarray:
    arm_world = invert_transform(base.transform() @ run.robot.mount)
    return pts @ arm_world[:3, :3].T + arm_world[:3, 3]


def test_paper_plan_complete_in_at_most_six_stops(paper: tuple[Run, Plan]) -> None:
    run, plan = paper
    assert plan.complete and plan.coverage == 1.0 and not plan.gaps
    assert 1 <= len(plan.stages) <= 6
    assert plan.stages[0].t_start == 0.0
    assert plan.stages[-1].t_end == pytest.approx(run.cells.path_length)


def test_consecutive_stages_overlap_or_meet(paper: tuple[Run, Plan]) -> None:
    _, plan = paper
    for a, b in zip(plan.stages, plan.stages[1:], strict=False):
        assert b.t_start <= a.t_end + 1e-12


def test_fk_reproduces_path_points(paper: tuple[Run, Plan]) -> None:
    run, plan = paper
    for st in plan.stages:
        targets = _targets(run, st.base, run.cells.points[st.cells])
        reached = run.robot.forward(st.joint_path)[:, :3, 3]
        assert np.abs(reached - targets).max() <= 1e-6


def test_joint_limits(paper: tuple[Run, Plan]) -> None:
    run, plan = paper
    lower, upper = run.robot.joint_limits
    limited = ~wraps_full_turn(lower, upper)
    for st in plan.stages:
        q = st.joint_path[:, limited]
        assert np.all(q >= lower[limited]) and np.all(q <= upper[limited])


def test_collision_free_with_coal_directly(paper: tuple[Run, Plan]) -> None:
    run, plan = paper
    for st in plan.stages:
        assert run.collision.footprint_free(st.base)
        for q in st.joint_path:
            assert not _arm_collides(run, q, st.base), (st.index, q)


def test_motion_between_cells_checked_with_coal_directly(paper: tuple[Run, Plan]) -> None:
    """The dense motion of every stage (the motion check's samples) follows the path at its
    arc lengths, covers the whole stage interval, moves in small steps and is free when
    its capsules are checked with Coal directly, between the cell points too."""
    run, plan = paper
    for st in plan.stages:
        assert st.motion_t is not None and st.motion_q is not None
        assert st.motion_t[0] == st.t_start and st.motion_t[-1] == st.t_end
        targets = _targets(run, st.base, run.path.point_at(st.motion_t))
        assert np.abs(run.robot.forward(st.motion_q)[:, :3, 3] - targets).max() <= 1e-6
        assert np.abs(np.diff(st.motion_q, axis=0)).max() <= MotionSettings().jump_rad
        for q in st.motion_q:
            assert not _arm_collides(run, q, st.base), (st.index, q)


def test_no_joint_space_jump_on_a_denser_path(paper: tuple[Run, Plan]) -> None:
    """Between consecutive cells, follow the branch through 8 sub-steps by IK."""
    run, plan = paper
    robot, cells, path = run.robot, run.cells, run.path
    lower, upper = robot.joint_limits
    wraps = wraps_full_turn(lower, upper)
    worst = 0.0
    for st in plan.stages:
        for k in range(len(st.cells) - 1):
            i, j = st.cells[k], st.cells[k + 1]
            ts = np.linspace(cells.t_ref[i], cells.t_ref[j], 9)
            sols = robot.solve_ik(IKTargets(_targets(run, st.base, path.point_at(ts))))
            q = st.joint_path[k]
            sign = robot.singularity_sign(q[None])[0]
            for n in range(1, 9):
                cand = sols.q[n][sols.valid[n]]
                steps = joint_step(q[None], cand, wraps)
                best = int(np.argmin(steps))
                worst = max(worst, float(steps[best]))
                assert steps[best] < 0.25, f"stage {st.index}: jump of {steps[best]:.3f} rad"
                q = cand[best]
                assert robot.singularity_sign(q[None])[0] == sign, "crossed a singularity"
            end_gap = float(joint_step(q, st.joint_path[k + 1], wraps))
            assert end_gap < 1e-6, f"stage {st.index}: dense branch ends elsewhere ({end_gap})"
    assert worst < 0.25


def test_obstacles_matter(paper: tuple[Run, Plan], paper_free: tuple[Run, Plan]) -> None:
    _, cluttered = paper
    _, free = paper_free
    assert free.complete
    fewer = len(free.stages) < len(cluttered.stages)
    moved = any(
        math.hypot(a.base.x - b.base.x, a.base.y - b.base.y) > 0.5
        for a, b in zip(free.stages, cluttered.stages, strict=False)
    )
    assert fewer or moved


def test_same_seed_same_plan(paper: tuple[Run, Plan]) -> None:
    _run, plan = paper
    again = Run.build(load_builtin()).plan()
    assert [s.base for s in again.stages] == [s.base for s in plan.stages]
    assert all(
        np.array_equal(a.joint_path, b.joint_path)
        for a, b in zip(again.stages, plan.stages, strict=True)
    )
