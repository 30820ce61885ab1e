"""Nelder-Mead downhill simplex, bounded and multi-started (the paper's direct search)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from baseloc_core.interfaces import Objective, OptimizerTags, StageOptimizer
from baseloc_core.types import FloatArray, OptimizationResult, OptimizationStatus
from baseloc_plugins.optimizers._budget import BudgetedObjective, BudgetExhaustedError

# Standard coefficients (Nelder & Mead 1965; Lagarias, Reeds, Wright & Wright 1998, SIAM J.
# Optim. 9(1)): reflection, expansion, contraction, shrink.
_RHO, _CHI, _GAMMA, _SIGMA = 1.0, 2.0, 0.5, 0.5


class NelderMead(StageOptimizer):
    """Nelder & Mead (1965) simplex search, as the paper uses for eq. (2).

    Maximises by minimising the negated objective. Points are clipped to the bounds
    before every evaluation (so the simplex may flatten against a bound). Runs one search
    from each starting point in turn (best first) until the evaluation budget is spent or
    ``n_starts`` searches have converged. The initial simplex around a start ``x0`` is
    ``x0`` plus ``initial_step`` along each axis, flipped inwards at an upper bound. A
    search converges when the simplex is smaller than ``xatol`` on every axis and its
    values spread less than ``fatol`` (the test of Lagarias et al. 1998). Infeasible
    points (``-inf``) rank below every feasible one.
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
        status = OptimizationStatus.CONVERGED
        try:
            for start in list(x0)[: self.params.n_starts]:
                if not self._search(f, f.clip(start)):
                    status = OptimizationStatus.BUDGET_EXHAUSTED
        except BudgetExhaustedError:
            status = OptimizationStatus.BUDGET_EXHAUSTED
        return f.result(status)

    def _search(self, f: BudgetedObjective, start: FloatArray) -> bool:
        """One simplex search; True when it converged (raises when the budget ends)."""
        p = self.params

        def cost(x: FloatArray) -> float:
            v = f(x)
            return -v if np.isfinite(v) else np.inf

        n = start.size
        simplex = [start]
        for axis in range(n):
            v = start.copy()
            v[axis] += (
                p.initial_step if v[axis] + p.initial_step <= f.upper[axis] else (-p.initial_step)
            )
            simplex.append(f.clip(v))
        pts = np.array(simplex)
        vals = np.array([cost(x) for x in pts])
        while True:
            order = np.argsort(vals, kind="stable")
            pts, vals = pts[order], vals[order]
            size = np.max(np.abs(pts[1:] - pts[0]))
            spread = np.max(np.abs(vals[1:] - vals[0])) if np.isfinite(vals).all() else np.inf
            if size <= p.xatol and spread <= p.fatol:
                return True
            if size <= 1e-12 * max(1.0, float(np.max(np.abs(pts[0])))):
                return True  # collapsed onto a point (e.g. flattened against a bound)
            centroid = pts[:-1].mean(axis=0)
            worst = pts[-1]
            xr = f.clip(centroid + _RHO * (centroid - worst))
            fr = cost(xr)
            if fr < vals[0]:
                xe = f.clip(centroid + _RHO * _CHI * (centroid - worst))
                fe = cost(xe)
                pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
                continue
            if fr < vals[-2]:
                pts[-1], vals[-1] = xr, fr
                continue
            if fr < vals[-1]:  # outside contraction
                xc = f.clip(centroid + _GAMMA * (xr - centroid))
                fc = cost(xc)
                if fc <= fr:
                    pts[-1], vals[-1] = xc, fc
                    continue
            else:  # inside contraction
                xc = f.clip(centroid - _GAMMA * (centroid - worst))
                fc = cost(xc)
                if fc < vals[-1]:
                    pts[-1], vals[-1] = xc, fc
                    continue
            for i in range(1, n + 1):  # shrink towards the best vertex
                pts[i] = f.clip(pts[0] + _SIGMA * (pts[i] - pts[0]))
                vals[i] = cost(pts[i])
