"""Checking a plan after the fact, with the scenario's own models.

Every stage's joint path must reproduce its path points by forward kinematics, be free of
collisions, stay within the limits of every joint with stops (all but continuous joints)
and move by no more than the continuity bound between consecutive cells. When the plan
went through the motion check, its dense samples must also reproduce the path at their arc
lengths, be collision-free and move by no more than the jump bound between samples. The
result goes into ``plan.json`` so that a plan never claims coverage that was not checked.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from baseloc_core.capability import joint_step, modulo_turn
from baseloc_core.interfaces import CollisionBackend, KinematicModel
from baseloc_core.types import FloatArray, IntArray, Plan, TaskCells, TaskPath, invert_transform


def verify_plan(
    plan: Plan,
    robot: KinematicModel,
    collision: CollisionBackend,
    cells: TaskCells,
    gain_rad_per_m: float,
    tolerance_m: float = 1e-6,
    path: TaskPath | None = None,
    motion_jump_rad: float | None = None,
    tolerance_rad: float = 1e-6,
) -> dict[str, Any]:
    """Per-stage checks of a plan, and whether they all pass.

    Returns
    -------
    dict
        ``{"ok": bool, "stages": [{"index", "max_position_error_m",
        "max_orientation_error_rad" (pose tasks; 0 otherwise), "collisions",
        "limit_violations", "max_joint_step_rad", "step_bound_rad", "ok"}]}``; with
        ``path`` and ``motion_jump_rad``, stages carrying motion samples also report
        ``"motion": {"samples", "max_position_error_m", "collisions", "limit_violations",
        "max_step_rad", "step_bound_rad", "covers_interval"}``.
    """
    lower, upper = robot.joint_limits
    wraps = modulo_turn(robot)
    limited = ~np.asarray(robot.continuous_joints, dtype=bool)  # joints with stops

    def outside(q: FloatArray) -> int:
        """Joint values of ``q`` beyond the limits of joints with stops (1e-9 rad slack)."""
        ql = q[:, limited]
        return int(np.count_nonzero((ql < lower[limited] - 1e-9) | (ql > upper[limited] + 1e-9)))

    out = []
    for st in plan.stages:
        q = st.joint_path
        world_T_arm = st.base.transform() @ robot.mount
        inv = invert_transform(world_T_arm)
        targets = cells.points[st.cells] @ inv[:3, :3].T + inv[:3, 3]
        fk = robot.forward(q)
        err = np.linalg.norm(fk[:, :3, 3] - targets, axis=1)
        rot_err = _rotation_error(fk, cells.rotations, st.cells, world_T_arm, robot)
        hits = int(np.count_nonzero(collision.in_collision(q, st.base)))
        violations = outside(q)
        steps = joint_step(q[:-1], q[1:], wraps) if len(q) > 1 else np.zeros(0)
        bound = gain_rad_per_m * float(np.max(cells.sizes[st.cells]))
        max_step = float(steps.max()) if steps.size else 0.0
        ok = bool(
            err.max() <= tolerance_m
            and rot_err <= tolerance_rad
            and hits == 0
            and violations == 0
            and max_step <= bound + 1e-12
        )
        row: dict[str, Any] = {
            "index": st.index,
            "max_position_error_m": float(err.max()),
            "max_orientation_error_rad": rot_err,
            "collisions": hits,
            "limit_violations": violations,
            "max_joint_step_rad": max_step,
            "step_bound_rad": bound,
        }
        if st.motion_t is not None and st.motion_q is not None and path is not None:
            mq, mt = st.motion_q, st.motion_t
            m_targets = path.point_at(mt) @ inv[:3, :3].T + inv[:3, 3]
            m_fk = robot.forward(mq)
            m_err = np.linalg.norm(m_fk[:, :3, 3] - m_targets, axis=1)
            m_rot = path.rotation_at(mt)
            m_rot_err = _rotation_error(m_fk, m_rot, np.arange(len(mt)), world_T_arm, robot)
            m_steps = np.abs(np.diff(mq, axis=0)).max(axis=1) if len(mq) > 1 else np.zeros(0)
            m_limits = outside(mq)
            m_bound = float(motion_jump_rad) if motion_jump_rad is not None else np.inf
            motion = {
                "samples": len(mt),
                "max_position_error_m": float(m_err.max()),
                "max_orientation_error_rad": m_rot_err,
                "collisions": int(np.count_nonzero(collision.in_collision(mq, st.base))),
                "limit_violations": m_limits,
                "max_step_rad": float(m_steps.max()) if m_steps.size else 0.0,
                "step_bound_rad": m_bound,
                "covers_interval": bool(
                    abs(mt[0] - st.t_start) <= 1e-9 and abs(mt[-1] - st.t_end) <= 1e-9
                ),
            }
            row["motion"] = motion
            ok = ok and bool(
                motion["max_position_error_m"] <= tolerance_m
                and m_rot_err <= tolerance_rad
                and motion["collisions"] == 0
                and m_limits == 0
                and motion["max_step_rad"] <= m_bound + 1e-12
                and motion["covers_interval"]
            )
        row["ok"] = ok
        out.append(row)
    return {"ok": all(s["ok"] for s in out), "stages": out}


def _rotation_error(
    fk: FloatArray,
    world_rotations: FloatArray | None,
    rows: IntArray,
    world_T_arm: FloatArray,
    robot: KinematicModel,
) -> float:
    """Largest angle (radians) between the tool orientation reached and the one asked for,
    for pose tasks; 0 for position tasks."""
    if robot.task_mode != "pose" or world_rotations is None or len(fk) == 0:
        return 0.0
    target = np.einsum("ij,njk->nik", world_T_arm[:3, :3].T, world_rotations[rows])
    rel = np.einsum("nji,njk->nik", fk[:, :3, :3], target)
    cos = (np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0
    skew = np.stack(
        [rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0], rel[:, 1, 0] - rel[:, 0, 1]],
        axis=1,
    )
    sin = 0.5 * np.linalg.norm(skew, axis=1)
    return float(np.arctan2(sin, cos).max())  # accurate for small angles, unlike arccos
