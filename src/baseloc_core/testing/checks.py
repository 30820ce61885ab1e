"""The individual contract checks, chosen by plugin group and capability flags.

Each check takes a plugin instance (set up or not), works on fresh copies built from its
class and params, and raises ``AssertionError`` (or any exception) on failure.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tempfile
import threading
import time
import typing
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pydantic

from baseloc_core.environment import (
    BoxObstacle,
    Environment,
    Footprint,
    MeshObstacle,
    Obstacle,
    PointCloudObstacle,
    SphereObstacle,
)
from baseloc_core.errors import ConfigError
from baseloc_core.interfaces import (
    CollisionBackend,
    ExecutorFactory,
    KinematicModel,
    Plugin,
    SpaceEncoder,
    StageOptimizer,
)
from baseloc_core.types import (
    BasePose,
    FloatArray,
    IKSolutions,
    IKTargets,
    LinkShape,
    OptimizationResult,
    OptimizationStatus,
    RobotGeometry,
    ShapeKind,
    TaskPath,
    UrdfDescription,
    rpy_matrix,
)

CheckFn = Callable[[Any], None]


@dataclasses.dataclass(frozen=True)
class CheckReport:
    """The outcome of ``check_plugin``: every applicable check, passed, skipped or failed.

    Iterating over a report, or ``name in report``, reads the passed checks (the list
    ``check_plugin`` returned before it returned reports).

    Attributes
    ----------
    plugin:
        The plugin's name.
    passed:
        Names of the checks that passed, in the order they ran.
    skipped:
        ``{check: reason}`` for the checks listed in the plugin's ``contract_xfail`` (not
        run).
    failed:
        ``{check: "ErrorType: message"}`` for the checks that raised.
    """

    plugin: str
    passed: tuple[str, ...]
    skipped: Mapping[str, str]
    failed: Mapping[str, str]

    def __contains__(self, name: object) -> bool:
        return name in self.passed

    def __iter__(self) -> Iterator[str]:
        return iter(self.passed)

    def __len__(self) -> int:
        return len(self.passed)

    def __str__(self) -> str:
        lines = [
            f"{self.plugin}: {len(self.passed)} passed, {len(self.skipped)} skipped, "
            f"{len(self.failed)} failed"
        ]
        lines += [f"  FAILED {name}: {why}" for name, why in self.failed.items()]
        lines += [f"  skipped {name}: {why}" for name, why in self.skipped.items()]
        return "\n".join(lines)


class ContractError(AssertionError):
    """A plugin failed one or more contract checks; ``report`` has every outcome."""

    def __init__(self, report: CheckReport) -> None:
        self.report = report
        lines = [f"{name}: {why}" for name, why in report.failed.items()]
        lines += [f"(skipped {name}: {why})" for name, why in report.skipped.items()]
        super().__init__(
            f"{report.plugin} fails {len(report.failed)} contract check(s):\n  "
            + "\n  ".join(lines)
        )


def fresh(plugin: Plugin) -> Any:
    """A new, set-up instance of the plugin's class with the same params."""
    obj = type(plugin)(plugin.params)
    obj.setup()
    return obj


def _rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


# ------------------------------------------------------------------------------ common


def check_name(plugin: Plugin) -> None:
    assert re.fullmatch(r"[a-z][a-z0-9_]*", plugin.name), (
        f"name {plugin.name!r} must be short snake_case (what users type in scenario files)"
    )


def check_params_model(plugin: Plugin) -> None:
    params_cls = type(plugin).Params
    assert issubclass(params_cls, pydantic.BaseModel), "Params must be a pydantic model"
    assert params_cls.model_config.get("extra") == "forbid", "Params must forbid unknown keys"
    try:
        params_cls.model_validate({**plugin.params.model_dump(), "no_such_field_xyz": 1})
    except pydantic.ValidationError:
        pass
    else:
        raise AssertionError("Params accepted an unknown key")
    for fname, field in params_cls.model_fields.items():
        ann = str(field.annotation)
        if ("float" in ann or "int" in ann) and not field.description:
            raise AssertionError(f"Params.{fname} is numeric but has no description (units)")


def check_init_stores_params_only(plugin: Plugin) -> None:
    obj = type(plugin)(plugin.params)
    extra = set(vars(obj)) - {"params", "_is_setup"}
    assert not extra, f"the constructor sets {sorted(extra)}; do heavy work in setup()"
    assert obj.params == plugin.params


def check_setup_idempotent(plugin: Plugin) -> None:
    obj = type(plugin)(plugin.params)
    obj.setup()
    obj.setup()


def _obstacle_kinds() -> frozenset[str]:
    """The ``kind`` of every obstacle model of the environment spec."""
    union = typing.get_args(Obstacle)[0]
    return frozenset(cls.model_fields["kind"].default for cls in typing.get_args(union))


def _tag_type(plugin: Plugin) -> type[Any]:
    from baseloc_core.registry import TAG_TYPES

    return TAG_TYPES[plugin.group]


def _declared_tags(plugin: Plugin) -> Any:
    """The tags of a copy not set up (as the registry reads them); ``None`` when
    ``tags()`` raises or returns the wrong type, which ``check_tags`` reports."""
    obj: Any = type(plugin)(plugin.params)
    try:
        tags = obj.tags()
    except Exception:
        return None
    return tags if isinstance(tags, _tag_type(plugin)) else None


def check_tags(plugin: Plugin) -> None:
    expected = _tag_type(plugin)
    obj: Any = type(plugin)(plugin.params)
    try:
        tags: Any = obj.tags()
    except Exception as err:
        raise AssertionError(
            f"tags() raised {type(err).__name__}: {err}; the checks chosen by its flags "
            f"were not run"
        ) from err
    assert isinstance(tags, expected), (
        f"tags() returned {type(tags).__name__}, not {expected.__name__}; the checks chosen "
        f"by its flags were not run"
    )
    obj.setup()
    assert obj.tags() == tags, "tags() changed in setup(); flags depend on the params only"
    if isinstance(obj, KinematicModel):
        assert obj.task_mode == "position" or tags.supports_orientation, (
            "task_mode is 'pose' but supports_orientation is False"
        )
    elif isinstance(obj, CollisionBackend):
        unknown = set(tags.obstacle_kinds) - _obstacle_kinds()
        assert not unknown, f"obstacle_kinds names unknown kinds {sorted(unknown)}"
        unknown = set(tags.link_shape_kinds) - {kind.value for kind in ShapeKind}
        assert not unknown, f"link_shape_kinds names unknown kinds {sorted(unknown)}"
    elif isinstance(obj, ExecutorFactory):
        assert tags.separate_processes or not tags.multi_machine, (
            "multi_machine needs separate_processes (a job on another machine runs in "
            "another process)"
        )
        assert tags.parallel or not tags.separate_processes, (
            "separate_processes needs parallel (jobs in other processes do not run in the "
            "caller, one after the other)"
        )


# -------------------------------------------------------------------------- kinematics


def _random_q(model: KinematicModel, n: int, rng: np.random.Generator) -> FloatArray:
    lo, hi = model.joint_limits
    lo = np.maximum(lo, -math.pi)
    hi = np.minimum(hi, math.pi)
    return np.asarray(lo + rng.random((n, model.dof)) * (hi - lo))


def _targets_of(model: KinematicModel, q: FloatArray) -> IKTargets:
    pose = model.forward(q)
    rot = pose[:, :3, :3] if model.task_mode == "pose" else None
    return IKTargets(pose[:, :3, 3].copy(), rot)


def _angle_gap(a: FloatArray, b: FloatArray) -> float:
    d = (np.asarray(a) - np.asarray(b) + math.pi) % (2 * math.pi) - math.pi
    return float(np.max(np.abs(d)))


def check_kinematic_shapes(model: KinematicModel) -> None:
    m = fresh(model)
    lo, hi = m.joint_limits
    assert m.dof >= 1 and lo.shape == (m.dof,) and hi.shape == (m.dof,)
    assert np.all(lo < hi), "joint lower limits must be below upper limits"
    assert m.max_solutions >= 1 and m.reach_m > 0
    mount = m.mount
    assert mount.shape == (4, 4)
    assert np.allclose(mount[:3, :3] @ mount[:3, :3].T, np.eye(3), atol=1e-9)
    q = _random_q(m, 5, _rng())
    assert m.forward(q).shape == (5, 4, 4)
    sols = m.solve_ik(_targets_of(m, q))
    assert sols.q.shape == (5, m.max_solutions, m.dof)
    assert sols.valid.shape == (5, m.max_solutions) and sols.valid.dtype == bool


def check_ik_solutions_are_true(model: KinematicModel) -> None:
    m = fresh(model)
    q = _random_q(m, 20, _rng())
    targets = _targets_of(m, q)
    sols = m.solve_ik(targets)
    tol = 1e-9 if m.tags().exact_ik else 1e-6
    lo, hi = m.joint_limits
    for i in range(len(q)):
        for j in np.nonzero(sols.valid[i])[0]:
            pose = m.forward(sols.q[i, j][None])[0]
            err = float(np.linalg.norm(pose[:3, 3] - targets.points[i]))
            assert err <= tol * max(1.0, m.reach_m), f"solution off by {err:.3g} m"
            if targets.rotations is not None:
                rerr = float(np.linalg.norm(pose[:3, :3] - targets.rotations[i]))
                assert rerr <= 1e-6, f"orientation off by {rerr:.3g}"
            qq = sols.q[i, j]
            assert np.all(qq >= lo - 1e-9) and np.all(qq <= hi + 1e-9), "solution beyond limits"


def check_ik_contains_fk_configuration(model: KinematicModel) -> None:
    m = fresh(model)
    q = _random_q(m, 20, _rng())
    sols = m.solve_ik(_targets_of(m, q))
    missed = 0
    for i in range(len(q)):
        gaps = [_angle_gap(sols.q[i, j], q[i]) for j in np.nonzero(sols.valid[i])[0]]
        if not gaps or min(gaps) > 1e-6:
            missed += 1
    assert missed == 0, f"IK(FK(q)) missed q for {missed} of {len(q)} random configurations"


def check_ik_distinct(model: KinematicModel) -> None:
    m = fresh(model)
    q = _random_q(m, 20, _rng())
    sols = m.solve_ik(_targets_of(m, q))
    for i in range(len(q)):
        idx = np.nonzero(sols.valid[i])[0]
        for a in range(len(idx)):
            for b in range(a + 1, len(idx)):
                gap = _angle_gap(sols.q[i, idx[a]], sols.q[i, idx[b]])
                assert gap > 1e-6, "two valid solutions are equal modulo 2 pi"


def check_ik_unreachable(model: KinematicModel) -> None:
    m = fresh(model)
    far = np.array([[3.0 * m.reach_m, 0.0, 0.0]])
    rot = np.eye(3)[None] if m.task_mode == "pose" else None
    sols = m.solve_ik(IKTargets(far, rot))
    assert not sols.valid.any(), "a target three reaches away was reported reachable"


def check_ik_batch_matches_single(model: KinematicModel) -> None:
    m = fresh(model)
    q = _random_q(m, 6, _rng())
    targets = _targets_of(m, q)
    batch = m.solve_ik(targets)
    for i in range(len(q)):
        rot = None if targets.rotations is None else targets.rotations[i : i + 1]
        one = m.solve_ik(IKTargets(targets.points[i : i + 1], rot))
        a = sorted(np.round(np.mod(batch.q[i][batch.valid[i]], 2 * math.pi), 5).tolist())
        b = sorted(np.round(np.mod(one.q[0][one.valid[0]], 2 * math.pi), 5).tolist())
        assert len(a) == len(b), f"batch found {len(a)} solutions, single {len(b)}"


def check_ik_deterministic(model: KinematicModel) -> None:
    q = _random_q(model, 8, _rng())
    m1, m2 = fresh(model), fresh(model)
    s1 = m1.solve_ik(_targets_of(m1, q))
    s2 = m2.solve_ik(_targets_of(m2, q))
    assert np.array_equal(s1.valid, s2.valid)
    assert np.array_equal(np.nan_to_num(s1.q), np.nan_to_num(s2.q))


def check_link_geometry(model: KinematicModel) -> None:
    m = fresh(model)
    geo = m.geometry()
    q = _random_q(m, 3, _rng())
    frames = m.link_frames(q)
    assert frames.ndim == 4 and frames.shape[0] == 3 and frames.shape[2:] == (4, 4)
    n_frames = frames.shape[1]
    assert geo.shapes, "geometry() has no shapes"
    for shape in geo.shapes:
        assert 0 <= shape.frame < n_frames, f"shape {shape.name} names frame {shape.frame}"
    for a, b in geo.self_collision_pairs:
        assert 0 <= a < len(geo.shapes) and 0 <= b < len(geo.shapes) and a != b


def check_ik_seeds_keep_slots(model: KinematicModel) -> None:
    m = fresh(model)
    targets = _targets_of(m, _random_q(m, 6, _rng()))
    first = m.solve_ik(targets)
    # where two solutions nearly meet (near a singularity) which branch is which is not
    # defined: hold only the solutions well apart from the others of their target to it
    q = np.where(first.valid[..., None], first.q, np.nan)
    d = (q[:, :, None] - q[:, None, :] + math.pi) % (2 * math.pi) - math.pi
    gap = np.abs(d).max(axis=3)
    gap[:, np.arange(m.max_solutions), np.arange(m.max_solutions)] = np.inf
    apart = first.valid & (np.nan_to_num(gap, nan=np.inf).min(axis=2) > 1e-2)
    rows, cols = np.nonzero(apart)
    assert rows.size, "no target reached by forward kinematics was solved"
    again = m.solve_ik(targets, seeds=q)
    lost = int(np.count_nonzero(~again.valid[rows, cols]))
    assert lost == 0, f"{lost} of {rows.size} solutions given as seeds left their slot"
    gap = _angle_gap(again.q[rows, cols], first.q[rows, cols])
    assert gap <= 1e-6, f"a solution given as seed came back {gap:.3g} rad away in its slot"


def _same_solutions(a: IKSolutions, b: IKSolutions) -> bool:
    valid = np.array_equal(a.valid, b.valid)
    return valid and np.array_equal(np.nan_to_num(a.q), np.nan_to_num(b.q))


def check_ik_ignores_seeds(model: KinematicModel) -> None:
    m = fresh(model)
    rng = _rng()
    targets = _targets_of(m, _random_q(m, 6, rng))
    seeds = _random_q(m, 6 * m.max_solutions, rng).reshape(6, m.max_solutions, m.dof)
    seeds[:, 0] = np.nan
    assert _same_solutions(m.solve_ik(targets), m.solve_ik(targets, seeds)), (
        "accepts_seeds is False but seeds changed the solutions"
    )


def check_ik_honours_orientation(model: KinematicModel) -> None:
    m = fresh(model)
    poses = m.forward(_random_q(m, 4, _rng()))
    turned = poses[:, :3, :3] @ rpy_matrix((0.0, 0.0, math.pi / 2))  # about the tool z axis
    targets = IKTargets(
        np.concatenate([poses[:, :3, 3], poses[:, :3, 3]]),
        np.concatenate([poses[:, :3, :3], turned]),
    )
    sols = m.solve_ik(targets)
    assert sols.valid[:4].any(axis=1).all(), "a pose reached by forward kinematics got no solution"
    tol = (1e-9 if m.tags().exact_ik else 1e-6) * max(1.0, m.reach_m)
    assert targets.rotations is not None
    for i, j in zip(*np.nonzero(sols.valid), strict=True):
        pose = m.forward(sols.q[i, j][None])[0]
        err = float(np.linalg.norm(pose[:3, 3] - targets.points[i]))
        assert err <= tol, f"solution off by {err:.3g} m"
        rerr = float(np.linalg.norm(pose[:3, :3] - targets.rotations[i]))
        assert rerr <= 1e-6, f"orientation off by {rerr:.3g} (target {i} of {len(targets)})"


def check_singularity_sign(model: KinematicModel) -> None:
    m = fresh(model)
    q = _random_q(m, 10, _rng())
    sign = np.asarray(m.singularity_sign(q))
    assert sign.shape == (10,) and set(np.unique(sign)) <= {-1, 0, 1}


def check_urdf(model: KinematicModel) -> None:
    import xml.etree.ElementTree as ET

    m = fresh(model)
    desc = m.urdf()
    root = ET.fromstring(desc.urdf_xml)
    assert root.tag == "robot"
    joints = {j.get("name") for j in root.iter("joint")}
    assert set(desc.joint_names) <= joints, "joint_names must be URDF joints"
    assert len(desc.joint_names) == m.dof


# --------------------------------------------------------------------------- collision


def _probe_robot() -> KinematicModel:
    from baseloc_core.registry import load_plugin

    robot: KinematicModel = load_plugin(
        "baseloc.kinematic_models", "analytic_3r", {"preset": "wenger_orthogonal"}
    )
    return robot


class _ProbeVariant(KinematicModel):
    """The probe arm with other link shapes, or one that does not export URDF."""

    name: ClassVar[str] = "probe_variant"

    def __init__(
        self,
        arm: KinematicModel,
        shapes: tuple[LinkShape, ...] | None = None,
        exports_urdf: bool = True,
    ) -> None:
        super().__init__()
        self._arm, self._shapes, self._exports_urdf = arm, shapes, exports_urdf

    def tags(self) -> Any:
        return dataclasses.replace(self._arm.tags(), exports_urdf=self._exports_urdf)

    @property
    def dof(self) -> int:
        return self._arm.dof

    @property
    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        return self._arm.joint_limits

    @property
    def max_solutions(self) -> int:
        return self._arm.max_solutions

    @property
    def reach_m(self) -> float:
        return self._arm.reach_m

    @property
    def extent_m(self) -> float | None:
        return self._arm.extent_m

    @property
    def mount(self) -> FloatArray:
        return self._arm.mount

    def solve_ik(self, targets: Any, seeds: FloatArray | None = None) -> IKSolutions:
        return self._arm.solve_ik(targets, seeds)  # whatever targets the probe arm takes

    def forward(self, q: FloatArray) -> FloatArray:
        return self._arm.forward(q)

    def link_frames(self, q: FloatArray) -> FloatArray:
        return self._arm.link_frames(q)

    def geometry(self) -> RobotGeometry:
        geometry = self._arm.geometry()
        if self._shapes is None:
            return geometry
        return dataclasses.replace(geometry, shapes=self._shapes)

    def urdf(self) -> UrdfDescription:
        if not self._exports_urdf:
            raise NotImplementedError("this probe arm does not export URDF")
        return self._arm.urdf()


_FAR = BoxObstacle(name="far", center=(200.0, 200.0, 1.0), size=(1.0, 1.0, 1.0))


def _prepared(backend: CollisionBackend, env: Environment) -> tuple[Any, KinematicModel]:
    robot = _probe_robot()
    b = fresh(backend)
    b.prepare(robot, Footprint(), env)
    return b, robot


def _tool_in_world(robot: KinematicModel, q: FloatArray, base: BasePose) -> FloatArray:
    world = base.transform() @ robot.mount @ robot.forward(q[None])[0]
    return np.asarray(world[:3, 3])


def check_collision_free_far_away(backend: CollisionBackend) -> None:
    b, _ = _prepared(backend, Environment(obstacles=[_FAR], floor_collision=False))
    q = np.array([[0.0, -0.3, 0.4], [1.0, 0.2, -1.0]])
    assert not b.in_collision(q, BasePose(0.0, 0.0, 0.0)).any(), "free space reported colliding"
    assert b.footprint_free(BasePose(0.0, 0.0, 0.0))


def check_collision_detects_obstacle(backend: CollisionBackend) -> None:
    robot = _probe_robot()
    q = np.array([0.3, -0.2, 0.5])
    base = BasePose(1.0, -2.0, 0.4)
    tip = _tool_in_world(robot, q, base)
    ball = SphereObstacle(name="ball", center=tuple(tip.tolist()), radius=0.3)
    b, _ = _prepared(backend, Environment(obstacles=[ball, _FAR], floor_collision=False))
    assert b.in_collision(q[None], base)[0], "a ball around the tool point was not detected"


def _box_scene(rng: np.random.Generator) -> Environment:
    """Four tilted boxes about the arm and the floor: a mix of free and colliding."""
    boxes = [
        BoxObstacle(
            name=f"b{i}",
            center=tuple(rng.uniform(-3, 3, 3).tolist()),
            size=(1.0, 0.8, 1.2),
            rpy=tuple(rng.uniform(-1, 1, 3).tolist()),
        )
        for i in range(4)
    ]
    return Environment(obstacles=boxes, floor_collision=True)


def check_collision_vectorised_matches_single(backend: CollisionBackend) -> None:
    robot = _probe_robot()
    rng = _rng()
    q = _random_q(robot, 30, rng)
    b, _ = _prepared(backend, _box_scene(rng))
    base = BasePose(0.2, -0.1, 0.3)
    batch = b.in_collision(q, base)
    single = np.array([b.in_collision(q[i : i + 1], base)[0] for i in range(len(q))])
    assert np.array_equal(batch, single)
    assert 0 < batch.sum() < len(q), "test scene should give a mix of free and colliding"


def check_collision_base_pose_invariance(backend: CollisionBackend) -> None:
    robot = _probe_robot()
    q = _random_q(robot, 25, _rng())
    box = BoxObstacle(name="b", center=(2.0, 0.5, 1.0), size=(1.0, 2.0, 1.5), rpy=(0, 0, 0.3))
    b0, _ = _prepared(backend, Environment(obstacles=[box], floor_collision=False))
    base = BasePose(5.0, -3.0, 0.7)
    t = base.transform()
    centre = t[:3, :3] @ np.asarray(box.center) + t[:3, 3]
    moved = BoxObstacle(
        name="b", center=tuple(centre.tolist()), size=box.size, rpy=(0.0, 0.0, 0.3 + 0.7)
    )
    b1, _ = _prepared(backend, Environment(obstacles=[moved], floor_collision=False))
    assert np.array_equal(b0.in_collision(q, BasePose(0, 0, 0)), b1.in_collision(q, base))


_CONTACT_Q = np.array([0.3, -0.2, 0.5])
_CONTACT_BASE = BasePose(1.0, -2.0, 0.4)


def _ball_at_gap(robot: KinematicModel, gap_m: float) -> SphereObstacle:
    """A ball 0.3 m above the middle of the probe arm's second link at ``_CONTACT_Q``,
    whose surface is ``gap_m`` from the nearest link shape (negative: overlapping)."""
    frames = _CONTACT_BASE.transform() @ robot.mount @ robot.link_frames(_CONTACT_Q[None])[0]
    ends = []
    for shape in robot.geometry().shapes:
        assert shape.kind in (ShapeKind.CAPSULE, ShapeKind.SPHERE), "probe arm shape kind"
        f = frames[shape.frame]
        p1 = shape.p1 if shape.kind == ShapeKind.CAPSULE else shape.p0
        a, b = f[:3, :3] @ np.array(shape.p0) + f[:3, 3], f[:3, :3] @ np.array(p1) + f[:3, 3]
        ends.append((a, b, shape.radius))
    a, b, _ = ends[2]
    centre = (a + b) / 2 + np.array([0.0, 0.0, 0.3])
    clearance = math.inf
    for a, b, radius in ends:  # distance from the centre to each capsule's surface
        ab = b - a
        t = float(np.clip(np.dot(centre - a, ab) / max(float(np.dot(ab, ab)), 1e-300), 0, 1))
        clearance = min(clearance, float(np.linalg.norm(centre - a - t * ab)) - radius)
    assert clearance - gap_m > 0.05
    return SphereObstacle(name="ball", center=tuple(centre.tolist()), radius=clearance - gap_m)


def _hits_ball(backend: CollisionBackend, gap_m: float) -> bool:
    b, robot = _prepared(backend, Environment(obstacles=[_FAR], floor_collision=False))
    assert not b.in_collision(_CONTACT_Q[None], _CONTACT_BASE)[0], "probe pose reported colliding"
    env = Environment(obstacles=[_ball_at_gap(robot, gap_m), _FAR], floor_collision=False)
    b, _ = _prepared(backend, env)
    return bool(b.in_collision(_CONTACT_Q[None], _CONTACT_BASE)[0])


def check_collision_shallow_contact(backend: CollisionBackend) -> None:
    assert _hits_ball(backend, -0.002), "a ball 2 mm deep into a link was not detected"


def check_collision_exact_clearance(backend: CollisionBackend) -> None:
    assert not _hits_ball(backend, 0.002), (
        "exact is declared, but a ball 2 mm clear of every link was reported colliding"
    )


def check_collision_needs_urdf(backend: CollisionBackend) -> None:
    plain = _ProbeVariant(_probe_robot(), exports_urdf=False)
    try:
        fresh(backend).prepare(plain, Footprint(), Environment(obstacles=[_FAR]))
    except ConfigError:
        return
    raise AssertionError("needs_urdf is declared, but prepare accepted a model without URDF")


def check_collision_without_urdf(backend: CollisionBackend) -> None:
    robot = _probe_robot()
    rng = _rng()
    q = _random_q(robot, 20, rng)
    env = _box_scene(rng)
    with_urdf, _ = _prepared(backend, env)
    without = fresh(backend)
    without.prepare(_ProbeVariant(robot, exports_urdf=False), Footprint(), env)
    base = BasePose(0.2, -0.1, 0.3)
    assert np.array_equal(with_urdf.in_collision(q, base), without.in_collision(q, base)), (
        "the answers changed when the robot model does not export URDF"
    )


def _shape_of_kind(like: LinkShape, kind: ShapeKind) -> LinkShape:
    """A shape of ``kind`` in place of ``like`` (a capsule along x of its frame)."""
    placement = np.eye(4)
    placement[:3, 3] = np.add(like.p0, like.p1) / 2
    return dataclasses.replace(
        like,
        name=f"probe_{kind.value}",
        kind=kind,
        size=(1.0, 2 * like.radius, 2 * like.radius),
        length=1.0,
        placement=tuple(tuple(row) for row in placement.tolist()),
        mesh_path=str(Path("/nonexistent/probe_link.stl")),
    )


def check_rejects_unsupported_link_shapes(backend: CollisionBackend) -> None:
    robot = _probe_robot()
    shapes = robot.geometry().shapes
    supported = backend.tags().link_shape_kinds
    for kind in (k for k in ShapeKind if k.value not in supported):
        odd = _shape_of_kind(shapes[0], kind)
        variant = _ProbeVariant(robot, shapes=(odd, *shapes[1:]))
        try:
            fresh(backend).prepare(variant, Footprint(), Environment(obstacles=[_FAR]))
        except ConfigError as err:
            assert odd.name in str(err), "the error must name the link shape"
        else:
            raise AssertionError(f"prepare accepted a link shape of unsupported kind {kind!r}")


def check_footprint(backend: CollisionBackend) -> None:
    block = BoxObstacle(name="block", center=(0.0, 0.0, 0.2), size=(0.5, 0.5, 0.4))
    b, _ = _prepared(backend, Environment(obstacles=[block], floor_collision=False))
    assert not b.footprint_free(BasePose(0.0, 0.0, 0.0)), "base standing on a block"
    assert b.footprint_free(BasePose(10.0, 0.0, 0.0))


def check_rejects_unsupported_obstacles(backend: CollisionBackend) -> None:
    kinds = backend.tags().obstacle_kinds
    probes = {
        "mesh": MeshObstacle(name="mesh-probe", file=Path("missing.stl")),
        "point_cloud": PointCloudObstacle(
            name="cloud-probe", file=Path("missing.npy"), resolution_m=0.1
        ),
    }
    for kind, ob in probes.items():
        if kind in kinds:
            continue
        b = fresh(backend)
        try:
            b.prepare(_probe_robot(), Footprint(), Environment(obstacles=[ob]))
        except ConfigError as err:
            assert ob.name is not None and ob.name in str(err), "the error must name the obstacle"
        else:
            raise AssertionError(f"prepare accepted an obstacle of unsupported kind {kind!r}")


# ---------------------------------------------------------------------------- encoders


def _probe_path() -> TaskPath:
    pts = np.array([[0.3, 0.2, 1.0], [4.1, 0.2, 1.0], [4.1, 2.7, 1.6], [1.0, 3.1, 1.6]])
    return TaskPath(points=pts, rotations=np.repeat(rpy_matrix((math.pi, 0, 0))[None], 4, 0))


def check_encodes_path(encoder: SpaceEncoder) -> None:
    enc = fresh(encoder)
    path = _probe_path()
    cells = enc.encode(path)
    n = len(cells)
    assert n >= 2
    for name in ("centres", "points"):
        assert getattr(cells, name).shape == (n, 3), name
    assert cells.codes.dtype == np.uint64
    assert abs(cells.t_lo[0]) < 1e-9 and abs(cells.t_hi[-1] - path.length) < 1e-9
    assert np.all(np.diff(cells.t_lo) >= 0), "cells must be ordered by t"
    assert np.all(cells.t_lo <= cells.t_ref + 1e-12) and np.all(cells.t_ref <= cells.t_hi + 1e-12)
    assert np.all(cells.volumes > 0) and np.all(cells.sizes > 0)
    on_path = path.point_at(cells.t_ref)
    assert np.allclose(on_path, cells.points, atol=1e-9), "points must lie on the path"
    assert cells.rotations is not None and cells.rotations.shape == (n, 3, 3)
    pairs = {tuple(p) for p in cells.adjacency.tolist()}
    assert all(a < b for a, b in pairs)
    tags = enc.tags()
    if tags.contiguous:
        assert np.allclose(cells.t_hi[:-1], cells.t_lo[1:], atol=1e-9), "t-ranges must meet"
        assert all((i, i + 1) in pairs for i in range(n - 1)), "consecutive cells adjacent"
    if tags.unique_codes:
        assert len(np.unique(cells.codes)) == n


def check_encoder_deterministic(encoder: SpaceEncoder) -> None:
    a = fresh(encoder).encode(_probe_path())
    b = fresh(encoder).encode(_probe_path())
    assert np.array_equal(a.codes, b.codes) and np.array_equal(a.t_lo, b.t_lo)


# -------------------------------------------------------------------------- optimizers


def _bowl(x: FloatArray) -> float:
    return -float(np.sum((np.asarray(x) - np.array([1.3, -0.7])) ** 2))


_BOUNDS = np.array([[-3.0, 3.0], [-2.0, 2.0]])


def check_optimizer_maximizes(opt: StageOptimizer) -> None:
    res = fresh(opt).maximize(_bowl, _BOUNDS, [np.array([0.0, 0.0])], 400, 0)
    assert isinstance(res, OptimizationResult) and isinstance(res.status, OptimizationStatus)
    assert res.value > -0.05, f"maximum of a bowl missed: value {res.value:.3g} at {res.x}"
    assert np.isclose(res.value, _bowl(res.x))


def check_optimizer_bounds_and_budget(opt: StageOptimizer) -> None:
    seen: list[FloatArray] = []

    def f(x: FloatArray) -> float:
        seen.append(np.array(x))
        return -float(np.sum((np.asarray(x) - 10.0) ** 2))  # optimum outside the bounds

    res = fresh(opt).maximize(f, _BOUNDS, [np.array([2.9, 1.9])], 57, 1)
    pts = np.array(seen)
    assert len(seen) <= 57 and res.n_evals == len(seen), "budget exceeded or miscounted"
    assert np.all(pts >= _BOUNDS[:, 0] - 1e-12) and np.all(pts <= _BOUNDS[:, 1] + 1e-12)
    assert len(res.history) == res.n_evals


def check_optimizer_tiny_budget(opt: StageOptimizer) -> None:
    t0 = time.perf_counter()
    res = fresh(opt).maximize(_bowl, _BOUNDS, [np.array([0.0, 0.0])], 1, 0)
    assert time.perf_counter() - t0 < 5.0
    assert res.n_evals == 1 and isinstance(res.status, OptimizationStatus)


def _same_result(a: OptimizationResult, b: OptimizationResult) -> bool:
    return np.array_equal(a.x, b.x) and a.value == b.value and a.n_evals == b.n_evals


def _bowl_from(opt: StageOptimizer, seed: int) -> OptimizationResult:
    return opt.maximize(_bowl, _BOUNDS, [np.array([-1.0, 1.0])], 120, seed)


def check_optimizer_deterministic(opt: StageOptimizer) -> None:
    o = fresh(opt)
    r1 = _bowl_from(o, 7)
    r2 = _bowl_from(o, 7)  # solve, solve again
    r3 = _bowl_from(fresh(opt), 7)
    assert _same_result(r1, r2) and _same_result(r1, r3)


def check_optimizer_seed_independent(opt: StageOptimizer) -> None:
    o = fresh(opt)
    first = _bowl_from(o, 0)
    for seed in (1, 2**31 - 1):
        assert _same_result(first, _bowl_from(o, seed)), (
            f"stochastic is False but seed {seed} changed the result"
        )


def check_optimizer_seed_reproducible(opt: StageOptimizer) -> None:
    o = fresh(opt)
    r3, r4, r3_again = _bowl_from(o, 3), _bowl_from(o, 4), _bowl_from(o, 3)
    assert _same_result(r3, r3_again), "seed 3 again, after seed 4, gave another result"
    assert _same_result(r4, _bowl_from(fresh(opt), 4)), "seed 4 on a new instance differs"


def check_optimizer_keeps_x0(opt: StageOptimizer) -> None:
    top = np.array([1.3, -0.7])  # the bowl's maximum
    res = fresh(opt).maximize(_bowl, _BOUNDS, [top, np.array([-2.5, 1.5])], 60, 0)
    assert res.value >= _bowl(top), (
        f"started at the maximum {top.tolist()}, returned {res.value:.3g} at {res.x}"
    )


def check_optimizer_infeasible(opt: StageOptimizer) -> None:
    res = fresh(opt).maximize(lambda x: -math.inf, _BOUNDS, [np.array([0.0, 0.0])], 30, 0)
    assert res.status == OptimizationStatus.NO_FEASIBLE_POINT


# --------------------------------------------------------------------------- executors


def check_executor_runs_jobs(factory: ExecutorFactory) -> None:
    with fresh(factory).create() as pool:
        futures = [pool.submit(math.factorial, n) for n in range(6)]
        assert [f.result(timeout=120) for f in futures] == [1, 1, 2, 6, 24, 120]
        assert list(pool.map(abs, [-3, 2, -1])) == [3, 2, 1]


def check_executor_propagates_errors(factory: ExecutorFactory) -> None:
    with fresh(factory).create() as pool:
        future = pool.submit(math.sqrt, -1.0)
        try:
            future.result(timeout=120)
        except ValueError:
            return
    raise AssertionError("an exception raised by a job did not reach the caller")


def _where_job() -> tuple[int, int]:
    """Job: the process and thread it runs in."""
    return os.getpid(), threading.get_ident()


def _affine_job(a: FloatArray, b: FloatArray, scale: float) -> tuple[FloatArray, int]:
    """Job: ``a * scale + b`` and the process it ran in."""
    return a * scale + b, os.getpid()


_MEET_TIMEOUT_S = 30.0
"""How long each job of ``check_executor_runs_concurrently`` waits for the other, seconds."""


def _meet_job(folder: str, me: str, other: str, timeout_s: float) -> bool:
    """Job: leave a mark in ``folder``; True if the other job's mark appears in time."""
    Path(folder, me).touch()
    deadline = time.monotonic() + timeout_s
    while not Path(folder, other).exists():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.002)
    return True


def check_executor_runs_in_caller(factory: ExecutorFactory) -> None:
    with fresh(factory).create() as pool:
        where = pool.submit(_where_job).result(timeout=120)
    assert where == (os.getpid(), threading.get_ident()), (
        "parallel is False but the job ran outside the caller's thread"
    )


def check_executor_shares_process(factory: ExecutorFactory) -> None:
    with fresh(factory).create() as pool:
        pid, _ = pool.submit(_where_job).result(timeout=120)
    assert pid == os.getpid(), "separate_processes is False but the job ran in another process"


def check_executor_pickles_jobs(factory: ExecutorFactory) -> None:
    a = np.arange(12, dtype=np.float32).reshape(3, 4)
    b = np.linspace(0.0, 1.0, 4)
    with fresh(factory).create() as pool:
        out, pid = pool.submit(_affine_job, a, b, 2.5).result(timeout=120)
    assert pid != os.getpid(), "separate_processes is declared but the job ran in the caller"
    expected = a * 2.5 + b
    assert isinstance(out, np.ndarray) and out.dtype == expected.dtype
    assert np.array_equal(out, expected), "the job's numpy result changed on its way back"


def check_executor_runs_concurrently(factory: ExecutorFactory) -> None:
    # each job waits for the other's mark: both succeed only if they ran at the same time
    with tempfile.TemporaryDirectory() as folder, fresh(factory).create() as pool:
        jobs = [
            pool.submit(_meet_job, folder, "a", "b", _MEET_TIMEOUT_S),
            pool.submit(_meet_job, folder, "b", "a", _MEET_TIMEOUT_S),
        ]
        met = [job.result(timeout=_MEET_TIMEOUT_S + 120) for job in jobs]
    assert all(met), (
        f"parallel is declared but two jobs, each waiting up to {_MEET_TIMEOUT_S:g} s for "
        f"the other, never ran at the same time"
    )


# ------------------------------------------------------------------------------ choice


def checks_for(plugin: Plugin) -> list[tuple[str, CheckFn]]:
    """The checks that apply to ``plugin``, by group and capability flags.

    When ``tags()`` raises or returns the wrong type, the ``tags`` check fails and the
    checks its flags would choose are left out.
    """
    out: list[tuple[str, CheckFn]] = [
        ("name", check_name),
        ("params_model", check_params_model),
        ("init_stores_params_only", check_init_stores_params_only),
        ("setup_idempotent", check_setup_idempotent),
        ("tags", check_tags),
    ]
    tags = _declared_tags(plugin)
    if isinstance(plugin, KinematicModel):
        out += [
            ("kinematic_shapes", check_kinematic_shapes),
            ("ik_solutions_are_true", check_ik_solutions_are_true),
            ("ik_contains_fk_configuration", check_ik_contains_fk_configuration),
            ("ik_distinct", check_ik_distinct),
            ("ik_unreachable", check_ik_unreachable),
            ("ik_batch_matches_single", check_ik_batch_matches_single),
            ("ik_deterministic", check_ik_deterministic),
            ("link_geometry", check_link_geometry),
        ]
        if tags is not None:
            if tags.accepts_seeds:
                out.append(("ik_seeds_keep_slots", check_ik_seeds_keep_slots))
            else:
                out.append(("ik_ignores_seeds", check_ik_ignores_seeds))
            if tags.supports_orientation and plugin.task_mode == "pose":
                out.append(("ik_honours_orientation", check_ik_honours_orientation))
            if tags.singularity_sign:
                out.append(("singularity_sign", check_singularity_sign))
            if tags.exports_urdf:
                out.append(("urdf", check_urdf))
    elif isinstance(plugin, CollisionBackend):
        out += [
            ("collision_free_far_away", check_collision_free_far_away),
            ("collision_detects_obstacle", check_collision_detects_obstacle),
            ("collision_shallow_contact", check_collision_shallow_contact),
            ("collision_vectorised_matches_single", check_collision_vectorised_matches_single),
            ("collision_base_pose_invariance", check_collision_base_pose_invariance),
            ("footprint", check_footprint),
            ("rejects_unsupported_obstacles", check_rejects_unsupported_obstacles),
        ]
        if tags is not None:
            if tags.exact:
                out.append(("collision_exact_clearance", check_collision_exact_clearance))
            if tags.needs_urdf:
                out.append(("collision_needs_urdf", check_collision_needs_urdf))
            else:
                out.append(("collision_without_urdf", check_collision_without_urdf))
                if set(ShapeKind) - set(tags.link_shape_kinds):
                    out.append(
                        ("rejects_unsupported_link_shapes", check_rejects_unsupported_link_shapes)
                    )
    elif isinstance(plugin, SpaceEncoder):
        out += [
            ("encodes_path", check_encodes_path),
            ("encoder_deterministic", check_encoder_deterministic),
        ]
    elif isinstance(plugin, StageOptimizer):
        out += [
            ("optimizer_maximizes", check_optimizer_maximizes),
            ("optimizer_bounds_and_budget", check_optimizer_bounds_and_budget),
            ("optimizer_tiny_budget", check_optimizer_tiny_budget),
            ("optimizer_deterministic", check_optimizer_deterministic),
            ("optimizer_infeasible", check_optimizer_infeasible),
        ]
        if tags is not None:
            if tags.stochastic:
                out.append(("optimizer_seed_reproducible", check_optimizer_seed_reproducible))
            else:
                out.append(("optimizer_seed_independent", check_optimizer_seed_independent))
            if tags.uses_x0:
                out.append(("optimizer_keeps_x0", check_optimizer_keeps_x0))
    elif isinstance(plugin, ExecutorFactory):
        out += [
            ("executor_runs_jobs", check_executor_runs_jobs),
            ("executor_propagates_errors", check_executor_propagates_errors),
        ]
        if tags is not None:
            if not tags.parallel:
                out.append(("executor_runs_in_caller", check_executor_runs_in_caller))
            elif not tags.multi_machine:  # the jobs meet through this machine's files
                out.append(("executor_runs_concurrently", check_executor_runs_concurrently))
            if tags.separate_processes:
                out.append(("executor_pickles_jobs", check_executor_pickles_jobs))
            else:
                out.append(("executor_shares_process", check_executor_shares_process))
    return out
