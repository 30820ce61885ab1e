"""Exhaustive grid search: a slow, predictable baseline for the stage optimization."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from baseloc_core.interfaces import Objective, OptimizerTags, StageOptimizer
from baseloc_core.types import FloatArray, OptimizationResult, OptimizationStatus
from baseloc_plugins.optimizers._budget import BudgetedObjective, BudgetExhaustedError


class GridSearch(StageOptimizer):
    """Evaluates a regular grid over the bounds, optionally refined around the best point.

    The grid has ``n`` points on each axis (bounds included): ``points_per_axis``, or,
    when a grid that fine does not fit in the evaluation budget, the largest ``n`` with
    ``n ** d <= budget`` (at least 2), so that one pass always covers the whole box rather
    than stopping part-way through it. Each refinement round evaluates a grid of the same
    size over the box of one spacing on either side of the best point so far (clipped to
    the bounds); a round runs only when it fits whole in the remaining budget, and a
    skipped round ends the search as ``budget_exhausted``. Points are visited in a fixed
    order, so the result depends on nothing but the inputs.
    """

    name: ClassVar[str] = "grid"

    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid", frozen=True)

        points_per_axis: int = Field(
            9,
            ge=2,
            description="Grid points per axis (count). An upper bound: when "
            "points_per_axis ** d exceeds the budget (evaluations per state), the grid has "
            "the largest n ** d <= budget points, n >= 2.",
        )
        refinements: int = Field(
            2,
            ge=0,
            description="Zoom-in rounds around the best point (count); each needs a whole "
            "grid of evaluations, and rounds that no longer fit in the budget are skipped.",
        )

    params: Params

    def tags(self) -> OptimizerTags:
        return OptimizerTags(uses_x0=False, stochastic=False)

    def _points_per_axis(self, dim: int, budget: int) -> int:
        """Grid points per axis for ``dim`` axes and ``budget`` evaluations: the largest
        ``n <= points_per_axis`` with ``n ** dim <= budget``, and at least 2."""
        n = 2
        while n < self.params.points_per_axis and (n + 1) ** dim <= budget:
            n += 1
        return n

    def maximize(
        self,
        objective: Objective,
        bounds: FloatArray,
        x0: Sequence[FloatArray],
        budget: int,
        seed: int,
    ) -> OptimizationResult:
        f = BudgetedObjective(objective, bounds, budget)
        dim = f.lower.size
        n = self._points_per_axis(dim, budget)
        lower, upper = f.lower.copy(), f.upper.copy()
        status = OptimizationStatus.CONVERGED
        try:
            for round_ in range(self.params.refinements + 1):
                if round_ and n**dim > f.remaining:
                    status = OptimizationStatus.BUDGET_EXHAUSTED
                    break
                axes = [np.linspace(lo, hi, n) for lo, hi in zip(lower, upper, strict=True)]
                for point in itertools.product(*axes):
                    f(np.array(point))
                assert f.best_x is not None
                half = (upper - lower) / (n - 1)
                lower = np.maximum(f.best_x - half, f.lower)
                upper = np.minimum(f.best_x + half, f.upper)
        except BudgetExhaustedError:
            status = OptimizationStatus.BUDGET_EXHAUSTED
        return f.result(status)
