"""Checking a plan after the fact, with the scenario's own models.

Every stage's joint path must reproduce its path points by forward kinematics, be free of
collisions, stay within the joint limits and move by no more than the continuity bound
between consecutive cells. The result goes into ``plan.json`` so that a plan never claims
coverage that was not checked.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from baseloc_core.capability import joint_step, wraps_full_turn
from baseloc_core.interfaces import CollisionBackend, KinematicModel
from baseloc_core.types import Plan, TaskCells, invert_transform


def verify_plan(
    plan: Plan,
    robot: KinematicModel,
    collision: CollisionBackend,
    cells: TaskCells,
    gain_rad_per_m: float,
    tolerance_m: float = 1e-6,
) -> dict[str, Any]:
    """Per-stage checks of a plan, and whether they all pass.

    Returns
    -------
    dict
        ``{"ok": bool, "stages": [{"index", "max_position_error_m", "collisions",
        "limit_violations", "max_joint_step_rad", "step_bound_rad", "ok"}]}``.
    """
    lower, upper = robot.joint_limits
    wraps = wraps_full_turn(lower, upper)
    out = []
    for st in plan.stages:
        q = st.joint_path
        world_T_arm = st.base.transform() @ robot.mount
        targets = cells.points[st.cells] @ invert_transform(world_T_arm)[:3, :3].T
        targets += invert_transform(world_T_arm)[:3, 3]
        err = np.linalg.norm(robot.forward(q)[:, :3, 3] - targets, axis=1)
        hits = int(np.count_nonzero(collision.in_collision(q, st.base)))
        tol = 1e-9
        limited = ~wraps
        violations = int(
            np.count_nonzero(
                (q[:, limited] < lower[limited] - tol) | (q[:, limited] > upper[limited] + tol)
            )
        )
        steps = joint_step(q[:-1], q[1:], wraps) if len(q) > 1 else np.zeros(0)
        bound = gain_rad_per_m * float(np.max(cells.sizes[st.cells]))
        max_step = float(steps.max()) if steps.size else 0.0
        ok = bool(
            err.max() <= tolerance_m and hits == 0 and violations == 0 and max_step <= bound + 1e-12
        )
        out.append(
            {
                "index": st.index,
                "max_position_error_m": float(err.max()),
                "collisions": hits,
                "limit_violations": violations,
                "max_joint_step_rad": max_step,
                "step_bound_rad": bound,
                "ok": ok,
            }
        )
    return {"ok": all(s["ok"] for s in out), "stages": out}
