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
