"""Stage optimizers beyond the contract kit: our Nelder-Mead against scipy's."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from baseloc_core.registry import load_plugin
from baseloc_core.types import OptimizationResult, OptimizationStatus


def rosenbrock(x: np.ndarray) -> float:
    return float((1 - x[0]) ** 2 + 100 * (x[1] - x[0] ** 2) ** 2)


def test_nelder_mead_finds_rosenbrock_like_scipy() -> None:
    nm = load_plugin(
        "baseloc.stage_optimizers",
        "nelder_mead",
        {"n_starts": 1, "initial_step": 0.5, "xatol": 1e-6, "fatol": 1e-10},
    )
    bounds = np.array([[-3.0, 3.0], [-3.0, 3.0]])
    ours = nm.maximize(lambda x: -rosenbrock(x), bounds, [np.array([-1.2, 1.0])], 2000, 0)
    theirs = minimize(
        rosenbrock,
        [-1.2, 1.0],
        method="Nelder-Mead",
        options={"xatol": 1e-6, "fatol": 1e-10, "maxfev": 2000},
    )
    assert ours.status == OptimizationStatus.CONVERGED
    np.testing.assert_allclose(ours.x, [1.0, 1.0], atol=1e-4)
    np.testing.assert_allclose(ours.x, theirs.x, atol=1e-4)
    assert ours.n_evals < 2 * theirs.nfev  # same method, a comparable effort


def test_nelder_mead_respects_bounds_at_the_optimum() -> None:
    nm = load_plugin("baseloc.stage_optimizers", "nelder_mead", {"n_starts": 1})
    bounds = np.array([[0.0, 1.0], [0.0, 1.0]])
    res = nm.maximize(
        lambda x: -float(np.sum((x - 2.0) ** 2)), bounds, [np.array([0.5, 0.5])], 300, 0
    )
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=0.02)


@pytest.mark.parametrize("name", ["nelder_mead", "grid", "differential_evolution"])
def test_plateaus_and_steps(name: str) -> None:
    """Stage costs are step functions of the base: a staircase towards the optimum."""
    opt = load_plugin("baseloc.stage_optimizers", name, {})
    bounds = np.array([[-5.0, 5.0], [-5.0, 5.0]])

    def stairs(x: np.ndarray) -> float:
        return -float(np.floor(4 * np.hypot(x[0] - 2.0, x[1] + 1.0)))

    res = opt.maximize(stairs, bounds, [np.array([-3.0, 3.0])], 400, 1)
    assert np.hypot(res.x[0] - 2.0, res.x[1] + 1.0) < 1.0


def _recorded(
    name: str, params: dict[str, object], dim: int, budget: int
) -> tuple[OptimizationResult, np.ndarray]:
    """Maximise f = x_0 on [0, 1]^dim; the result and every point evaluated."""
    seen: list[np.ndarray] = []

    def f(x: np.ndarray) -> float:
        seen.append(np.array(x))
        return float(x[0])

    opt = load_plugin("baseloc.stage_optimizers", name, params)
    bounds = np.array([[0.0, 1.0]] * dim)
    res = opt.maximize(f, bounds, [np.full(dim, 0.5)], budget, 0)
    return res, np.array(seen)


def test_grid_fits_one_whole_pass_in_the_budget() -> None:
    """The default 9 x 9 grid needs 81 evaluations; with the default 60 per state the grid
    shrinks to 7 x 7 = 49 and still reaches the bounds (it used to stop at x = 0.75)."""
    res, seen = _recorded("grid", {}, 2, 60)
    assert res.value == 1.0 and res.n_evals == 49 == len(seen)
    axis = np.linspace(0.0, 1.0, 7)
    np.testing.assert_array_equal(seen, [[a, b] for a in axis for b in axis])
    # the refinement rounds (49 evaluations each) do not fit in the 11 left: skipped, said so
    assert res.status == OptimizationStatus.BUDGET_EXHAUSTED
    res, _ = _recorded("grid", {"refinements": 0}, 2, 60)
    assert (res.value, res.n_evals, res.status) == (1.0, 49, OptimizationStatus.CONVERGED)


@pytest.mark.parametrize(
    ("dim", "budget", "per_axis"),
    [(2, 81, 9), (2, 1000, 9), (2, 80, 8), (3, 60, 3), (3, 64, 4), (1, 5, 5), (2, 3, 2)],
)
def test_grid_size_from_the_budget(dim: int, budget: int, per_axis: int) -> None:
    res, seen = _recorded("grid", {"refinements": 0}, dim, budget)
    assert res.n_evals == min(per_axis**dim, budget) <= budget
    for axis in range(dim):
        values = np.unique(seen[:, axis])
        expected = np.linspace(0.0, 1.0, per_axis)[: len(values)]
        np.testing.assert_allclose(values, expected)
    if per_axis**dim <= budget:  # a whole pass: the maximum x_0 = 1 is on the grid
        assert res.value == 1.0 and res.status == OptimizationStatus.CONVERGED
    else:  # not even 2 points per axis fit
        assert res.status == OptimizationStatus.BUDGET_EXHAUSTED


def test_grid_refines_only_with_whole_rounds() -> None:
    res, seen = _recorded("grid", {"points_per_axis": 5, "refinements": 2}, 2, 60)
    assert res.n_evals == 50 == len(seen)  # 25 + 25; a third round of 25 would exceed 60
    assert res.status == OptimizationStatus.BUDGET_EXHAUSTED
    second = seen[25:]
    assert second[:, 0].min() == pytest.approx(0.75) and second[:, 0].max() == 1.0


def test_differential_evolution_starts_from_a_latin_hypercube() -> None:
    """The first popsize x d evaluations are the initial population: apart from the start
    point that replaces member 0, one member in each of the slices of every axis."""
    popsize, dim = 8, 2
    res, seen = _recorded("differential_evolution", {"popsize": popsize}, dim, 200)
    members = popsize * dim
    assert res.n_evals > members
    np.testing.assert_array_equal(seen[0], [0.5, 0.5])  # the start point
    population = seen[1:members]
    for axis in range(dim):
        slices = np.floor(population[:, axis] * members).astype(int)
        assert len(set(slices.tolist())) == members - 1  # distinct slices of the 16
        assert slices.min() >= 0 and slices.max() < members
