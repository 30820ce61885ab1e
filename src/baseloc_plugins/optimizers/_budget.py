"""Bookkeeping shared by the stage optimizers: a budgeted, bounded, memoised objective."""

from __future__ import annotations

import numpy as np

from baseloc_core.interfaces import Objective
from baseloc_core.types import FloatArray, OptimizationResult, OptimizationStatus


class BudgetExhaustedError(Exception):
    """Raised inside an optimizer's loop when the evaluation budget is spent."""


class BudgetedObjective:
    """Wraps an objective: clips points to the bounds, counts evaluations, keeps the best.

    Parameters
    ----------
    objective:
        The function to maximise.
    bounds:
        ``(d, 2)`` lower and upper bounds.
    budget:
        Maximum number of evaluations; the next one raises ``BudgetExhaustedError``.
    """

    def __init__(self, objective: Objective, bounds: FloatArray, budget: int) -> None:
        self.objective = objective
        self.lower = np.asarray(bounds, dtype=float)[:, 0]
        self.upper = np.asarray(bounds, dtype=float)[:, 1]
        self.budget = int(budget)
        self.n_evals = 0
        self.best_x: FloatArray | None = None
        self.best_value = -np.inf
        self.history: list[float] = []

    @property
    def remaining(self) -> int:
        return self.budget - self.n_evals

    def clip(self, x: FloatArray) -> FloatArray:
        return np.asarray(np.clip(np.asarray(x, dtype=float), self.lower, self.upper))

    def __call__(self, x: FloatArray) -> float:
        if self.n_evals >= self.budget:
            raise BudgetExhaustedError
        x = self.clip(x)
        value = float(self.objective(x))
        self.n_evals += 1
        if value > self.best_value or self.best_x is None:
            self.best_value, self.best_x = value, x.copy()
        self.history.append(self.best_value)
        return value

    def result(self, status: OptimizationStatus) -> OptimizationResult:
        """The best point so far as an ``OptimizationResult``."""
        assert self.best_x is not None, "no evaluation was made"
        if not np.isfinite(self.best_value):
            status = OptimizationStatus.NO_FEASIBLE_POINT
        return OptimizationResult(
            x=self.best_x,
            value=self.best_value,
            n_evals=self.n_evals,
            status=status,
            history=np.asarray(self.history),
        )
