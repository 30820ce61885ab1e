"""Nelder-Mead downhill simplex, bounded and multi-started (the paper's direct search)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.optimize import minimize

from baseloc_core.interfaces import Objective, OptimizerTags, StageOptimizer
from baseloc_core.types import FloatArray, OptimizationResult, OptimizationStatus
from baseloc_plugins.optimizers._budget import BudgetedObjective, BudgetExhaustedError

_INFEASIBLE = 1e30  # what the simplex sees for -inf: it contracts away from such points


class NelderMead(StageOptimizer):
    """Nelder & Mead (1965) simplex search, as the paper uses for eq. (2).

    Runs scipy's bounded Nelder-Mead from each starting point in turn (best first) until
    the evaluation budget is spent or ``n_starts`` searches have converged. The initial
    simplex around a start point ``x0`` is ``x0`` plus ``initial_step`` along each axis,
    flipped inwards when it would leave the bounds.
    """

    name: ClassVar[str] = "nelder_mead"

    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid", frozen=True)

        n_starts: int = Field(
            2, ge=1, description="Simplex searches, from the best start points (count)."
        )
        initial_step: float = Field(
            0.5,
            gt=0,
            description="Edge of the initial simplex along each axis (metres for base x, y; "
            "radians for yaw).",
        )
        xatol: float = Field(
            0.01, gt=0, description="Convergence: simplex size, in the units of x (metres)."
        )
        fatol: float = Field(
            1e-9,
            ge=0,
            description="Convergence: spread of objective values (objective units: m^3 for the "
            "stage cost, unitless otherwise).",
        )

    params: Params

    def tags(self) -> OptimizerTags:
        return OptimizerTags(uses_x0=True, stochastic=False)

    def maximize(
        self,
        objective: Objective,
        bounds: FloatArray,
        x0: Sequence[FloatArray],
        budget: int,
        seed: int,
    ) -> OptimizationResult:
        f = BudgetedObjective(objective, bounds, budget)
        p = self.params
        status = OptimizationStatus.CONVERGED

        def neg(x: FloatArray) -> float:
            v = f(x)
            return -v if np.isfinite(v) else _INFEASIBLE

        for start in list(x0)[: p.n_starts]:
            if f.remaining <= 0:
                status = OptimizationStatus.BUDGET_EXHAUSTED
                break
            x_start = f.clip(start)
            simplex = [x_start]
            for axis in range(x_start.size):
                v = x_start.copy()
                step = p.initial_step
                if v[axis] + step > f.upper[axis]:
                    step = -step
                v[axis] = v[axis] + step
                simplex.append(f.clip(v))
            try:
                res = minimize(
                    neg,
                    x_start,
                    method="Nelder-Mead",
                    bounds=np.column_stack([f.lower, f.upper]),
                    options={
                        "initial_simplex": np.array(simplex),
                        "xatol": p.xatol,
                        "fatol": p.fatol,
                        "maxfev": max(f.remaining, 1),
                        "adaptive": False,
                    },
                )
                if not res.success:
                    status = OptimizationStatus.BUDGET_EXHAUSTED
            except BudgetExhaustedError:
                status = OptimizationStatus.BUDGET_EXHAUSTED
                break
        return f.result(status)
