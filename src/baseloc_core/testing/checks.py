"""The individual contract checks, chosen by plugin group and capability flags.

Each check takes a plugin instance (set up or not), works on fresh copies built from its
class and params, and raises ``AssertionError`` (or any exception) on failure.
"""

from __future__ import annotations

import math
import re
import time
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Any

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
    IKTargets,
    OptimizationResult,
    OptimizationStatus,
    ShapeKind,
    TaskPath,
    rpy_matrix,
)

CheckFn = Callable[[Any], None]


class ContractError(AssertionError):
    """A plugin failed one or more contract checks."""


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


def check_collision_vectorised_matches_single(backend: CollisionBackend) -> None:
    robot = _probe_robot()
    rng = _rng()
    q = _random_q(robot, 30, rng)
    boxes = [
        BoxObstacle(
            name=f"b{i}",
            center=tuple(rng.uniform(-3, 3, 3).tolist()),
            size=(1.0, 0.8, 1.2),
            rpy=tuple(rng.uniform(-1, 1, 3).tolist()),
        )
        for i in range(4)
    ]
    b, _ = _prepared(backend, Environment(obstacles=boxes, floor_collision=True))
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


def check_optimizer_deterministic(opt: StageOptimizer) -> None:
    o = fresh(opt)
    r1 = o.maximize(_bowl, _BOUNDS, [np.array([-1.0, 1.0])], 120, 7)
    r2 = o.maximize(_bowl, _BOUNDS, [np.array([-1.0, 1.0])], 120, 7)  # solve, solve again
    r3 = fresh(opt).maximize(_bowl, _BOUNDS, [np.array([-1.0, 1.0])], 120, 7)
    for r in (r2, r3):
        assert np.array_equal(r1.x, r.x) and r1.value == r.value and r1.n_evals == r.n_evals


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
            if tags.singularity_sign:
                out.append(("singularity_sign", check_singularity_sign))
            if tags.exports_urdf:
                out.append(("urdf", check_urdf))
    elif isinstance(plugin, CollisionBackend):
        out += [
            ("collision_free_far_away", check_collision_free_far_away),
            ("collision_detects_obstacle", check_collision_detects_obstacle),
            ("collision_vectorised_matches_single", check_collision_vectorised_matches_single),
            ("collision_base_pose_invariance", check_collision_base_pose_invariance),
            ("footprint", check_footprint),
            ("rejects_unsupported_obstacles", check_rejects_unsupported_obstacles),
        ]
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
    elif isinstance(plugin, ExecutorFactory):
        out += [
            ("executor_runs_jobs", check_executor_runs_jobs),
            ("executor_propagates_errors", check_executor_propagates_errors),
        ]
    return out
