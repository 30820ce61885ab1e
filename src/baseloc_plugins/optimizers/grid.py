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

    The grid has ``points_per_axis`` points on each axis (bounds included). Each refinement
    round evaluates a grid of the same size over a box half as large as the previous
    spacing times ``points_per_axis``, centred on the best point so far. Points are
    visited in a fixed order, so the result depends on nothing but the inputs.
    """

    name: ClassVar[str] = "grid"

    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid", frozen=True)

        points_per_axis: int = Field(9, ge=2, description="Grid points per axis (count).")
        refinements: int = Field(
            2, ge=0, description="Zoom-in rounds around the best point (count)."
        )

    params: Params

    def tags(self) -> OptimizerTags:
        return OptimizerTags(uses_x0=False, stochastic=False)

    def maximize(
        self,
        objective: Objective,
        bounds: FloatArray,
        x0: Sequence[FloatArray],
        budget: int,
        seed: int,
    ) -> OptimizationResult:
        f = BudgetedObjective(objective, bounds, budget)
        n = self.params.points_per_axis
        lower, upper = f.lower.copy(), f.upper.copy()
        status = OptimizationStatus.CONVERGED
        try:
            for _ in range(self.params.refinements + 1):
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
