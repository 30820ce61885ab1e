"""Differential evolution (Storn & Price 1997): a global, population-based alternative."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from baseloc_core.interfaces import Objective, OptimizerTags, StageOptimizer
from baseloc_core.types import FloatArray, OptimizationResult, OptimizationStatus
from baseloc_plugins.optimizers._budget import BudgetedObjective, BudgetExhaustedError

_INFEASIBLE = 1e30


def _latin_hypercube(rng: np.random.Generator, count: int, dim: int) -> FloatArray:
    """``(count, dim)`` points of [0, 1)^dim, one in each slice ``[k, k + 1) / count`` of
    every axis: per axis a random permutation of the slices, a uniform offset inside."""
    slices = np.stack([rng.permutation(count) for _ in range(dim)], axis=1)
    return np.asarray((slices + rng.random((count, dim))) / count)


class DifferentialEvolution(StageOptimizer):
    """scipy's differential evolution, seeded, without gradient polishing.

    The population (``popsize`` x d members) is initialised by Latin hypercube sampling
    (McKay, Beckman & Conover, Technometrics 21(2), 1979): on every axis the bounds are cut
    into as many equal slices as there are members, and each slice holds exactly one member,
    at a uniform random place inside it. The start points, when given, replace its first
    members. The budget caps evaluations exactly: the search stops at the evaluation that
    would exceed it.
    """

    name: ClassVar[str] = "differential_evolution"

    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid", frozen=True)

        popsize: int = Field(8, ge=4, description="Population size per dimension (count).")
        mutation: float = Field(0.7, gt=0, lt=2, description="Differential weight F (unitless).")
        recombination: float = Field(
            0.8, ge=0, le=1, description="Crossover probability (unitless, 0 to 1)."
        )
        tol: float = Field(1e-3, ge=0, description="Relative convergence tolerance (unitless).")

    params: Params

    def tags(self) -> OptimizerTags:
        return OptimizerTags(uses_x0=True, stochastic=True)

    def maximize(
        self,
        objective: Objective,
        bounds: FloatArray,
        x0: Sequence[FloatArray],
        budget: int,
        seed: int,
    ) -> OptimizationResult:
        from scipy.optimize import differential_evolution  # heavy: imported on first use

        f = BudgetedObjective(objective, bounds, budget)
        p = self.params
        dim = f.lower.size
        rng = np.random.default_rng(seed)
        pop_n = p.popsize * dim
        init = f.lower + _latin_hypercube(rng, pop_n, dim) * (f.upper - f.lower)
        for i, start in enumerate(list(x0)[:pop_n]):
            init[i] = f.clip(start)
        status = OptimizationStatus.CONVERGED

        def neg(x: FloatArray) -> float:
            v = f(x)
            return -v if np.isfinite(v) else _INFEASIBLE

        try:
            res = differential_evolution(
                neg,
                bounds=list(zip(f.lower, f.upper, strict=True)),
                init=init,
                mutation=p.mutation,
                recombination=p.recombination,
                tol=p.tol,
                maxiter=max(1, budget // pop_n),
                polish=False,
                rng=np.random.default_rng(seed),
                updating="immediate",
            )
            if not res.success:
                status = OptimizationStatus.BUDGET_EXHAUSTED
        except BudgetExhaustedError:
            status = OptimizationStatus.BUDGET_EXHAUSTED
        return f.result(status)
