"""The arm of a ``UrdfDescription`` as a Pinocchio model with its collision geometry.

Self-collision pairs are those the ``pinocchio`` kinematic model's ``geometry()`` checks:
every pair of collision geometries but those on one rigid body, those on two links that a
URDF joint connects (parent and child), and those on two links that a ``disable_collisions``
entry of the SRDF names. A rigid body is a joint of ``joint_names`` with every link below it
through fixed joints or joints off ``joint_names`` (which the backend holds still, as the
kinematic model locks them), or the root link with the links so attached to it.

Frame names are made unique: a URDF joint may share its child link's name (z1's
``gripperStator``, so100's ``gripper``), and ``pinocchio.appendModel`` looks frames up by
name alone, so such joint frames get the suffix of their frame type.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import Counter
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
        When Pinocchio cannot parse the URDF, the SRDF is not valid XML, a collision
        mesh cannot be found, a joint of ``desc.joint_names`` is missing, or a joint is of
        a kind other than revolute, continuous or prismatic (with limits).
    """
    try:
        model = pin.buildModelFromXML(desc.urdf_xml)
        geometry = pin.buildGeomFromUrdfString(
            model,
            desc.urdf_xml,
            pin.GeometryType.COLLISION,
            package_dirs=list(desc.package_dirs),
            mesh_loader=coal.MeshLoader(coal.BV_OBB),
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
    for first, second in _self_pairs(model, geometry, desc, robot_name):
        geometry.addCollisionPair(pin.CollisionPair(first, second))
    _unique_frame_names(model)
    return Arm(model=model, geometry=geometry, extent_m=_extent(model, geometry, robot_name))


def _self_pairs(
    model: Any, geometry: Any, desc: UrdfDescription, robot_name: str
) -> list[tuple[int, int]]:
    """The self-collision pairs (see the module docstring), as geometry indices."""
    moving = {model.getJointId(name) for name in desc.joint_names}
    body = []
    for obj in geometry.geometryObjects:
        joint = int(obj.parentJoint)
        while joint and joint not in moving:
            joint = int(model.parents[joint])
        body.append(joint)
    links = [str(model.frames[obj.parentFrame].name) for obj in geometry.geometryObjects]
    urdf = ET.fromstring(desc.urdf_xml)  # Pinocchio has parsed it already
    joined = {
        frozenset((str(parent.get("link")), str(child.get("link"))))
        for joint in urdf.iter("joint")
        if (parent := joint.find("parent")) is not None
        and (child := joint.find("child")) is not None
    }
    disabled = set()
    if desc.srdf_xml is not None:
        try:
            srdf = ET.fromstring(desc.srdf_xml)
        except ET.ParseError as err:
            raise ConfigError(
                f"The SRDF of {robot_name} is not valid XML ({err}); fix it or leave it out."
            ) from err
        for entry in srdf.iter("disable_collisions"):
            disabled.add(frozenset((str(entry.get("link1")), str(entry.get("link2")))))
    skipped = joined | disabled
    return [
        (a, b)
        for a in range(len(links))
        for b in range(a + 1, len(links))
        if body[a] != body[b] and frozenset((links[a], links[b])) not in skipped
    ]


def _unique_frame_names(model: Any) -> None:
    """Rename the frames that share a name with another, links (``BODY``) and the
    universe excepted."""
    counts = Counter(str(frame.name) for frame in model.frames)
    for i in range(1, len(model.frames)):
        frame = model.frames[i]
        if counts[frame.name] > 1 and frame.type != pin.FrameType.BODY:
            name = f"{frame.name}_{frame.type.name.lower()}"
            while name in counts:
                name += "_"
            counts[name] = 1
            frame.name = name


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
