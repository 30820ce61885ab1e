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
    a 1 m seam on a bench in front of the base, 10 boxes around it."""
    robot = load_plugin("baseloc.kinematic_models", "pinocchio", {"robot": "ur5", "task": "pose"})
    down = rpy_matrix((math.pi, 0.0, 0.0))

    def seam() -> np.ndarray:
        s = np.linspace(0.0, 1.0, 400)
        return np.column_stack([0.45 + 0.08 * np.sin(3 * s), -0.5 + s, np.full_like(s, 0.9)])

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
    bench = BoxObstacle(name="bench", center=(0.55, 0.0, 0.4), size=(0.5, 1.4, 0.8))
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
    """The paper's arm along a meandering corridor of ``length_m`` metres, with the same
    clutter density everywhere (a pillar every 6 m, a cabinet every 12 m)."""
    leg = 25.0
    pts = [[0.0, 0.0, 1.2]]
    x, y, direction = 0.0, 0.0, 1.0
    remaining = length_m
    while remaining > 1e-9:
        step = min(leg, remaining)
        x += direction * step
        pts.append([x, y, 1.2])
        remaining -= step
        if remaining > 1e-9:
            step = min(10.0, remaining)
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
