"""The arm of a ``UrdfDescription`` as a Pinocchio model with its collision geometry.

Self-collision pairs are every pair of collision geometries on different moving bodies
(Pinocchio's ``addAllCollisionPairs``: geometries rigidly attached to each other are never
paired), minus the link pairs the SRDF disables (``removeCollisionPairsFromXML``). Without
an SRDF, pairs of geometries on adjacent bodies -- a body and its parent through one
joint, links merged by fixed joints counting as one body -- are removed instead, as
MoveIt's setup assistant marks adjacent links.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from baseloc_core.errors import ConfigError
from baseloc_core.types import UrdfDescription
from baseloc_plugins.collision._coal_shapes import collision_mesh


@dataclass(frozen=True)
class Arm:
    """The arm alone (fixed base at the arm base frame A), ready to append to a world.

    Attributes
    ----------
    model:
        Pinocchio model of the URDF, root at A.
    geometry:
        Its collision ``GeometryModel``, with the self-collision pairs.
    extent_m:
        An upper bound of the distance from the origin of A of any point of any collision
        geometry, for any joint values within the limits, metres.
    """

    model: Any
    geometry: Any
    extent_m: float


def load_arm(desc: UrdfDescription, robot_name: str) -> Arm:
    """Parse ``desc`` into an ``Arm``.

    Raises
    ------
    baseloc_core.errors.ConfigError
        When Pinocchio cannot parse the URDF or the SRDF, a collision mesh cannot be
        found, a joint of ``desc.joint_names`` is missing, or a joint is of a kind other
        than revolute, continuous or prismatic (with limits).
    """
    try:
        model = pin.buildModelFromXML(desc.urdf_xml)
        geometry = pin.buildGeomFromUrdfString(
            model,
            desc.urdf_xml,
            pin.GeometryType.COLLISION,
            package_dirs=list(desc.package_dirs),
        )
    except (ValueError, RuntimeError, OSError) as err:
        raise ConfigError(
            f"Pinocchio cannot build the collision model of the {robot_name} URDF: {err}. "
            f"Check the URDF and that its meshes can be found under the package_dirs "
            f"{list(desc.package_dirs)}."
        ) from err
    for joint in desc.joint_names:
        if not model.existJointName(joint):
            raise ConfigError(
                f"The {robot_name} URDF has no joint named '{joint}', but the kinematic "
                f"model lists it in joint_names."
            )
    for obj in geometry.geometryObjects:
        if isinstance(obj.geometry, coal.BVHModelBase):
            obj.geometry = collision_mesh(obj.geometry)
    _add_self_pairs(model, geometry, desc.srdf_xml, robot_name)
    return Arm(model=model, geometry=geometry, extent_m=_extent(model, geometry, robot_name))


def _add_self_pairs(model: Any, geometry: Any, srdf_xml: str | None, robot_name: str) -> None:
    geometry.addAllCollisionPairs()
    if srdf_xml is not None:
        try:
            pin.removeCollisionPairsFromXML(model, geometry, srdf_xml)
        except (ValueError, RuntimeError) as err:
            raise ConfigError(f"Pinocchio cannot read the SRDF of {robot_name}: {err}") from err
        return
    objects = geometry.geometryObjects
    for pair in list(geometry.collisionPairs):
        ja, jb = objects[pair.first].parentJoint, objects[pair.second].parentJoint
        if model.parents[ja] == jb or model.parents[jb] == ja:
            geometry.removeCollisionPair(pair)


def _extent(model: Any, geometry: Any, robot_name: str) -> float:
    """Max over joints of (bound on the joint origin's distance from A) + body radius.

    The origin of joint j sits at ``jointPlacements[j].translation`` in its parent's
    frame; a revolute joint turns about its own origin, a prismatic joint moves its body
    by at most ``max(|lower|, |upper|)``. So by the triangle inequality the distance from
    A of joint j's origin is at most the sum of those lengths along the chain, and its
    body's geometries lie within ``computeBodyRadius`` (the farthest local AABB corner) of
    that origin.
    """
    data = geometry.createData()
    pin.computeBodyRadius(model, geometry, data)
    radius = np.asarray(data.radius, dtype=float)
    chain = np.zeros(model.njoints)
    for j in range(1, model.njoints):
        joint = model.joints[j]
        kind = joint.shortname()
        travel = 0.0
        if kind.startswith("JointModelP") and joint.nq == 1:
            lo = float(model.lowerPositionLimit[joint.idx_q])
            hi = float(model.upperPositionLimit[joint.idx_q])
            travel = max(abs(lo), abs(hi))
            if not math.isfinite(travel):
                raise ConfigError(
                    f"The prismatic joint '{model.names[j]}' of {robot_name} has no finite "
                    f"limits; the coal backend needs them to bound the arm's reach."
                )
        elif not kind.startswith("JointModelR"):
            raise ConfigError(
                f"The joint '{model.names[j]}' of {robot_name} is a {kind}; the coal backend "
                f"handles revolute, continuous and prismatic joints."
            )
        offset = float(np.linalg.norm(model.jointPlacements[j].translation))
        chain[j] = chain[model.parents[j]] + offset + travel
    return float(np.max(chain + radius))
