"""The single-arm robots of example-robot-data that ``pinocchio`` loads by name.

The example-robot-data wheel ships data only (no Python loader), under
``cmeel.prefix/share/example-robot-data/robots`` of its installed distribution; its URDFs
name meshes as ``package://example-robot-data/robots/...``, resolved against that
``share`` folder.

A *single arm* here is a fixed-base serial manipulator shipped as a URDF of its own. Joints
off the chain from the URDF root to the tool frame (gripper fingers, jaws) are locked at
zero, or their nearest limit. Not listed, on purpose: ``ur_description/urdf/ur3.urdf``
(its <robot> has no name, urdfdom rejects it; ``ur3`` is ``ur3_robot.urdf``), the planar
2-joint pendulums (``double_pendulum*``, ``asr_twodof``: no 3D workspace), hands
(``allegro``), and every legged, humanoid, flying, mobile or multi-arm robot (``baxter``,
``pr2``, ``tiago*``, full ``talos``, ``anymal-kinova``, ``b1-z1``, ...). Their arms are
reachable with ``urdf`` + ``tool_frame``: every joint off the chain from the URDF root to
the tool frame is locked.

==================  ========================================  ======================  ===
name                URDF (+ SRDF)                             tool frame              dof
==================  ========================================  ======================  ===
ur3, ur5, ur10      ``ur_description/urdf/urN_robot.urdf``    ``tool0``               6
                    (ur5: + ``srdf/ur5.srdf``)
urN_joint_limited   ``urN_joint_limited_robot.urdf``          ``tool0``               6
                    (ur5: + SRDF), joints within +-pi
ur3_gripper,        ``urN_gripper.urdf`` + SRDF (a fixed      ``tool0``               6
ur5_gripper         two-finger gripper)
panda               ``panda.urdf`` + ``panda.srdf``           ``panda_hand_tcp``      7
panda_collision     ``panda_collision.urdf`` + ``panda.srdf``  ``panda_hand_tcp``      7
                    (cylinders and spheres)
kinova              ``kinova.urdf`` + SRDF (Jaco2 j2s6s200)   ``j2s6s200_end_...``    6
xarm7               ``xarm7.urdf`` + SRDF                     ``link_eef``            7
z1                  ``z1.urdf`` + SRDF                        ``gripperStator``       6
so100               ``so100.urdf``                            ``gripper``             5
so101               ``so101.urdf``                            ``gripper_frame_link``  5
finger_edu          ``finger_edu.urdf`` + SRDF                ``finger_tip_link``     3
talos_left_arm      ``talos_left_arm.urdf`` + ``talos.srdf``  ``wrist_left_ft_...``   6
==================  ========================================  ======================  ===

``ROBOTS`` holds the exact files and frames.
"""

from __future__ import annotations

import difflib
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path

from baseloc_core.errors import ConfigError


@dataclass(frozen=True)
class RobotEntry:
    """One shipped arm.

    Attributes
    ----------
    urdf, srdf:
        Paths relative to the ``robots`` folder of example-robot-data (``srdf`` may be
        ``None``).
    tool_frame:
        Default tool frame (a URDF link or joint name).
    note:
        What the model is, for listings and documentation.
    """

    urdf: str
    srdf: str | None
    tool_frame: str
    note: str


def _ur(size: str, srdf: str | None, variant: str = "robot") -> RobotEntry:
    urdf = f"ur_description/urdf/{size}_{variant}.urdf"
    label = {"robot": "", "joint_limited_robot": ", joints limited to +-pi"}.get(
        variant, ", with a fixed gripper"
    )
    return RobotEntry(urdf, srdf, "tool0", f"Universal Robots {size.upper()}{label}")


ROBOTS: dict[str, RobotEntry] = {
    "ur3": _ur("ur3", None),
    "ur3_joint_limited": _ur("ur3", None, "joint_limited_robot"),
    "ur3_gripper": _ur("ur3", "ur_description/srdf/ur3_gripper.srdf", "gripper"),
    "ur5": _ur("ur5", "ur_description/srdf/ur5.srdf"),
    "ur5_joint_limited": _ur(
        "ur5", "ur_description/srdf/ur5_joint_limited_robot.srdf", "joint_limited_robot"
    ),
    "ur5_gripper": _ur("ur5", "ur_description/srdf/ur5_gripper.srdf", "gripper"),
    "ur10": _ur("ur10", None),
    "ur10_joint_limited": _ur("ur10", None, "joint_limited_robot"),
    "panda": RobotEntry(
        "panda_description/urdf/panda.urdf",
        "panda_description/srdf/panda.srdf",
        "panda_hand_tcp",
        "Franka Emika Panda, 7 joints; fingers locked closed",
    ),
    "panda_collision": RobotEntry(
        "panda_description/urdf/panda_collision.urdf",
        "panda_description/srdf/panda.srdf",
        "panda_hand_tcp",
        "Franka Emika Panda with cylinder and sphere collision shapes; fingers locked",
    ),
    "kinova": RobotEntry(
        "kinova_description/robots/kinova.urdf",
        "kinova_description/srdf/kinova.srdf",
        "j2s6s200_end_effector",
        "Kinova Jaco2 j2s6s200, 6 joints (1, 4, 6 continuous); fingers fixed in the URDF",
    ),
    "xarm7": RobotEntry(
        "xarm_description/urdf/xarm7.urdf",
        "xarm_description/srdf/xarm7.srdf",
        "link_eef",
        "UFactory xArm7, 7 joints",
    ),
    "z1": RobotEntry(
        "z1_description/urdf/z1.urdf",
        "z1_description/srdf/z1.srdf",
        "gripperStator",
        "Unitree Z1, 6 joints; gripper locked",
    ),
    "so100": RobotEntry(
        "so_arm_description/urdf/so100.urdf",
        None,
        "gripper",
        "SO-ARM100, 5 joints; jaw locked (tool: the fixed jaw's link frame)",
    ),
    "so101": RobotEntry(
        "so_arm_description/urdf/so101.urdf",
        None,
        "gripper_frame_link",
        "SO-101, 5 joints; jaw locked",
    ),
    "finger_edu": RobotEntry(
        "finger_edu_description/robots/finger_edu.urdf",
        "finger_edu_description/srdf/finger_edu.srdf",
        "finger_tip_link",
        "TriFinger-edu single finger, 3 joints (a positioning arm)",
    ),
    "talos_left_arm": RobotEntry(
        "talos_data/robots/talos_left_arm.urdf",
        "talos_data/srdf/talos.srdf",
        "wrist_left_ft_tool_link",
        "PAL Talos left arm alone, 6 joints (arm_left_2..7); gripper locked",
    ),
}
"""Every supported name (see the module docstring for what counts as a single arm)."""


def share_folder() -> Path:
    """The ``share`` folder of the installed example-robot-data (holds
    ``example-robot-data/robots``); ``package://example-robot-data/...`` resolves there."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as err:
        raise ConfigError(
            "robot: the example-robot-data package is not installed, so arms cannot be "
            "loaded by name; install it (pip install example-robot-data) or give 'urdf'."
        ) from err
    return Path(str(dist.locate_file("cmeel.prefix/share")))


def lookup(name: str) -> RobotEntry:
    """The entry of ``name``, or a ``ConfigError`` listing the names (with a suggestion)."""
    entry = ROBOTS.get(name)
    if entry is not None:
        return entry
    close = difflib.get_close_matches(name, list(ROBOTS), n=1)
    hint = f" Did you mean '{close[0]}'?" if close else ""
    raise ConfigError(
        f"robot: '{name}' is not an example-robot-data arm known to the pinocchio model."
        f"{hint} Supported: {', '.join(ROBOTS)}. For another robot give 'urdf' and "
        f"'tool_frame' instead."
    )
