"""Load an arm from URDF (+ SRDF) with Pinocchio: the serial chain, its collision shapes and
the self-collision pairs, with one clear ``ConfigError`` for every way a file can be wrong.

The chain runs from the URDF root (the arm base frame A) to the tool frame; every other
joint is locked at zero, or at its nearest limit when zero lies outside its limits: its
collision shapes ride on the nearest chain joint above it, placed once by Pinocchio's
forward kinematics of that lock configuration (what ``pin.buildReducedModel`` does, done
here directly because that function rejects URDFs where a joint and a link share a name,
as so100's ``gripper``). Loaded arms are cached by file paths, modification times and tool
frame, so repeated ``setup()`` calls parse each file (and bound the reach) once.
"""

from __future__ import annotations

import difflib
import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baseloc_core.errors import ConfigError
from baseloc_core.types import FloatArray, LinkShape, RobotGeometry, ShapeKind, UrdfDescription
from baseloc_plugins.kinematics._pin_chain import JointKind, SerialChain, z_onto
from baseloc_plugins.kinematics._pin_reach import Workspace, workspace


@dataclass(frozen=True)
class LoadedArm:
    """Everything ``PinocchioModel`` needs from the files.

    Attributes
    ----------
    chain:
        Kinematics from A to the tool frame.
    geometry:
        Collision shapes on the frames of ``chain.link_frames``.
    description:
        The URDF (and SRDF) for collision libraries.
    locked_joints:
        URDF joints off the chain, locked (names).
    """

    chain: SerialChain
    geometry: RobotGeometry
    description: UrdfDescription
    locked_joints: tuple[str, ...]

    @functools.cached_property
    def workspace(self) -> Workspace | None:
        """The certified reach spheres of the chain (``None`` with a prismatic joint),
        computed on first use and kept with the cached arm."""
        return workspace(self.chain)


def load_arm(
    urdf: Path, srdf: Path | None, package_dirs: tuple[Path, ...], tool_frame: str
) -> LoadedArm:
    """Load (or take from the cache) the arm of ``urdf`` up to ``tool_frame``.

    Parameters
    ----------
    urdf, srdf:
        The files (SRDF optional: its ``disable_collisions`` entries filter self-collision
        pairs).
    package_dirs:
        Folders where ``package://`` and relative mesh names are looked up (the URDF's
        own folder is searched last).
    tool_frame:
        Name of the URDF link (or joint) that is the tool.

    Raises
    ------
    baseloc_core.errors.ConfigError
        A missing or unreadable file, invalid XML, a URDF Pinocchio refuses, a missing
        mesh, an unknown tool frame or an unsupported joint, named in one sentence.
    """
    urdf = urdf.absolute()
    srdf = None if srdf is None else srdf.absolute()
    package_dirs = tuple(d.absolute() for d in package_dirs)
    stamp = tuple(_mtime(p) for p in (urdf, srdf))
    return _load_cached(urdf, srdf, package_dirs, tool_frame, stamp)


def _mtime(path: Path | None) -> int:
    if path is None:
        return 0
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return -1


@functools.lru_cache(maxsize=32)
def _load_cached(
    urdf: Path,
    srdf: Path | None,
    package_dirs: tuple[Path, ...],
    tool_frame: str,
    stamp: tuple[int, ...],
) -> LoadedArm:
    import pinocchio as pin

    urdf_xml = _read(urdf, "urdf", "URDF")
    root = _parse(urdf_xml, urdf, "urdf")
    _check_structure(root, urdf)
    srdf_xml = None if srdf is None else _read(srdf, "srdf", "SRDF")
    srdf_root = None if srdf is None or srdf_xml is None else _parse(srdf_xml, srdf, "srdf")
    dirs = (*package_dirs, urdf.parent)
    meshes = _collision_meshes(root, urdf, dirs)
    try:
        full = pin.buildModelFromUrdf(str(urdf))
    except Exception as err:  # urdfdom's reason goes to stderr; the exception is generic
        raise ConfigError(
            f"urdf: Pinocchio cannot build a model from '{urdf}' ({_one_line(err)})."
        ) from err
    frame_id = _tool_frame_id(pin, full, tool_frame, urdf)
    chain_ids = _ancestors(full, full.frames[frame_id].parentJoint)
    if not chain_ids:
        raise ConfigError(
            f"tool_frame: '{tool_frame}' is fixed to the root link of '{urdf}': no joint "
            f"moves it; choose a frame at the end of the arm."
        )
    locked = [j for j in range(1, full.njoints) if j not in chain_ids]
    try:
        geom = pin.buildGeomFromUrdf(
            full, str(urdf), pin.GeometryType.COLLISION, package_dirs=[str(d) for d in dirs]
        )
    except Exception as err:
        raise _geometry_error(urdf, meshes, err) from err
    chain = _chain(pin, full, chain_ids, frame_id, urdf)
    geometry = _geometry(pin, full, geom, chain_ids, chain, root, srdf_root)
    description = UrdfDescription(
        urdf_xml=urdf_xml,
        srdf_xml=srdf_xml,
        package_dirs=tuple(str(d) for d in dirs),
        joint_names=chain.joint_names,
        tool_frame=tool_frame,
    )
    return LoadedArm(chain, geometry, description, tuple(str(full.names[j]) for j in locked))


# --------------------------------------------------------------------------- files


def _one_line(err: BaseException) -> str:
    """The message of a Pinocchio or coal exception on one line (coal puts file and
    function lines before ``message:``)."""
    text = str(err)
    if "message:" in text:
        text = text.split("message:", 1)[1]
    return " ".join(text.split()).rstrip(".")


def _read(path: Path, field: str, what: str) -> str:
    if not path.is_file():
        raise ConfigError(f"{field}: the {what} file '{path}' does not exist.")
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{field}: the {what} file '{path}' cannot be read: {err}") from err


def _parse(text: str, path: Path, field: str) -> ET.Element:
    try:
        root = ET.fromstring(text)
    except ET.ParseError as err:
        raise ConfigError(f"{field}: '{path}' is not valid XML ({err}).") from err
    if root.tag != "robot":
        raise ConfigError(f"{field}: '{path}' has the root element <{root.tag}>, not <robot>.")
    return root


def _check_structure(root: ET.Element, urdf: Path) -> None:
    """What urdfdom rejects, said in terms of the file (its own reasons go to stderr)."""
    if not root.get("name"):
        raise ConfigError(f"urdf: the <robot> element of '{urdf}' has no name attribute.")
    links = {link.get("name") for link in root.findall("link")}
    for joint in root.findall("joint"):
        name, kind = joint.get("name"), joint.get("type")
        for end in ("parent", "child"):
            tag = joint.find(end)
            link = None if tag is None else tag.get("link")
            if link not in links:
                raise ConfigError(
                    f"urdf: joint '{name}' of '{urdf}' names the {end} link '{link}', which "
                    f"is not a <link> of the file."
                )
        if kind in ("revolute", "prismatic") and joint.find("limit") is None:
            raise ConfigError(
                f"urdf: the {kind} joint '{name}' of '{urdf}' has no <limit> element."
            )


def resolve_mesh(filename: str, dirs: tuple[Path, ...]) -> Path | None:
    """Where Pinocchio finds a mesh: ``package://`` and relative names are looked up in
    ``dirs`` in order, ``file://`` and absolute names are taken as they are."""
    if filename.startswith("file://"):
        filename = filename[len("file://") :]
    rel = filename[len("package://") :] if filename.startswith("package://") else filename
    if Path(rel).is_absolute():
        return Path(rel) if Path(rel).is_file() else None
    for d in dirs:
        if (d / rel).is_file():
            return d / rel
    return None


def _collision_meshes(
    root: ET.Element, urdf: Path, dirs: tuple[Path, ...]
) -> list[tuple[str, Path]]:
    """``(link, file)`` of every collision mesh, or a ``ConfigError`` naming a missing one."""
    out = []
    for link in root.iter("link"):
        for mesh in link.findall("collision/geometry/mesh"):
            name = mesh.get("filename", "")
            path = resolve_mesh(name, dirs)
            if path is None:
                where = ", ".join(str(d) for d in dirs)
                raise ConfigError(
                    f"urdf: the collision mesh '{name}' of link '{link.get('name')}' in "
                    f"'{urdf}' was not found (searched: {where}); add its folder to "
                    f"'package_dirs' or fix the file name."
                )
            out.append((str(link.get("name")), path))
    return out


def _geometry_error(urdf: Path, meshes: list[tuple[str, Path]], err: BaseException) -> ConfigError:
    """Name the mesh that fails to load, trying each alone (only on this error path)."""
    import coal

    loader = coal.MeshLoader()
    for link, path in meshes:
        try:
            loader.load(str(path), np.ones(3))
        except Exception as mesh_err:
            return ConfigError(
                f"urdf: the collision mesh '{path}' of link '{link}' in '{urdf}' cannot be "
                f"read ({_one_line(mesh_err)})."
            )
    return ConfigError(
        f"urdf: the collision geometry of '{urdf}' cannot be loaded ({_one_line(err)})."
    )


# ---------------------------------------------------------------------------- model


def _tool_frame_id(pin: Any, model: Any, name: str, urdf: Path) -> int:
    # A link and a joint may share a name (so100's 'gripper'): prefer the link.
    for kind in (
        pin.FrameType.BODY,
        pin.FrameType.OP_FRAME,
        pin.FrameType.FIXED_JOINT,
        pin.FrameType.JOINT,
    ):
        for i, frame in enumerate(model.frames):
            if frame.name == name and frame.type == kind:
                return i
    names = sorted({f.name for f in model.frames if f.type == pin.FrameType.BODY})
    close = difflib.get_close_matches(name, names, n=1)
    hint = f" Did you mean '{close[0]}'?" if close else ""
    raise ConfigError(
        f"tool_frame: '{name}' is not a frame of '{urdf}'.{hint} Its links are: {', '.join(names)}."
    )


def _ancestors(model: Any, joint: int) -> list[int]:
    out = []
    while joint > 0:
        out.append(joint)
        joint = model.parents[joint]
    return out[::-1]


def _lock_configuration(pin: Any, model: Any) -> FloatArray:
    q = np.array(pin.neutral(model))
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    for j in range(1, model.njoints):
        joint = model.joints[j]
        if joint.nq == 1:
            i = joint.idx_q
            q[i] = min(max(q[i], lo[i]), hi[i])
    return q


def _chain(pin: Any, model: Any, ids: list[int], tool_id: int, urdf: Path) -> SerialChain:
    data = model.createData()
    pin.forwardKinematics(model, data, pin.neutral(model))
    n = len(ids)
    constants = np.zeros((n + 1, 4, 4))
    turns = np.zeros((n, 4, 4))
    kinds, lower, upper = [], [], []
    prev = np.eye(4)
    for i, j in enumerate(ids):
        joint = model.joints[j]
        subspace = np.asarray(data.joints[j].S).reshape(6, -1)
        if subspace.shape[1] != 1 or joint.nq > 2:
            raise ConfigError(
                f"urdf: joint '{model.names[j]}' of '{urdf}' ({joint.shortname()}) is not "
                f"supported: the arm must be a chain of revolute, continuous or prismatic "
                f"joints."
            )
        linear, angular = subspace[:3, 0], subspace[3:, 0]
        if np.linalg.norm(angular) > 0.5:
            axis = angular
            kind = JointKind.CONTINUOUS if joint.nq == 2 else JointKind.REVOLUTE
        else:
            axis, kind = linear, JointKind.PRISMATIC
        if kind is JointKind.CONTINUOUS:
            lo, hi = -math.pi, math.pi
        else:
            lo = float(model.lowerPositionLimit[joint.idx_q])
            hi = float(model.upperPositionLimit[joint.idx_q])
            if not lo < hi:
                raise ConfigError(
                    f"urdf: joint '{model.names[j]}' of '{urdf}' has limits [{lo}, {hi}]: "
                    f"the lower limit must be below the upper one."
                )
        turn = np.eye(4)
        turn[:3, :3] = z_onto(axis)
        constants[i] = prev.T @ np.asarray(model.jointPlacements[j].homogeneous) @ turn
        turns[i] = turn
        prev = turn
        kinds.append(kind)
        lower.append(lo)
        upper.append(hi)
    constants[n] = prev.T @ np.asarray(model.frames[tool_id].placement.homogeneous)
    arrays = [constants, turns, np.array(lower), np.array(upper)]
    for a in arrays:
        a.flags.writeable = False
    names = tuple(str(model.names[j]) for j in ids)
    return SerialChain(names, tuple(kinds), *arrays)


# ------------------------------------------------------------------------- geometry


def _geometry(
    pin: Any,
    model: Any,
    geom: Any,
    ids: list[int],
    chain: SerialChain,
    root: ET.Element,
    srdf: ET.Element | None,
) -> RobotGeometry:
    import coal

    # a shape on a locked joint rides on the nearest chain joint above it, placed by the
    # forward kinematics of the lock configuration (locked joints only lie in between)
    data = model.createData()
    pin.forwardKinematics(model, data, _lock_configuration(pin, model))
    slot = {j: i + 1 for i, j in enumerate(ids)}
    shapes: list[LinkShape] = []
    links: list[str] = []
    for obj in geom.geometryObjects:
        joint = int(obj.parentJoint)
        carrier = joint
        while carrier and carrier not in slot:
            carrier = int(model.parents[carrier])
        frame = slot.get(carrier, 0)
        relative = (data.oMi[carrier].inverse() * data.oMi[joint]).homogeneous
        turn = np.eye(4) if frame == 0 else chain.axis_turns[frame - 1]
        placement = turn.T @ np.asarray(relative) @ np.asarray(obj.placement.homogeneous)
        shapes.append(_shape(coal, obj, frame, placement))
        links.append(str(model.frames[obj.parentFrame].name))
    adjacent = {
        frozenset((str(p.get("link")), str(c.get("link"))))
        for j in root.iter("joint")
        if (p := j.find("parent")) is not None and (c := j.find("child")) is not None
    }
    disabled = set()
    if srdf is not None:
        for entry in srdf.iter("disable_collisions"):
            disabled.add(frozenset((str(entry.get("link1")), str(entry.get("link2")))))
    pairs = []
    for a in range(len(shapes)):
        for b in range(a + 1, len(shapes)):
            link_pair = frozenset((links[a], links[b]))
            rigid = shapes[a].frame == shapes[b].frame
            if not (rigid or link_pair in adjacent or link_pair in disabled):
                pairs.append((a, b))
    base = tuple(i for i, s in enumerate(shapes) if s.frame == 0)
    return RobotGeometry(shapes=tuple(shapes), self_collision_pairs=tuple(pairs), base_shapes=base)


def _rows(matrix: FloatArray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in matrix)


def _vec(v: FloatArray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _shape(coal: Any, obj: Any, frame: int, placement: FloatArray) -> LinkShape:
    g = obj.geometry
    name = str(obj.name)
    if isinstance(g, coal.Box):
        return LinkShape(
            name,
            frame,
            ShapeKind.BOX,
            size=_vec(2.0 * np.asarray(g.halfSide)),
            placement=_rows(placement),
        )
    if isinstance(g, coal.Sphere):
        return LinkShape(
            name,
            frame,
            ShapeKind.SPHERE,
            p0=_vec(placement[:3, 3]),
            radius=float(g.radius),
            placement=_rows(placement),
        )
    if isinstance(g, coal.Cylinder):
        return LinkShape(
            name,
            frame,
            ShapeKind.CYLINDER,
            radius=float(g.radius),
            length=2.0 * float(g.halfLength),
            placement=_rows(placement),
        )
    if isinstance(g, coal.Capsule):
        half = placement[:3, 2] * float(g.halfLength)
        return LinkShape(
            name,
            frame,
            ShapeKind.CAPSULE,
            p0=_vec(placement[:3, 3] - half),
            p1=_vec(placement[:3, 3] + half),
            radius=float(g.radius),
            placement=_rows(placement),
        )
    if isinstance(g, coal.BVHModelBase | coal.ConvexBase) and obj.meshPath:
        return LinkShape(
            name,
            frame,
            ShapeKind.MESH,
            placement=_rows(placement),
            mesh_path=str(obj.meshPath),
            mesh_scale=_vec(np.asarray(obj.meshScale)),
        )
    raise ConfigError(
        f"urdf: the collision shape '{name}' is a {type(g).__name__}; supported are "
        f"boxes, spheres, cylinders, capsules and meshes."
    )
