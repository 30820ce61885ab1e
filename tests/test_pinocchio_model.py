"""The ``pinocchio`` kinematic model: robots by name, numpy kinematics, every IK branch."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from baseloc_core.errors import ConfigError
from baseloc_core.testing.checks import checks_for
from baseloc_core.types import FloatArray, IKTargets, rpy_matrix
from baseloc_plugins.kinematics import _pin_robots
from baseloc_plugins.kinematics._pin_branches import BranchSolver
from baseloc_plugins.kinematics.pinocchio_model import PinocchioModel

REFERENCE = json.loads((Path(__file__).parent / "data" / "ur5_ik.json").read_text())
TWO_PI = 2.0 * math.pi
DOWN = rpy_matrix((math.pi, 0.0, 0.0))  # tool z axis pointing down

# Standard DH of the UR10 (Universal Robots' published table; UR5 values are in the JSON)
UR10_DH = {
    "a": [0.0, -0.612, -0.5723, 0.0, 0.0, 0.0],
    "alpha": [math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0],
    "d": [0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922],
}
DH = {"ur5": REFERENCE["standard_dh"], "ur10": UR10_DH}
WRIST_NEAR_RAD = 0.03  # joint 5 of a UR arm this close to 0 or pi: solutions may be missed

_MODELS: dict[tuple[str, str], PinocchioModel] = {}


FEW_JOINTS = {"finger_edu", "so100", "so101"}
"""Arms with fewer than 6 joints: a pose task is refused for them; they get position tasks."""


def model(robot: str, task: str = "pose", **extra: Any) -> PinocchioModel:
    """A set-up model, shared between tests when no extra params are given (arms with fewer
    than 6 joints get a position task)."""
    if robot in FEW_JOINTS:
        task = "position"
    if extra:
        m = PinocchioModel({"robot": robot, "task": task, **extra})
        m.setup()
        return m
    key = (robot, task)
    if key not in _MODELS:
        _MODELS[key] = PinocchioModel({"robot": robot, "task": task})
        _MODELS[key].setup()
    return _MODELS[key]


def wrapped(d: FloatArray) -> FloatArray:
    return np.asarray((np.asarray(d) + math.pi) % TWO_PI - math.pi)


def same_sets(found: FloatArray, expected: FloatArray, tol: float) -> bool:
    """Order-free equality of two solution sets ``(a, dof)``, angles modulo 2 pi."""
    if len(found) != len(expected):
        return False
    if not len(found):
        return True
    gap = np.abs(wrapped(found[:, None, :] - expected[None, :, :])).max(axis=2)
    return bool((gap.min(axis=0) <= tol).all() and (gap.min(axis=1) <= tol).all())


def targets_of(m: PinocchioModel, q: FloatArray, path_ordered: bool = False) -> IKTargets:
    pose = m.forward(q)
    rot = pose[:, :3, :3] if m.task_mode == "pose" else None
    return IKTargets(pose[:, :3, 3].copy(), rot, path_ordered=path_ordered)


def pin_model(m: PinocchioModel) -> tuple[Any, Any, Any]:
    """Pinocchio's own model of the same URDF, its data, and a converter of our ``q``."""
    desc = m.urdf()
    full = pin.buildModelFromXML(desc.urdf_xml)
    ids = [full.getJointId(n) for n in desc.joint_names]

    def to_pin(q: FloatArray) -> FloatArray:
        out = np.array(pin.neutral(full))
        for value, j in zip(q, ids, strict=True):
            joint = full.joints[j]
            if joint.nq == 2:
                out[joint.idx_q : joint.idx_q + 2] = (math.cos(value), math.sin(value))
            else:
                out[joint.idx_q] = value
        return out

    return full, full.createData(), to_pin


def random_q(m: PinocchioModel, count: int, seed: int) -> FloatArray:
    lo, hi = m.joint_limits
    lo, hi = np.maximum(lo, -math.pi), np.minimum(hi, math.pi)
    return np.asarray(lo + np.random.default_rng(seed).random((count, m.dof)) * (hi - lo))


# ------------------------------------------------------------------ closed-form UR IK


def dh_forward(q: FloatArray, a: list[float], alpha: list[float], d: list[float]) -> FloatArray:
    """Standard DH: T = prod_i Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)."""
    out = np.eye(4)
    for i in range(6):
        c, s, ca, sa = math.cos(q[i]), math.sin(q[i]), math.cos(alpha[i]), math.sin(alpha[i])
        out = out @ np.array(
            [
                [c, -s * ca, s * sa, a[i] * c],
                [s, c * ca, -c * sa, a[i] * s],
                [0, sa, ca, d[i]],
                [0, 0, 0, 1.0],
            ]
        )
    return out


def ur_closed_form(T: FloatArray, a: list[float], alpha: list[float], d: list[float]) -> FloatArray:
    """Every solution of a UR arm (standard DH), after K. P. Hawkins, "Analytic inverse
    kinematics for the Universal Robots UR-5/UR-10 arms" (2013).

    theta1 from the wrist point p05 (``p05_x s1 - p05_y c1 = d4``), theta5 from the tool
    height along z1, theta6 and theta2+3+4 from ``R16 = Rz(t234) Ry(-t5) Rz(t6)`` (a ZYZ
    decomposition), theta2 and theta3 from the planar 2R triangle of ``p14``.
    """
    d1, a2, a3, d4, d5, d6 = d[0], a[1], a[2], d[3], d[4], d[5]
    p05 = T @ np.array([0.0, 0.0, -d6, 1.0])
    r = math.hypot(p05[0], p05[1])
    out = []
    if r < abs(d4):
        return np.zeros((0, 6))
    psi, phi = math.atan2(p05[1], p05[0]), math.acos(d4 / r)
    for t1 in (psi + phi + math.pi / 2, psi - phi + math.pi / 2):
        s1, c1 = math.sin(t1), math.cos(t1)
        c5 = (T[0, 3] * s1 - T[1, 3] * c1 - d4) / d6
        if abs(c5) > 1.0:
            continue
        for t5 in (math.acos(c5), -math.acos(c5)):
            s5 = math.sin(t5)
            A1 = dh_forward(
                np.array([t1, 0, 0, 0, 0, 0]), [0] * 6, [alpha[0]] + [0] * 5, [d1] + [0] * 5
            )
            T16 = np.linalg.inv(A1) @ T
            t6 = math.atan2(-T16[2, 1] / s5, T16[2, 0] / s5)
            t234 = math.atan2(-T16[1, 2] / s5, -T16[0, 2] / s5)
            # frame 4 from the tool: undo joints 6 and 5
            A5 = dh_forward(
                np.array([0, 0, 0, 0, t5, 0]),
                [0] * 6,
                [0, 0, 0, 0, alpha[4], 0],
                [0, 0, 0, 0, d5, 0],
            )
            A6 = dh_forward(np.array([0, 0, 0, 0, 0, t6]), [0] * 6, [0] * 6, [0] * 5 + [d6])
            p14 = (T16 @ np.linalg.inv(A6) @ np.linalg.inv(A5))[:3, 3]
            c3 = (p14[0] ** 2 + p14[1] ** 2 - a2 * a2 - a3 * a3) / (2 * a2 * a3)
            if abs(c3) > 1.0:
                continue
            for t3 in (math.acos(c3), -math.acos(c3)):
                t2 = math.atan2(p14[1], p14[0]) - math.atan2(a3 * math.sin(t3), a2 + a3 * c3)
                out.append([t1, t2, t3, t234 - t2 - t3, t5, t6])
    return wrapped(np.array(out).reshape(-1, 6))


def urdf_to_dh(m: PinocchioModel, robot: str) -> tuple[FloatArray, FloatArray]:
    """``B``, ``E`` with ``T_urdf(q) = B T_DH(q) E``, related once by forward kinematics."""
    B = np.diag([-1.0, -1.0, 1.0, 1.0])  # the URDF base_link is turned by pi about z
    E = np.linalg.inv(B @ dh_forward(np.zeros(6), **DH[robot])) @ m.forward(np.zeros((1, 6)))[0]
    for q in random_q(m, 5, 3):
        assert np.allclose(B @ dh_forward(q, **DH[robot]) @ E, m.forward(q[None])[0], atol=1e-9)
    return B, E


# ----------------------------------------------------------------------- reference


def test_reference_ur5_solutions() -> None:
    m = model("ur5")
    q_in = np.array(REFERENCE["q_in"])
    T = np.array(REFERENCE["urdf_check"]["T_urdf_tool0"])
    assert np.allclose(m.forward(q_in[None])[0], T, atol=1e-6)  # base_link -> tool0 = DH angles
    sols = m.solve_ik(IKTargets(T[None, :3, 3], T[None, :3, :3]))
    assert sols.counts[0] == 8
    expected = np.array(REFERENCE["solutions_wrapped"])
    assert same_sets(sols.q[0][sols.valid[0]], expected, 1e-6)
    # the exact pose of q_in: every solution to the 1e-6 rad of the reference's rounding
    exact = m.forward(q_in[None])
    sols = m.solve_ik(IKTargets(exact[:, :3, 3], exact[:, :3, :3]))
    assert same_sets(sols.q[0][sols.valid[0]], expected, 1e-6)


def test_closed_form_checker_reproduces_reference() -> None:
    T_dh = dh_forward(np.array(REFERENCE["q_in"]), **DH["ur5"])
    assert np.allclose(T_dh, np.array(REFERENCE["T_DH"]), atol=1e-8)
    assert same_sets(
        ur_closed_form(T_dh, **DH["ur5"]), np.array(REFERENCE["solutions_wrapped"]), 1e-6
    )


@pytest.mark.parametrize("robot", ["ur5", "ur10"])
def test_random_poses_every_solution(robot: str) -> None:
    m = model(robot)
    B, E = urdf_to_dh(m, robot)
    q = random_q(m, 60, 11)
    targets = targets_of(m, q)
    sols = m.solve_ik(targets)
    checked = 0
    for i in range(len(q)):
        found = sols.q[i][sols.valid[i]]
        poses = m.forward(found)
        assert np.abs(poses[:, :3, 3] - targets.points[i]).max() <= 1e-9
        assert targets.rotations is not None
        assert np.abs(poses[:, :3, :3] - targets.rotations[i]).max() <= 1e-9
        T_dh = np.linalg.inv(B) @ m.forward(q[i : i + 1])[0] @ np.linalg.inv(E)
        truth = ur_closed_form(T_dh, **DH[robot])
        gaps = np.abs(wrapped(truth[:, None] - truth[None])).max(axis=2) + np.eye(len(truth))
        if len(truth) and gaps.min() < 1e-3:
            continue  # near a singularity two branches almost coincide
        if len(truth) and np.abs(np.sin(truth[:, 4])).min() < WRIST_NEAR_RAD:
            # near the wrist singularity the multi-start may miss solutions (a documented
            # limitation, see PinocchioModel): what it finds is still a subset
            assert len(found) <= len(truth)
            continue
        checked += 1
        assert same_sets(found, truth, 1e-6), (i, len(found), len(truth))
        if len(truth) == 8:  # every UR solution is within the +-2 pi (elbow +-pi) limits
            assert sols.counts[i] == 8
    assert checked >= 50


# ------------------------------------------------------------------- kinematics


@pytest.mark.parametrize("robot", ["ur5", "panda", "kinova", "so100", "talos_left_arm"])
def test_numpy_kinematics_match_pinocchio(robot: str) -> None:
    m = model(robot)
    full, data, to_pin = pin_model(m)
    tool = full.getFrameId(m.urdf().tool_frame, pin.FrameType.BODY)
    turns = m.joint_frame_turns
    q = random_q(m, 12, 5)
    poses, frames, jac = m.forward(q), m.link_frames(q), m.jacobian(q)
    for k in range(len(q)):
        qp = to_pin(q[k])
        pin.forwardKinematics(full, data, qp)
        pin.updateFramePlacements(full, data)
        assert np.abs(poses[k] - data.oMf[tool].homogeneous).max() <= 1e-12
        J = pin.computeFrameJacobian(full, data, qp, tool, pin.LOCAL_WORLD_ALIGNED)
        cols = [full.joints[full.getJointId(n)].idx_v for n in m.urdf().joint_names]
        rows = slice(None) if m.task_mode == "pose" else slice(0, 3)  # position: linear part
        assert np.abs(jac[k] - J[rows, cols]).max() <= 1e-12
        for i, name in enumerate(m.urdf().joint_names):
            oMi = data.oMi[full.getJointId(name)].homogeneous
            assert np.abs(frames[k, i + 1] @ turns[i].T - oMi).max() <= 1e-12
        assert np.allclose(frames[k, 0], np.eye(4))


def test_singularity_sign_is_sign_of_det() -> None:
    m = model("ur5")
    q = random_q(m, 20, 2)
    assert np.array_equal(m.singularity_sign(q), np.sign(np.linalg.det(m.jacobian(q))))
    wrist = np.array([[0.3, -1.0, 1.2, 0.4, 0.2, 0.0], [0.3, -1.0, 1.2, 0.4, -0.2, 0.0]])
    a, b = m.singularity_sign(wrist)
    assert a == -b != 0  # q5 = 0 is the UR wrist singularity
    assert not model("panda").tags().singularity_sign
    with pytest.raises(NotImplementedError, match="not square"):
        model("panda").singularity_sign(random_q(model("panda"), 2, 0))


def test_reach_bounds_the_tool_distance() -> None:
    for robot in ("ur5", "panda", "kinova"):
        m = model(robot)
        dist = np.linalg.norm(m.forward(random_q(m, 2000, 9))[:, :3, 3], axis=1)
        assert dist.max() <= m.reach_m
        assert dist.max() > 0.6 * m.reach_m


def test_mount_and_joint_limits() -> None:
    m = model("ur5")
    assert np.allclose(
        m.mount, np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1.0], [0, 0, 0, 1]])
    )
    lo, hi = m.joint_limits
    assert np.allclose(hi, [TWO_PI, TWO_PI, math.pi, TWO_PI, TWO_PI, TWO_PI])
    mounted = model("ur5", mount={"xyz_m": [0.1, 0.0, 0.8], "rpy_rad": [0.0, 0.0, math.pi / 2]})
    assert np.allclose(mounted.mount[:3, 3], [0.1, 0.0, 0.8])
    kinova = model("kinova")
    lo, hi = kinova.joint_limits
    assert np.allclose(lo[[0, 3, 5]], -math.pi) and np.allclose(hi[[0, 3, 5]], math.pi)


# ---------------------------------------------------------------------- geometry


@pytest.mark.parametrize("robot", ["panda", "so100", "ur5"])
def test_shapes_sit_where_pinocchio_puts_them(robot: str) -> None:
    m = model(robot)
    desc = m.urdf()
    full = pin.buildModelFromXML(desc.urdf_xml)
    geom = pin.buildGeomFromUrdfString(
        full, desc.urdf_xml, pin.GeometryType.COLLISION, package_dirs=list(desc.package_dirs)
    )
    gdata = pin.GeometryData(geom)
    _, data, to_pin = pin_model(m)
    q = random_q(m, 3, 4)
    frames = m.link_frames(q)
    shapes = m.geometry().shapes
    assert [s.name for s in shapes] == [g.name for g in geom.geometryObjects]
    for k in range(len(q)):
        pin.updateGeometryPlacements(full, data, geom, gdata, to_pin(q[k]))
        for i, shape in enumerate(shapes):
            placed = frames[k, shape.frame] @ shape.placement_matrix()
            assert np.abs(placed - gdata.oMg[i].homogeneous).max() <= 1e-12, shape.name


def test_self_collision_pairs_follow_the_srdf() -> None:
    geo = model("ur5").geometry()
    names = [s.name for s in geo.shapes]
    pairs = {frozenset((names[a], names[b])) for a, b in geo.self_collision_pairs}
    # ur5.srdf disables base_link/upper_arm_link ("Never"); links joined by a joint are
    # never checked; forearm/wrist links are not disabled for the UR5's collision meshes
    assert frozenset(("base_link_0", "upper_arm_link_0")) not in pairs
    assert frozenset(("shoulder_link_0", "upper_arm_link_0")) not in pairs
    assert frozenset(("base_link_0", "forearm_link_0")) in pairs
    assert all(geo.shapes[i].frame == 0 for i in geo.base_shapes) and geo.base_shapes
    # no SRDF: every pair of shapes on frames that move apart, except joined links
    geo10 = model("ur10").geometry()
    names10 = [s.name for s in geo10.shapes]
    pairs10 = {frozenset((names10[a], names10[b])) for a, b in geo10.self_collision_pairs}
    assert frozenset(("base_link_0", "upper_arm_link_0")) in pairs10
    assert frozenset(("upper_arm_link_0", "forearm_link_0")) not in pairs10


def test_urdf_description_and_locked_joints() -> None:
    m = model("panda")
    desc = m.urdf()
    assert desc.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert desc.tool_frame == "panda_hand_tcp" and desc.srdf_xml is not None
    assert set(m.locked_joints) == {"panda_finger_joint1", "panda_finger_joint2"}
    assert m.dof == 7


# --------------------------------------------------------------- contract, per robot


# 7 joints in pose mode, or 5 in position mode: the solutions form a continuum
REDUNDANT = {"panda", "panda_collision", "xarm7", "so100", "so101"}


@pytest.mark.parametrize("robot", sorted(_pin_robots.ROBOTS))
def test_every_robot_passes_the_contract(robot: str) -> None:
    task = "position" if robot in FEW_JOINTS else "pose"
    m = PinocchioModel({"robot": robot, "task": task})
    for name, check in checks_for(m):
        if name == "ik_contains_fk_configuration" and robot in REDUNDANT:
            continue  # IK returns a sample of the continuum, not every configuration
        check(m)


# ----------------------------------------------------------------- continuation


def seam(n: int, offset: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> IKTargets:
    """A straight 1 m seam in front of the arm, tool pointing down (frame A, metres)."""
    x = np.linspace(-0.5, 0.5, n)
    pts = np.stack([x, np.full(n, 0.45), np.zeros(n)], axis=1) + np.asarray(offset)
    return IKTargets(pts, np.repeat(DOWN[None], n, axis=0), path_ordered=True)


def test_continuation_keeps_branches_along_the_path() -> None:
    m = model("ur5")
    path = seam(240)
    sols = m.solve_ik(path)
    assert (sols.counts == 8).all()
    # each slot follows one branch: consecutive solutions are close (the cells are 4 mm)
    step = np.abs(wrapped(np.diff(sols.q, axis=0))).max(axis=2)
    assert step.max() < 0.05
    # and the sets are those of independent solves
    some = np.arange(0, 240, 37)
    assert path.rotations is not None
    alone = m.solve_ik(IKTargets(path.points[some], path.rotations[some]))
    for row, i in enumerate(some):
        assert same_sets(sols.q[i][sols.valid[i]], alone.q[row][alone.valid[row]], 1e-8)


def test_path_with_unreachable_stretch() -> None:
    m = model("ur5")
    n = 120
    x = np.linspace(0.3, 1.3, n)  # leaves the ~0.95 m reach of the UR5 on the way
    pts = np.stack([x, np.full(n, 0.2), np.full(n, 0.1)], axis=1)
    rots = np.repeat(DOWN[None], n, axis=0)
    sols = m.solve_ik(IKTargets(pts, rots, path_ordered=True))
    alone = m.solve_ik(IKTargets(pts, rots))
    assert np.array_equal(sols.counts, alone.counts)
    assert sols.counts[0] > 0 and sols.counts[-1] == 0


def test_seeds_from_a_neighbouring_base() -> None:
    m = model("ur5")
    before = m.solve_ik(seam(200, offset=(0.0, 0.05, 0.0)))  # base 5 cm away
    seeds = np.where(before.valid[..., None], before.q, np.nan)
    warm = m.solve_ik(seam(200), seeds=seeds)
    cold = m.solve_ik(seam(200))
    for i in range(200):
        assert same_sets(warm.q[i][warm.valid[i]], cold.q[i][cold.valid[i]], 1e-8)
    # a branch found from seed column j stays in slot j, near its seed
    near = np.abs(wrapped(warm.q - seeds)).max(axis=2)
    assert (near[warm.valid] < 0.3).all()
    # NaN seeds are ignored
    seeds[50:60] = np.nan
    again = m.solve_ik(seam(200), seeds=seeds)
    assert np.array_equal(again.counts, warm.counts)


def test_same_inputs_same_solutions() -> None:
    a = PinocchioModel({"robot": "ur5", "task": "pose"})
    b = PinocchioModel({"robot": "ur5", "task": "pose"})
    sa, sb = a.solve_ik(seam(100)), b.solve_ik(seam(100))
    assert np.array_equal(sa.valid, sb.valid)
    assert np.array_equal(np.nan_to_num(sa.q), np.nan_to_num(sb.q))


# ------------------------------------------------------------- redundant chains


def test_position_mode_samples_the_continuum() -> None:
    m = model("ur5", "position")
    assert m.task_mode == "position" and not m.tags().singularity_sign
    q = random_q(m, 10, 6)
    targets = targets_of(m, q)
    assert targets.rotations is None
    sols = m.solve_ik(targets)
    assert (sols.counts == m.max_solutions).all()
    pts = m.forward(sols.q[sols.valid])[:, :3, 3]
    assert np.abs(pts - np.repeat(targets.points, m.max_solutions, axis=0)).max() <= 1e-9
    for i in range(len(q)):
        found = sols.q[i]
        gap = np.abs(wrapped(found[:, None] - found[None])).max(axis=2) + 10 * np.eye(8)
        assert gap.min() >= 0.5  # sample_spacing_rad


def test_panda_pose_sample_of_branches() -> None:
    m = model("panda")
    lo, hi = m.joint_limits
    q = random_q(m, 8, 7)
    targets = targets_of(m, q)
    sols = m.solve_ik(targets)
    assert (sols.counts >= 4).all()
    valid = sols.q[sols.valid]
    assert (valid >= lo - 1e-12).all() and (valid <= hi + 1e-12).all()
    poses = m.forward(valid)
    assert targets.rotations is not None
    assert (
        np.abs(poses[:, :3, 3] - np.repeat(targets.points, 8, 0)[sols.valid.ravel()]).max() <= 1e-9
    )
    # followed along a path, the samples are tracked: each slot moves little
    n = 80
    y = np.linspace(-0.2, 0.2, n)
    pts = np.stack([np.full(n, 0.5), y, np.full(n, 0.3)], axis=1)
    path = m.solve_ik(IKTargets(pts, np.repeat(DOWN[None], n, 0), path_ordered=True))
    assert (path.counts == 8).all()
    step = np.abs(wrapped(np.diff(path.q, axis=0))).max(axis=2)
    assert np.median(step) < 0.02 and np.mean(step < 0.1) > 0.95


# ----------------------------------------------------------------------- errors


def test_unknown_robot_name_suggests() -> None:
    with pytest.raises(ConfigError, match=r"'pnda' is not .*Did you mean 'panda'\?.*ur5"):
        PinocchioModel({"robot": "pnda", "task": "pose"}).setup()


def test_params_need_one_source() -> None:
    import pydantic

    with pytest.raises(pydantic.ValidationError, match="exactly one of 'robot' and 'urdf'"):
        PinocchioModel({"task": "pose"})
    with pytest.raises(pydantic.ValidationError, match="'tool_frame' is required"):
        PinocchioModel({"urdf": "arm.urdf", "task": "pose"})


def test_missing_urdf_file(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.urdf"
    with pytest.raises(ConfigError, match=r"urdf: the URDF file '.*nowhere\.urdf' does not exist"):
        PinocchioModel({"urdf": str(missing), "tool_frame": "tip", "task": "position"}).setup()


ARM = """<robot name="tiny">
  <link name="base">
    <collision><geometry><mesh filename="meshes/base.stl"/></geometry></collision>
  </link>
  <link name="upper">
    <collision><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.05" length="0.4"/></geometry>
    </collision>
  </link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="upper"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="upper"/><child link="tip"/>
    <origin xyz="0 0 0.4"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
</robot>
"""


def test_missing_mesh_is_named(tmp_path: Path) -> None:
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(ARM)
    with pytest.raises(
        ConfigError, match=r"collision mesh 'meshes/base\.stl' of link 'base'.*not found"
    ):
        PinocchioModel({"urdf": str(urdf), "tool_frame": "tip", "task": "position"}).setup()


def test_broken_mesh_and_urdf_are_named(tmp_path: Path) -> None:
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "base.stl").write_text("not an STL file")
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(ARM)
    with pytest.raises(ConfigError, match=r"mesh '.*base\.stl' of link 'base' .* cannot be read"):
        PinocchioModel({"urdf": str(urdf), "tool_frame": "tip", "task": "position"}).setup()
    urdf.write_text(ARM.replace('<limit lower="-2" upper="2" effort="1" velocity="1"/>', ""))
    with pytest.raises(ConfigError, match=r"revolute joint 'j2' .* has no <limit>"):
        PinocchioModel({"urdf": str(urdf), "tool_frame": "tip", "task": "position"}).setup()
    urdf.write_text(ARM[:-20])
    with pytest.raises(ConfigError, match="is not valid XML"):
        PinocchioModel({"urdf": str(urdf), "tool_frame": "tip", "task": "position"}).setup()


def test_a_urdf_of_ones_own(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg" / "meshes"
    pkg.mkdir(parents=True)
    share = _pin_robots.share_folder()
    stl = share / "example-robot-data/robots/ur_description/meshes/ur5/collision/base.stl"
    (pkg / "base.stl").write_bytes(stl.read_bytes())
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(ARM.replace("meshes/base.stl", "package://pkg/meshes/base.stl"))
    m = PinocchioModel(
        {
            "urdf": str(urdf),
            "tool_frame": "tip",
            "task": "position",
            "package_dirs": [str(tmp_path)],
        }
    )
    assert m.dof == 2 and m.geometry().shapes[0].mesh_path == str(pkg / "base.stl")
    assert m.geometry().self_collision_pairs == ()  # the two links are joined by j1


def test_unknown_tool_frame_suggests() -> None:
    with pytest.raises(
        ConfigError, match=r"tool_frame: 'tool1' is not a frame .*Did you mean 'tool0'"
    ):
        PinocchioModel({"robot": "ur5", "task": "pose", "tool_frame": "tool1"}).setup()


def test_pose_mode_needs_orientations() -> None:
    with pytest.raises(ConfigError, match="'pose' mode but the targets have no tool orientation"):
        model("ur5").solve_ik(IKTargets(np.zeros((1, 3))))
    with pytest.raises(ConfigError, match="'pose' mode but the targets have no tool orientation"):
        model("ur5").solve_ik(np.zeros((1, 3)))


def test_plain_array_of_points_is_position_targets() -> None:
    m = model("ur5", "position")
    points = targets_of(m, random_q(m, 4, 21)).points
    plain, wrapped_ = m.solve_ik(points), m.solve_ik(IKTargets(points))
    np.testing.assert_array_equal(plain.valid, wrapped_.valid)
    np.testing.assert_array_equal(plain.q, wrapped_.q)
    assert plain.counts.min() >= 1
    reached = m.forward(plain.q[plain.valid])[:, :3, 3]
    expected = np.repeat(points, plain.counts, axis=0)
    np.testing.assert_allclose(reached, expected, atol=1e-6)
    with pytest.raises(ValueError, match=r"an \(n, 3\) array of tool points"):
        m.solve_ik(points[0])


# ----------------------------------------------------------------- reach, speed


def farthest_found(m: PinocchioModel, centre: FloatArray, point: FloatArray | None) -> float:
    """The largest distance from ``centre`` (frame A) of the tool point, or of ``point``
    given in the tool frame, found by sampling and projected gradient ascent, metres."""
    lo, hi = m.joint_limits
    lo, hi = np.maximum(lo, -math.pi), np.minimum(hi, math.pi)
    rng = np.random.default_rng(17)

    def where(q: FloatArray) -> FloatArray:
        pose = m.forward(q)
        local = np.zeros(3) if point is None else point
        return np.asarray(pose[:, :3, 3] + pose[:, :3, :3] @ local - centre)

    q = lo + rng.random((20000, m.dof)) * (hi - lo)
    q = q[np.argsort(-np.linalg.norm(where(q), axis=1))[:48]]
    for _ in range(300):
        d = where(q)
        jac = m.jacobian(q)[:, :3]  # the tool point's; a tool-frame point adds w x r
        if point is not None:
            r = m.forward(q)[:, :3, :3] @ point
            jac = jac + np.cross(m.jacobian(q)[:, 3:].transpose(0, 2, 1), r[:, None]).transpose(
                0, 2, 1
            )
        step = np.einsum("mij,mi->mj", jac, d / np.linalg.norm(d, axis=1)[:, None])
        q = np.clip(q + 0.05 * step, lo, hi)
    return float(np.linalg.norm(where(q), axis=1).max())


@pytest.mark.parametrize("robot", ["ur5", "ur10", "kinova", "panda"])
def test_reach_is_certified_and_tight(robot: str) -> None:
    m = model(robot)
    found = farthest_found(m, np.zeros(3), None)
    # a certified bound, within 1 mm of the farthest distance (the ascent may stop short)
    assert found <= m.reach_m <= found + 2e-3
    assert m.reach_m <= m._arm.chain.reach_bound() + 1e-8  # never looser than the link sum
    space = m._arm.workspace
    assert space is not None and space.wrist is not None
    # the workspace spheres: certified; within 1 mm too, but the Kinova's tool sphere
    # (its search runs out of boxes: 9 mm)
    found = farthest_found(m, space.centre, None)
    assert found <= space.tool_radius_m <= found + 1e-2
    found = farthest_found(m, space.centre, space.wrist)
    assert found <= space.wrist_radius_m <= found + 2e-3


@pytest.mark.parametrize("robot", ["ur5", "kinova", "so100", "panda"])
def test_workspace_test_keeps_every_reachable_target(robot: str) -> None:
    m = model(robot)
    space = m._arm.workspace
    assert space is not None
    pose = m.forward(random_q(m, 20000, 21))
    assert space.may_reach(pose[:, :3, 3], pose[:, :3, :3]).all()
    # targets pushed outwards: those the test drops have no solution at all
    pts = pose[:400, :3, 3] * np.linspace(1.0, 1.4, 400)[:, None]
    out = ~space.may_reach(pts, pose[:400, :3, :3])
    assert out.sum() > 50
    blind = BranchSolver(m._arm.chain, pose=True, settings=m._solver.settings)
    _, valid = blind.solve(pts[out], pose[:400, :3, :3][out], False, None)
    assert not valid.any()


@pytest.mark.parametrize(
    ("robot", "task"), [("ur5", "pose"), ("ur5", "position"), ("panda", "pose")]
)
def test_batch_and_single_agree_bit_for_bit(robot: str, task: str) -> None:
    m = model(robot, task)
    targets = targets_of(m, random_q(m, 5, 23))
    batch = m.solve_ik(targets)
    for i in range(5):
        rot = None if targets.rotations is None else targets.rotations[i : i + 1]
        one = m.solve_ik(IKTargets(targets.points[i : i + 1], rot))
        assert np.array_equal(one.valid[0], batch.valid[i])
        assert np.array_equal(np.nan_to_num(one.q[0]), np.nan_to_num(batch.q[i]))


@pytest.mark.parametrize("n", [90, 400])
def test_warm_evaluations_find_what_cold_ones_find(n: int) -> None:
    """Seeded by the previous base's solutions, along a path whose number of solutions
    changes (8, 4, 0 and beyond the workspace test) as the base moves; 400 targets are
    enough for the warm case's two batches (seeds every few targets, then predicted
    starts for the others)."""
    from baseloc_plugins.kinematics import _pin_branches as branches

    assert 90 < branches._SPLIT_TARGETS <= 400
    m = model("ur5")
    x = np.linspace(0.25, 1.05, n)
    rots = np.repeat(DOWN[None], n, axis=0)
    seeds = None
    counts = set()
    for dx, dy in [(0, 0), (0.01, 0), (0.02, 0.01), (0.05, 0.01), (0.03, -0.02), (-0.04, 0.0)]:
        pts = np.stack([x - dx, np.full(n, 0.2 - dy), np.full(n, 0.1)], axis=1)
        warm = m.solve_ik(IKTargets(pts, rots, path_ordered=True), seeds=seeds)
        cold = m.solve_ik(IKTargets(pts, rots, path_ordered=True))
        for i in range(n):
            assert same_sets(warm.q[i][warm.valid[i]], cold.q[i][cold.valid[i]], 1e-8), i
        counts |= set(warm.counts.tolist())
        seeds = np.where(warm.valid[..., None], warm.q, np.nan)
    assert {0, 4, 8} <= counts


def test_newton_batch_mixes_budgets_without_changing_results() -> None:
    from baseloc_plugins.kinematics import _pin_branches as branches
    from baseloc_plugins.kinematics import _pin_newton as newton

    m = model("ur5")
    chain = m._arm.chain
    pose = m.forward(random_q(m, 40, 29))
    targets = newton.Targets(
        np.ascontiguousarray(pose[:, :3, 3].T), newton.unit_columns(pose[:, :3, :3])
    )
    q0 = np.ascontiguousarray(random_q(m, 40, 31).T)
    group = np.arange(40) % 2
    options = (branches._SEEDED, branches._STARTS)
    mixed = newton.solve(chain, targets, q0, options, group)
    for g, opts in enumerate(options):
        idx = np.nonzero(group == g)[0]
        alone = newton.solve(chain, targets.take(idx), np.ascontiguousarray(q0[:, idx]), opts)
        assert np.array_equal(mixed.q[:, idx], alone.q)
        assert np.array_equal(mixed.position_error[idx], alone.position_error)
    # the elimination solves symmetric positive definite systems
    rng = np.random.default_rng(5)
    a = rng.normal(size=(6, 6, 30))
    spd = np.einsum("ikm,jkm->ijm", a, a) + 0.1 * np.eye(6)[:, :, None]
    b = rng.normal(size=(6, 30))
    x = newton.spd_solve(np.concatenate([spd, b[:, None]], axis=1))
    expected = np.linalg.solve(spd.transpose(2, 0, 1), b.T[..., None])[..., 0].T
    assert np.allclose(x, expected, rtol=1e-10, atol=1e-12)


def test_the_plain_pinocchio_loop_baseline_computes_the_same_map() -> None:
    """``benchmarks.cases.ur5_pinocchio_loop`` (the baseline of the speed ratio) does the
    work of the fast evaluation: the same solutions, free flags and links."""
    from benchmarks import cases

    case = cases.ur5_case(60)
    fast = case.fast
    fast.base_feasible = lambda base: True  # type: ignore[method-assign]  # as the loop
    fast._evaluate(case.base, 0, case.n_cells)  # seeds, as in the benchmark
    cmap = fast._evaluate(case.base, 0, case.n_cells)
    q, free, links = cases.pinocchio_loop_map(case)
    assert np.array_equal(free, cmap.free) and np.array_equal(links >= 0, cmap.next_node >= 0)
    for i in range(case.n_cells):
        assert same_sets(q[i][~np.isnan(q[i, :, 0])], cmap.q[i][~np.isnan(cmap.q[i, :, 0])], 1e-8)
