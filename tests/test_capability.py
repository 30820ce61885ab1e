"""The vectorised capability evaluator agrees with the plain reference, and eq. 13 semantics."""

from __future__ import annotations

import numpy as np
import pytest

from baseloc_core.capability import (
    CapabilityEvaluator,
    ContinuityRule,
    ReferenceCapabilityEvaluator,
)
from baseloc_core.environment import (
    BoxObstacle,
    CylinderObstacle,
    Environment,
    FloorRegion,
    Footprint,
    SphereObstacle,
)
from baseloc_core.registry import load_plugin
from baseloc_core.types import BasePose, CapabilityMap, NodeStatus, TaskPath


def _world(seed: int, n_obstacles: int = 6):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    robot = load_plugin(
        "baseloc.kinematic_models",
        "analytic_3r",
        {"preset": "wenger_orthogonal", "link_radius_m": 0.1, "mount": {"xyz_m": [0, 0, 1.2]}},
    )
    obstacles = []
    for i in range(n_obstacles):
        c = rng.uniform([-4, -4, 0.5], [4, 4, 2.0])
        kind = i % 3
        if kind == 0:
            obstacles.append(
                BoxObstacle(
                    name=f"b{i}",
                    center=tuple(c),
                    size=tuple(rng.uniform(0.3, 1.5, 3)),
                    rpy=(0.0, 0.0, float(rng.uniform(-1, 1))),
                )
            )
        elif kind == 1:
            obstacles.append(
                CylinderObstacle(
                    name=f"c{i}", center=tuple(c), radius=float(rng.uniform(0.2, 0.6)), length=2.0
                )
            )
        else:
            obstacles.append(
                SphereObstacle(name=f"s{i}", center=tuple(c), radius=float(rng.uniform(0.2, 0.6)))
            )
    env = Environment(obstacles=obstacles, floor_collision=True)
    collision = load_plugin("baseloc.collision_backends", "primitives", {})
    collision.prepare(robot, Footprint(), env)
    pts = np.cumsum(rng.uniform([0.3, 0.3, 0.0], [1.5, 1.5, 0.15], (6, 3)), axis=0) - [3, 3, 0]
    pts[:, 2] += 1.2
    encoder = load_plugin("baseloc.space_encoders", "octree", {"cell_size_m": 0.25})
    cells = encoder.encode(TaskPath(points=pts))
    return robot, collision, cells, rng


def _assert_same(a: CapabilityMap, b: CapabilityMap) -> None:
    np.testing.assert_array_equal(a.free, b.free)
    np.testing.assert_array_equal(a.cell_status, b.cell_status)
    np.testing.assert_array_equal(np.isnan(a.q), np.isnan(b.q))
    np.testing.assert_allclose(np.nan_to_num(a.q), np.nan_to_num(b.q), atol=1e-12)
    np.testing.assert_array_equal(a.next_node, b.next_node)
    np.testing.assert_array_equal(a.run_end, b.run_end)
    np.testing.assert_allclose(a.cum_volume, b.cum_volume, rtol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_fast_matches_reference(seed: int) -> None:
    robot, collision, cells, rng = _world(seed)
    rule = ContinuityRule(gain_rad_per_m=float(rng.uniform(2, 6)))
    fast = CapabilityEvaluator(robot, collision, cells, rule)
    ref = ReferenceCapabilityEvaluator(robot, collision, cells, rule)
    for _ in range(4):
        base = BasePose(*rng.uniform([-3, -3, -3], [3, 3, 3]))
        lo = int(rng.integers(0, len(cells) // 2))
        hi = int(rng.integers(lo + 1, len(cells) + 1))
        a, b = fast.evaluate(base, lo, hi), ref.evaluate(base, lo, hi)
        _assert_same(a, b)
        assert a.value() == pytest.approx(b.value())


def test_maps_mix_every_status() -> None:
    """The agreement test is only meaningful if the scenes exercise every case."""
    seen: set[int] = set()
    linked = broken = 0
    for seed in range(6):
        robot, collision, cells, rng = _world(seed)
        fast = CapabilityEvaluator(robot, collision, cells, ContinuityRule())
        for _ in range(4):
            m = fast.evaluate(BasePose(*rng.uniform([-3, -3, -3], [3, 3, 3])))
            seen |= set(np.unique(m.cell_status).tolist())
            linked += int((m.next_node >= 0).sum())
            broken += int((m.free[:-1] & (m.next_node < 0)).sum())
    assert {NodeStatus.FREE, NodeStatus.OUT_OF_REACH, NodeStatus.COLLISION} <= seen
    assert linked > 0 and broken > 0


def test_chains_follow_edges_and_best_run_is_largest() -> None:
    robot, collision, cells, _rng = _world(3)
    ev = CapabilityEvaluator(robot, collision, cells, ContinuityRule())
    m = ev.evaluate(BasePose(0.5, 0.2, 0.0))
    # brute force over every chain start
    best = 0.0
    for i in range(m.n_cells):
        for j in np.nonzero(m.free[i])[0]:
            end = i
            node = j
            while end < m.n_cells - 1 and m.next_node[end, node] >= 0:
                node = m.next_node[end, node]
                end += 1
            assert m.run_end[i, j] == end
            best = max(best, m.run_volume(i, end))
    assert m.value() == pytest.approx(best)
    run = m.best_run()
    assert run is not None
    nodes = m.follow(run[0], run[2], run[1])
    assert all(m.free[run[0] + k, n] for k, n in enumerate(nodes))


def test_one_to_one_matching() -> None:
    robot, collision, cells, _ = _world(1)
    m = CapabilityEvaluator(robot, collision, cells, ContinuityRule(gain_rad_per_m=50)).evaluate(
        BasePose(0.0, 0.0, 0.0)
    )
    for row in m.next_node:
        targets = row[row >= 0]
        assert len(targets) == len(set(targets.tolist()))


def test_base_outside_floor_region_is_infeasible() -> None:
    robot, collision, cells, _ = _world(2)
    region = FloorRegion(polygon=[(-1, -1), (1, -1), (1, 1), (-1, 1)])
    ev = CapabilityEvaluator(robot, collision, cells, ContinuityRule(), region)
    m = ev.evaluate(BasePose(5.0, 5.0, 0.0))
    assert np.all(m.cell_status == NodeStatus.BASE_INFEASIBLE) and not m.free.any()


def test_segment_value_semantics() -> None:
    robot, collision, cells, _rng = _world(4, n_obstacles=0)
    ev = CapabilityEvaluator(robot, collision, cells, ContinuityRule())
    m = ev.evaluate(BasePose(*cells.points[len(cells) // 2, :2], 0.0))
    run = m.best_run()
    assert run is not None
    first, last, _ = run
    v = ev.segment_value(m, first, last, penalty=10.0)
    assert v.start_included and v.objective == pytest.approx(m.run_volume(first, last))
    assert v.output_state == pytest.approx(cells.t_hi[last])
    # a shorter segment counts only its own cells, but the output state is where the chain ends
    mid = (first + last) // 2
    short = ev.segment_value(m, first, mid, penalty=10.0)
    assert short.stage_return == pytest.approx(m.run_volume(first, mid))
    assert short.output_state >= cells.t_hi[mid]
    # the reach tie-break never outweighs a cell
    w = 0.5 * float(cells.volumes.min()) / cells.path_length
    tied = ev.segment_value(m, first, mid, penalty=10.0, reach_weight=w)
    assert 0 <= tied.objective - short.stage_return < float(cells.volumes.min())


# ------------------------------------------------------------------ floor region and footprint

L_SHAPE = FloorRegion(polygon=[(-3, -3), (3, -3), (3, 0), (0, 0), (0, 3), (-3, 3)])


def test_footprint_corners_turn_with_the_yaw() -> None:
    fp = Footprint(length_m=1.2, width_m=0.9)
    np.testing.assert_allclose(
        fp.corners(17.01, 30.0, 0.0),
        [[17.61, 30.45], [16.41, 30.45], [16.41, 29.55], [17.61, 29.55]],
    )
    turned = fp.corners(1.0, 2.0, np.pi / 2)  # heading +y: the length runs along y
    np.testing.assert_allclose(turned.min(axis=0), [0.55, 1.4], atol=1e-12)
    np.testing.assert_allclose(turned.max(axis=0), [1.45, 2.6], atol=1e-12)


def test_floor_region_encloses_the_whole_rectangle() -> None:
    fp = Footprint(length_m=1.0, width_m=0.5)
    # centre inside, one side out
    assert L_SHAPE.contains(-2.8, -2.0) and not L_SHAPE.encloses(fp.corners(-2.8, -2.0, 0.0))
    assert L_SHAPE.encloses(fp.corners(-2.4, -2.0, 0.0))
    # fits across the narrow way only when turned
    assert not L_SHAPE.encloses(fp.corners(-2.7, 0.0, 0.0))
    assert L_SHAPE.encloses(fp.corners(-2.7, 0.0, np.pi / 2))
    # an edge of the body crosses the notch, though all four corners are inside the L
    strip = np.array([[2.5, -0.5], [-0.5, 2.5], [-0.6, 2.4], [2.4, -0.6]])
    assert all(L_SHAPE.contains(x, y) for x, y in strip) and not L_SHAPE.encloses(strip)
    # no edge crosses, but the notch reaches in through two corners on its edges (corners
    # on the boundary count as inside for this orientation of the L)
    notch_low_left = FloorRegion(polygon=[(-3, 0), (0, 0), (0, -3), (3, -3), (3, 3), (-3, 3)])
    diamond = np.array([[0.0, 0.5], [-0.5, 0.0], [0.0, -0.5], [0.5, 0.0]])
    assert all(notch_low_left.contains(x, y) for x, y in diamond)
    assert not notch_low_left.encloses(diamond)
    assert notch_low_left.encloses(diamond + np.array([0.5, 0.5]))


def _near_the_edge_of(
    region: FloorRegion, fp: Footprint
) -> tuple[CapabilityEvaluator, ReferenceCapabilityEvaluator, np.random.Generator]:
    robot, collision, cells, rng = _world(5, n_obstacles=0)
    rule = ContinuityRule()
    fast = CapabilityEvaluator(robot, collision, cells, rule, region, footprint=fp)
    ref = ReferenceCapabilityEvaluator(robot, collision, cells, rule, region, footprint=fp)
    return fast, ref, rng


def test_fast_and_reference_agree_on_bases_near_the_floor_edge() -> None:
    fp = Footprint(length_m=1.2, width_m=0.9)
    fast, ref, rng = _near_the_edge_of(L_SHAPE, fp)
    outcomes = set()
    for _ in range(40):
        base = BasePose(*rng.uniform([-3.2, -3.2, -np.pi], [0.5, 0.5, np.pi]))
        a, b = fast.evaluate(base), ref.evaluate(base)
        _assert_same(a, b)
        blocked = bool(np.all(a.cell_status == NodeStatus.BASE_INFEASIBLE))
        assert blocked == (not L_SHAPE.encloses(fp.corners(*base.as_tuple())))
        outcomes.add((L_SHAPE.contains(base.x, base.y), blocked))
    # bases inside and out, and some whose centre is inside but whose body is not
    assert {(True, False), (True, True), (False, True)} <= outcomes


def test_paper_base_whose_body_leaves_the_floor_is_infeasible() -> None:
    """BasePose(17.01, 30): the centre lies in the paper's floor x >= 17 m, but the 1.2 m
    long body reaches x = 16.41 m."""
    from baseloc_core.scenario import Run, load_builtin

    scenario = load_builtin()
    run = Run.build(scenario)
    floor, fp = scenario.environment.floor_region, scenario.robot.footprint
    assert floor is not None and floor.contains(17.01, 30.0)
    rule = ContinuityRule()
    for ev in (
        CapabilityEvaluator(run.robot, run.collision, run.cells, rule, floor, footprint=fp),
        ReferenceCapabilityEvaluator(
            run.robot, run.collision, run.cells, rule, floor, footprint=fp
        ),
    ):
        assert not ev.base_feasible(BasePose(17.01, 30.0))
        assert np.all(ev.evaluate(BasePose(17.01, 30.0)).cell_status == NodeStatus.BASE_INFEASIBLE)
        assert ev.base_feasible(BasePose(17.61, 30.0))  # the body's back edge on x = 17.01
        assert not ev.base_feasible(BasePose(17.61, 30.0, np.pi / 4))  # turned, a corner out
