"""Stage optimizers beyond the contract kit: our Nelder-Mead against scipy's."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from baseloc_core.registry import load_plugin
from baseloc_core.types import OptimizationStatus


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
