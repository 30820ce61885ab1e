"""The ``coal`` backend on every arm the ``pinocchio`` model loads by name: it prepares, its
self-collision pairs are the kinematic model's, and it reports self-collision exactly where
Coal on the kinematic model's own shapes, frames and pairs does.

Each arm is mounted 2 m above the floor (no arm here reaches 1.5 m), so neither the floor
nor the base footprint is ever hit and every collision reported is a self-collision.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET

import coal
import numpy as np
import pytest

from baseloc_core.environment import Environment, Footprint
from baseloc_core.interfaces import KinematicModel
from baseloc_core.registry import load_plugin
from baseloc_core.types import BasePose, BoolArray, FloatArray
from baseloc_plugins.collision.coal_backend import CoalBackend
from baseloc_plugins.kinematics._pin_robots import ROBOTS

_RANDOM = 10
"""Random configurations per arm."""

_TOUCHING = {
    # the fingers' cylinders and spheres reach into link5's (up to 27 mm)
    ("panda_collision", "zero"),
    # q = 0 clipped to the limits (joint 2 at 0.82, 3 at 0.33 rad) folds the wrist meshes
    # of links 5 and 6 into those of links 3 and 4 (up to 9 mm); the SRDF's arm_up is free
    ("kinova", "zero"),
    # the folded home pose: link06's cylinder lies 8 mm into link02's
    ("z1", "home"),
    ("z1", "zero"),
    # shoulder_lift at its limit 0 lays the upper arm mesh 15 mm into the base's
    ("so100", "zero"),
}
"""The reference configurations at which an arm's own collision model overlaps itself."""


@functools.cache
def _prepared(name: str) -> tuple[KinematicModel, CoalBackend]:
    """The arm, 2 m up, and the coal backend prepared for it in an empty room (once)."""
    robot: KinematicModel = load_plugin(
        "baseloc.kinematic_models",
        "pinocchio",
        {"robot": name, "task": "position", "mount": {"xyz_m": [0.0, 0.0, 2.0]}},
    )
    backend: CoalBackend = load_plugin("baseloc.collision_backends", "coal", {})
    backend.prepare(robot, Footprint(), Environment(obstacles=[], floor_collision=True))
    return robot, backend


def _reference_configurations(robot: KinematicModel) -> dict[str, FloatArray]:
    """The SRDF's group states that set every joint of the chain, and ``zero``: q = 0
    clipped to the joint limits (radians)."""
    desc = robot.urdf()
    out = {}
    if desc.srdf_xml is not None:
        for state in ET.fromstring(desc.srdf_xml).iter("group_state"):
            values = {j.get("name"): j.get("value") for j in state.iter("joint")}
            if all(name in values for name in desc.joint_names):
                out[str(state.get("name"))] = np.array(
                    [float(str(values[name])) for name in desc.joint_names]
                )
    low, high = robot.joint_limits
    out["zero"] = np.clip(np.zeros(robot.dof), low, high)
    return out


def _kinematic_self_collision(
    robot: KinematicModel, backend: CoalBackend, q: FloatArray
) -> BoolArray:
    """Whether any pair of ``robot.geometry().self_collision_pairs`` collides, by Coal on
    the shapes placed by ``robot.link_frames`` (the backend's Coal geometry of the same
    name, not its world model, its placements nor its pairs)."""
    geometry = robot.geometry()
    world = backend._world
    shapes = {obj.name: obj.geometry for obj in world.robot_geometry.geometryObjects}
    request = coal.CollisionRequest()
    hits = []
    for frames in robot.link_frames(q):
        placed = [frames[s.frame] @ np.array(s.placement) for s in geometry.shapes]
        tfs = [coal.Transform3s(t[:3, :3], t[:3, 3]) for t in placed]
        hits.append(
            any(
                coal.collide(
                    shapes[geometry.shapes[i].name],
                    tfs[i],
                    shapes[geometry.shapes[j].name],
                    tfs[j],
                    request,
                    coal.CollisionResult(),
                )
                for i, j in geometry.self_collision_pairs
            )
        )
    return np.array(hits, dtype=bool)


@pytest.mark.parametrize("name", list(ROBOTS))
def test_self_pairs_are_the_kinematic_models(name: str) -> None:
    robot, backend = _prepared(name)
    world = backend._world
    objects = world.robot_geometry.geometryObjects
    coal_pairs = {
        frozenset((objects[world.arm_ids[g]].name, objects[world.arm_ids[h]].name))
        for g, h in world.self_pairs
    }
    geometry = robot.geometry()
    kinematic_pairs = {
        frozenset((geometry.shapes[i].name, geometry.shapes[j].name))
        for i, j in geometry.self_collision_pairs
    }
    assert len(world.self_pairs) == len(coal_pairs)  # no pair twice
    assert coal_pairs == kinematic_pairs


@pytest.mark.parametrize("name", list(ROBOTS))
def test_self_collision_agrees_with_the_kinematic_model(name: str) -> None:
    robot, backend = _prepared(name)
    base = BasePose(0.0, 0.0, 0.0)
    states = _reference_configurations(robot)
    at_rest = backend.in_collision(np.array(list(states.values())), base)
    expected = [(name, state) in _TOUCHING for state in states]
    assert dict(zip(states, at_rest.tolist(), strict=True)) == dict(
        zip(states, expected, strict=True)
    )
    low, high = robot.joint_limits
    q = np.random.default_rng(0).uniform(low, high, (_RANDOM, robot.dof))
    hits = backend.in_collision(q, base)
    # UR arms, whose joints turn +-2 pi, fold into themselves in about 4 of 10 samples
    assert np.count_nonzero(hits) <= _RANDOM // 2
    stacked = np.vstack([np.array(list(states.values())), q])
    assert np.array_equal(
        np.concatenate([at_rest, hits]), _kinematic_self_collision(robot, backend, stacked)
    )
