"""Benchmark cases: scenes built from the shipped plugins, shared by run.py and tests."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from baseloc_core.capability import (
    CapabilityEvaluator,
    ContinuityRule,
    ReferenceCapabilityEvaluator,
)
from baseloc_core.environment import BoxObstacle, Environment, Footprint
from baseloc_core.registry import load_plugin
from baseloc_core.types import BasePose, TaskPath, rpy_matrix


@dataclass
class EvaluationCase:
    """One candidate base and the evaluators to time on it."""

    name: str
    fast: CapabilityEvaluator
    reference: ReferenceCapabilityEvaluator
    base: BasePose
    n_cells: int
    branches: int
    obstacles: int


def base_walk(start: BasePose, count: int, seed: int = 0) -> list[BasePose]:
    """``count`` bases one after the other, as a local search visits them: each a step of
    1 to 2 cm in a new direction from the previous one (yaw fixed), turned back towards
    ``start`` when it would leave the 5 cm disc around it, so the scene stays comparable.
    Every base is new (no evaluator cache can answer) and deterministic (``seed``)."""
    rng = np.random.default_rng(seed)
    x, y, out = start.x, start.y, []
    for _ in range(count):
        step, angle = rng.uniform(0.01, 0.02), rng.uniform(0.0, 2.0 * math.pi)
        dx, dy = step * math.cos(angle), step * math.sin(angle)
        if math.hypot(x + dx - start.x, y + dy - start.y) > 0.05:
            dx, dy = -dx, -dy
        x, y = x + dx, y + dy
        out.append(BasePose(x, y, start.yaw))
    return out


def _encode(points: np.ndarray, cell: float, rotations: np.ndarray | None = None) -> Any:
    enc = load_plugin("baseloc.space_encoders", "octree", {"cell_size_m": cell})
    return enc.encode(TaskPath(points=points, rotations=rotations))


def _cells_near(points_fn: Any, target: int, cell0: float) -> Any:
    """Encode the path with the cell size that gives about ``target`` cells."""
    cell = cell0
    for _ in range(6):
        cells = _encode(points_fn(), cell)
        cell *= len(cells) / target
    return _encode(points_fn(), cell)


def analytic_case(n_cells: int = 1000) -> EvaluationCase:
    """Wenger's arm + primitives: a helix around the base through the 4-solution region
    (4 branches per cell), 10 boxes around it where some branches sweep."""
    robot = load_plugin(
        "baseloc.kinematic_models",
        "analytic_3r",
        {"preset": "wenger_orthogonal", "link_radius_m": 0.05, "mount": {"xyz_m": [0, 0, 1.2]}},
    )

    def helix() -> np.ndarray:
        t = np.linspace(0.0, 1.0, 2000)
        ang = t * 1.6 * math.pi
        return np.column_stack(
            [2.3 * np.cos(ang), 2.3 * np.sin(ang), 1.2 + 0.35 * np.sin(2 * math.pi * t)]
        )

    cells = _cells_near(helix, n_cells, 0.015)
    boxes = [
        BoxObstacle(
            name=f"box {i}",
            center=(2.0 * math.cos(a), 2.0 * math.sin(a), 1.2),
            size=(0.3, 0.3, 0.6),
            rpy=(0.0, 0.0, a),
        )
        for i, a in enumerate(np.linspace(0, 2 * math.pi, 10, endpoint=False) + 0.2)
    ]
    collision = load_plugin("baseloc.collision_backends", "primitives", {})
    collision.prepare(robot, Footprint(), Environment(obstacles=boxes, floor_collision=True))
    rule = ContinuityRule()
    return EvaluationCase(
        "analytic_3r + primitives",
        CapabilityEvaluator(robot, collision, cells, rule),
        ReferenceCapabilityEvaluator(robot, collision, cells, rule),
        BasePose(0.0, 0.0, 0.0),
        len(cells),
        robot.max_solutions,
        len(boxes),
    )


def ur5_case(n_cells: int = 1000) -> EvaluationCase:
    """Pinocchio UR5 in pose mode (tool pointing down) + coal with its collision meshes:
    a 1 m seam on a bench in front of the base (clear of its footprint), 10 boxes around."""
    robot = load_plugin("baseloc.kinematic_models", "pinocchio", {"robot": "ur5", "task": "pose"})
    down = rpy_matrix((math.pi, 0.0, 0.0))

    def seam() -> np.ndarray:
        s = np.linspace(0.0, 1.0, 400)
        return np.column_stack([0.55 + 0.08 * np.sin(3 * s), -0.5 + s, np.full_like(s, 0.9)])

    cell = 0.001
    cells = None
    for _ in range(6):
        pts = seam()
        cells = _encode(pts, cell, np.repeat(down[None], len(pts), axis=0))
        cell *= len(cells) / n_cells
    pts = seam()
    cells = _encode(pts, cell, np.repeat(down[None], len(pts), axis=0))
    rng = np.random.default_rng(3)
    boxes = [
        BoxObstacle(
            name=f"box {i}",
            center=(float(x), float(y), float(z)),
            size=(0.15, 0.15, 0.15),
        )
        for i, (x, y, z) in enumerate(
            zip(
                rng.uniform(-0.6, 0.9, 10),
                rng.uniform(-0.8, 0.8, 10),
                rng.uniform(0.6, 1.8, 10),
                strict=True,
            )
        )
    ]
    bench = BoxObstacle(name="bench", center=(0.75, 0.0, 0.4), size=(0.6, 1.4, 0.8))
    collision = load_plugin("baseloc.collision_backends", "coal", {})
    env = Environment(obstacles=[*boxes, bench], floor_collision=True)
    collision.prepare(robot, Footprint(), env)
    rule = ContinuityRule(gain_rad_per_m=20.0)
    return EvaluationCase(
        "pinocchio UR5 (pose) + coal meshes",
        CapabilityEvaluator(robot, collision, cells, rule),
        ReferenceCapabilityEvaluator(robot, collision, cells, rule),
        BasePose(0.0, 0.0, 0.0),
        len(cells),
        robot.max_solutions,
        len(env.obstacles),
    )


def corridor_scenario(length_m: float) -> dict[str, Any]:
    """The paper's arm along a meandering corridor of ``length_m`` metres, the same every
    25 m (a 15 m leg, then a 10 m turn to the next leg, which runs back), with the same
    clutter density everywhere (a pillar every 12 m, a cabinet every 12 m between)."""
    leg, turn = 15.0, 10.0
    pts = [[0.0, 0.0, 1.2]]
    x, y, direction = 0.0, 0.0, 1.0
    remaining = length_m
    while remaining > 1e-9:
        step = min(leg, remaining)
        x += direction * step
        pts.append([x, y, 1.2])
        remaining -= step
        if remaining > 1e-9:
            step = min(turn, remaining)
            y += step
            pts.append([x, y, 1.2])
            remaining -= step
            direction = -direction
    pts_arr = np.array(pts)
    obstacles: list[dict[str, Any]] = []
    path = TaskPath(points=pts_arr)
    for i, t in enumerate(np.arange(3.0, path.length, 6.0)):
        p = path.point_at(np.array([t - 0.01, t, t + 0.01]))
        tangent = (p[2] - p[0])[:2]
        tangent /= np.linalg.norm(tangent)
        normal = np.array([-tangent[1], tangent[0]])
        side = 1.0 if i % 2 else -1.0
        c = p[1, :2] + side * 2.6 * normal
        if i % 2 == 0:
            obstacles.append(
                {
                    "kind": "cylinder",
                    "name": f"pillar {i}",
                    "center": [*c.tolist(), 1.5],
                    "radius": 0.35,
                    "length": 3.0,
                }
            )
        else:
            yaw = math.atan2(tangent[1], tangent[0])
            obstacles.append(
                {
                    "kind": "box",
                    "name": f"cabinet {i}",
                    "center": [*c.tolist(), 1.25],
                    "size": [2.0, 0.8, 2.5],
                    "rpy": [0.0, 0.0, yaw],
                }
            )
    return {
        "name": f"corridor_{length_m:g}m",
        "robot": {
            "plugin": "analytic_3r",
            "params": {
                "preset": "wenger_orthogonal",
                "link_radius_m": 0.1,
                "mount": {"xyz_m": [0, 0, 1.2]},
            },
            "footprint": {"length_m": 1.2, "width_m": 0.9, "height_m": 0.6},
        },
        "environment": {"obstacles": obstacles},
        "task": {"polyline": pts_arr.tolist()},
        "encoder": {"plugin": "octree", "params": {"cell_size_m": 0.2}},
        "planner": {"first_states_m": [4.5, 4.0, 3.5, 3.0], "alpha_min_m": 3.5, "alpha_max_m": 4.5},
    }


def ur5_pinocchio_loop(case: EvaluationCase, base: BasePose | None = None) -> None:
    """The work of one ``case.fast`` evaluation at ``base`` (default ``case.base``), the
    way a user would write it without baseloc's batching: a Python loop over cells,
    starts and configurations, each step one plain Pinocchio call.

    Per cell within ``reach_m`` of the arm base: damped least squares (the fast path's
    Levenberg-Marquardt: damping, budgets, trust region, stopping tolerance, 1e-9 check,
    duplicates modulo 2 pi) with ``pin.forwardKinematics``, ``pin.updateFramePlacement``
    and ``pin.computeFrameJacobian`` from the evaluator's seeds (the solutions at the
    base it evaluated last, as the fast path gets them), then, where fewer than ``k``
    solutions are found, from the model's multi-start set; ``pin.computeCollisions`` per
    solution on the coal backend's own world (arm meshes, obstacles, floor, footprint,
    the same pairs); the sign of ``det J``; the greedy linking of consecutive cells. The
    base's footprint test is left out: the loop always does the whole work.
    """
    pinocchio_loop_map(case, base)


def pinocchio_loop_map(
    case: EvaluationCase, base: BasePose | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``ur5_pinocchio_loop``'s result at ``base`` (default ``case.base``): solutions
    ``(c, k, dof)`` (NaN where none), free flags ``(c, k)`` and links ``(c - 1, k)`` (the
    next cell's node, -1 where none)."""
    import pinocchio as pin

    from baseloc_core.capability import joint_step
    from baseloc_plugins.collision.coal_backend import CoalBackend
    from baseloc_plugins.kinematics import _pin_branches as branches
    from baseloc_plugins.kinematics import _pin_newton as newton
    from baseloc_plugins.kinematics.pinocchio_model import PinocchioModel

    ev = case.fast
    robot, backend = ev.robot, ev.collision
    assert isinstance(robot, PinocchioModel) and isinstance(backend, CoalBackend)
    desc = robot.urdf()
    model = pin.buildModelFromXML(desc.urdf_xml)
    data = model.createData()
    tool = model.getFrameId(desc.tool_frame)
    slots = [model.joints[model.getJointId(name)].idx_q for name in desc.joint_names]
    lower, upper = robot.joint_limits
    wraps, k, dof = ev.wraps, ev.k, ev.dof
    solver = robot._solver
    n = case.n_cells
    base = case.base if base is None else base
    pts, rots = ev.targets_in_arm_frame(base, 0, n)
    assert rots is not None
    seeds = ev._seeds

    def configuration(q: np.ndarray) -> np.ndarray:
        out = np.array(pin.neutral(model))
        out[slots] = q
        return out

    def error(q: np.ndarray, i: int) -> tuple[np.ndarray, float, float]:
        pin.forwardKinematics(model, data, configuration(q))
        pin.updateFramePlacement(model, data, tool)
        placed = data.oMf[tool]
        dp = pts[i] - placed.translation
        omega = pin.log3(rots[i] @ placed.rotation.T)
        return np.r_[dp, omega], float(np.linalg.norm(dp)), float(np.linalg.norm(omega))

    def jacobian(q: np.ndarray) -> np.ndarray:
        full = pin.computeFrameJacobian(
            model, data, configuration(q), tool, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )
        return np.asarray(full[:, slots])

    def project(q: np.ndarray) -> np.ndarray:
        for j in range(dof):
            if wraps[j]:
                continue
            if not lower[j] <= q[j] <= upper[j]:
                turned = q[j] - 2 * math.pi if q[j] > upper[j] else q[j] + 2 * math.pi
                inside = lower[j] <= turned <= upper[j]
                q[j] = turned if inside else min(max(q[j], lower[j]), upper[j])
        return q

    def solve(q: np.ndarray, i: int, opts: newton.Options) -> np.ndarray | None:
        q = project(q.copy())
        e, pos, ang = error(q, i)
        jac, err2, lam = jacobian(q), float(e @ e), opts.lam0
        for _ in range(opts.max_iter):
            if (pos <= opts.tol and ang <= opts.tol) or lam > 1e6:
                break
            dq = jac.T @ np.linalg.solve(jac @ jac.T + lam * np.eye(6), e)
            dq *= min(1.0, opts.max_step / max(float(np.abs(dq).max()), 1e-300))
            qn = project(q + dq)
            en, posn, angn = error(qn, i)
            if float(en @ en) < err2:
                q, e, pos, ang, err2 = qn, en, posn, angn, float(en @ en)
                jac, lam = jacobian(q), max(lam * 0.1, 1e-12)
            else:
                lam *= 10.0
        ok = pos <= branches.VERIFY_TOL and ang <= branches.VERIFY_TOL
        return q if ok else None

    def add(found: list[np.ndarray], q: np.ndarray | None) -> None:
        if q is None or len(found) == k:
            return
        for held in found:
            d = np.abs(q - held)
            d[wraps] = np.abs((d[wraps] + math.pi) % (2 * math.pi) - math.pi)
            if float(d.max()) < solver.settings.distinct_rad:
                return
        found.append(q)

    world = backend._require()
    geometry = world.robot_geometry.copy()
    for obstacle in world.obstacle_objects:
        gid = geometry.addGeometryObject(obstacle)
        for a in world.arm_ids:
            geometry.addCollisionPair(pin.CollisionPair(a, gid))
    world_data, geometry_data = world.model.createData(), pin.GeometryData(geometry)

    q = np.full((n, k, dof), np.nan)
    free = np.zeros((n, k), dtype=bool)
    sign = np.zeros((n, k), dtype=np.int8)
    # the fast path's rule, cell by cell: continue the seeds; multi-start only where no seed
    # was given, or where a path neighbour holds more solutions than the cell itself
    reachable = [float(np.linalg.norm(pts[i])) <= ev.reach for i in range(n)]
    per_cell: list[list[np.ndarray]] = [[] for _ in range(n)]
    for i in range(n):
        if reachable[i] and seeds is not None:
            for seed in seeds[i]:
                if not np.isnan(seed).any():
                    add(per_cell[i], solve(seed, i, branches._NEARBY))
    counts = [len(f) for f in per_cell]
    for i in range(n):
        if not reachable[i]:
            continue
        neighbours = max(counts[max(i - 1, 0) : i + 2])
        if seeds is None or len(per_cell[i]) < min(neighbours, k):
            for start in solver.starts:
                add(per_cell[i], solve(start, i, branches._STARTS))
    for i in range(n):
        for j, sol in enumerate(per_cell[i]):
            q[i, j] = sol
            qw = CoalBackend._configurations(world, sol[None], base)[:, 0]
            hit = pin.computeCollisions(world.model, world_data, geometry, geometry_data, qw, True)
            free[i, j] = not hit
            sign[i, j] = int(np.sign(np.linalg.det(jacobian(sol))))
    # link consecutive cells: closest admissible pairs first, one to one
    next_node = np.full((max(n - 1, 0), k), -1, dtype=np.int64)
    for i in range(n - 1):
        if not ev.consecutive_adjacent[i]:
            continue
        pairs = []
        for a in range(k):
            for b in range(k):
                if free[i, a] and free[i + 1, b] and sign[i, a] == sign[i + 1, b]:
                    step = float(joint_step(q[i, a], q[i + 1, b], wraps))
                    if step <= ev.step_bound[i]:
                        pairs.append((step, a, b))
        taken_a: set[int] = set()
        taken_b: set[int] = set()
        for _, a, b in sorted(pairs):
            if a not in taken_a and b not in taken_b:
                next_node[i, a] = b
                taken_a.add(a)
                taken_b.add(b)
    return q, free, next_node
