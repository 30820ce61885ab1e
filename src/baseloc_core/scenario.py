"""Wiring a scenario into a run: plugins, task cells, evaluator, planner.

``Run.build(scenario)`` loads and sets up every plugin the scenario names; ``Run.plan()``
plans. Independent DP states go to the scenario's executor; worker processes rebuild the
run from the scenario (``run_stage_jobs_remote``) and keep it for later jobs.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path
from typing import Any

from baseloc_core.capability import CapabilityEvaluator, ContinuityRule
from baseloc_core.config import (
    PLUGIN_SECTIONS,
    Scenario,
    load_task_path,
    parse_scenario,
    read_yaml,
    section,
)
from baseloc_core.errors import BaselocError, ConfigError
from baseloc_core.interfaces import (
    CollisionBackend,
    ExecutorFactory,
    KinematicModel,
    SpaceEncoder,
    StageOptimizer,
)
from baseloc_core.motion import MotionChecker, MotionSettings
from baseloc_core.planning.assemble import drop_redundant_stages, probe_gaps
from baseloc_core.planning.dp import DPSettings, plan_dp
from baseloc_core.planning.greedy import plan_greedy
from baseloc_core.planning.stage import SearchSettings, StageJob, StageOutcome, StageSolver
from baseloc_core.registry import load_plugin
from baseloc_core.types import Plan, TaskCells, TaskPath

DEFAULT_SCENARIO = "paper_1996"

Progress = Callable[[str], None]


def builtin_scenario_path(name: str = DEFAULT_SCENARIO) -> Path:
    """Path of a scenario file shipped inside the package."""
    return Path(str(files("baseloc_core") / "data" / f"{name}.yaml"))


def load_builtin(name: str = DEFAULT_SCENARIO) -> Scenario:
    """The built-in scenario ``name`` (default: the paper's simulation study)."""
    path = builtin_scenario_path(name)
    return parse_scenario(read_yaml(path.read_text()), f"<built-in {name}>", path.parent)


@contextmanager
def _in_section(scenario: Scenario, where: str) -> Iterator[None]:
    """Prefix a user-facing error raised inside with the scenario's file and section."""
    try:
        yield
    except BaselocError as err:
        msg = str(err)
        if msg.startswith(scenario.source):
            raise
        head = where.split(".")[0]
        placed = msg.startswith((f"{where}:", f"{where}.", f"{head}."))
        context = "" if placed else f"{where}: "
        err.args = (f"{scenario.source}: {context}{msg}",)  # same error, with its place
        raise


def _load_section(scenario: Scenario, dotted: str) -> Any:
    """The ready plugin that the scenario's plugin section ``dotted`` names; errors carry
    the file and ``<dotted>.params``."""
    sec = section(scenario, dotted)
    with _in_section(scenario, f"{dotted}.params"):
        return load_plugin(PLUGIN_SECTIONS[dotted], sec.plugin, sec.params)


@dataclass
class Run:
    """Everything a plan needs, built once from a scenario."""

    scenario: Scenario
    robot: KinematicModel
    collision: CollisionBackend
    encoder: SpaceEncoder
    optimizer: StageOptimizer
    executor: ExecutorFactory
    path: TaskPath
    cells: TaskCells
    evaluator: CapabilityEvaluator
    solver: StageSolver

    @classmethod
    def build(cls, scenario: Scenario) -> Run:
        """Load the plugins, encode the task and prepare collision checking.

        A problem found on the way (an unknown robot name, a missing mesh or task file, an
        obstacle a backend cannot check, ...) is a :class:`ConfigError` or
        :class:`PluginError` whose message starts with the scenario's file and the section
        it comes from.
        """
        plugins = {dotted: _load_section(scenario, dotted) for dotted in PLUGIN_SECTIONS}
        robot: KinematicModel = plugins["robot"]
        collision: CollisionBackend = plugins["collision"]
        encoder: SpaceEncoder = plugins["encoder"]
        optimizer: StageOptimizer = plugins["optimizer"]
        executor: ExecutorFactory = plugins["planner.executor"]
        with _in_section(scenario, "environment"):
            collision.prepare(robot, scenario.robot.footprint, scenario.environment)
        with _in_section(scenario, "task"):
            path = load_task_path(scenario.task)
            if path.rotations is None and robot.task_mode == "pose":
                raise ConfigError(
                    f"robot '{robot.name}' is in pose mode but the task gives no tool "
                    f"orientation; set task.tool_rpy or add roll, pitch, yaw columns to "
                    f"task.file."
                )
        with _in_section(scenario, "encoder.params"):
            cells = encoder.encode(path)
        cap = scenario.capability
        evaluator = CapabilityEvaluator(
            robot,
            collision,
            cells,
            ContinuityRule(cap.continuity_gain_rad_per_m, cap.use_singularity_sign),
            scenario.environment.floor_region,
            footprint=scenario.robot.footprint,  # the whole body must stand in the region
        )
        pl = scenario.planner
        penalty = pl.penalty_lambda or float(cells.volumes.sum())
        settings = SearchSettings(
            budget=pl.evaluations_per_state,
            screening_points=pl.screening_points,
            optimize_yaw=pl.optimize_yaw,
            yaw=pl.yaw_rad,
            penalty=penalty,
            reach_weight=0.5 * float(cells.volumes.min()) / max(cells.path_length, 1e-9),
            seed=scenario.seed,
        )
        floor = scenario.environment.floor_region
        solver = StageSolver(
            evaluator, optimizer, path, settings, floor.bounds() if floor is not None else None
        )
        if scenario.capability.motion_check:
            solver.motion = MotionChecker(
                robot,
                collision,
                path,
                cells,
                MotionSettings(max_step_rad=scenario.capability.motion_step_rad),
            )
        return cls(
            scenario,
            robot,
            collision,
            encoder,
            optimizer,
            executor,
            path,
            cells,
            evaluator,
            solver,
        )

    def dp_settings(self) -> DPSettings:
        """The state grid, with the paper's values scaled to the arm's horizontal reach."""
        pl = self.scenario.planner
        reach = self.solver.reach_h
        first = pl.first_states_m or [reach * f / 9.0 for f in (9, 8, 7, 6)]
        alpha_min = pl.alpha_min_m or reach * 7.0 / 9.0
        alpha_max = pl.alpha_max_m or reach
        if alpha_min > alpha_max:
            raise ConfigError(
                f"planner: alpha_min_m ({alpha_min:g} m) exceeds alpha_max_m ({alpha_max:g} m)."
            )
        n_starts = getattr(self.optimizer.params, "n_starts", 1)
        return DPSettings(
            first_states=tuple(first),
            alpha_min=alpha_min,
            alpha_max=alpha_max,
            n_states=pl.n_states,
            max_stages=pl.max_stages,
            n_starts=int(n_starts),
        )

    def verify(self, plan: Plan) -> dict[str, Any]:
        """Check a plan of this run independently of the planner, with the scenario's own
        models and settings (``baseloc_core.verify.verify_plan``)."""
        from baseloc_core.verify import verify_plan

        cap = self.scenario.capability
        return verify_plan(
            plan,
            self.robot,
            self.collision,
            self.cells,
            cap.continuity_gain_rad_per_m,
            path=self.path,
            motion_jump_rad=MotionSettings(max_step_rad=cap.motion_step_rad).jump_rad,
        )

    def plan(self, progress: Progress | None = None) -> Plan:
        """Plan the scenario with its planner; independent jobs go to its executor."""
        settings = self.dp_settings()
        with self.executor.create() as pool:
            serial = self.executor.name == "serial"
            blob = self.scenario.model_dump_json()

            def run_jobs(jobs: list[StageJob]) -> list[StageOutcome]:
                if serial or len(jobs) == 1:
                    return [self.solver.solve(j) for j in jobs]
                futures = [pool.submit(run_stage_job_remote, blob, j) for j in jobs]
                return [f.result() for f in futures]

            if self.scenario.planner.kind == "greedy":
                plan = plan_greedy(
                    self.solver,
                    settings.alpha_max,
                    settings.max_stages,
                    settings.n_starts,
                    run_jobs,
                    progress,
                )
            else:
                plan = plan_dp(self.solver, settings, run_jobs, progress)
        plan.statistics["cells"] = len(self.cells)
        plan.statistics["evaluator_calls"] = self.evaluator.n_evaluations
        cap = self.scenario.capability
        if cap.motion_check and plan.stages:
            if progress is not None:
                progress("motion check: re-tracking every stage between its cell points")
            t0 = time.perf_counter()
            checker = MotionChecker(
                self.robot,
                self.collision,
                self.path,
                self.cells,
                MotionSettings(max_step_rad=cap.motion_step_rad),
            )
            plan = checker.check_plan(plan)
            plan.statistics.setdefault("wall_time_s", {})["motion_check"] = time.perf_counter() - t0
        plan = drop_redundant_stages(plan)
        if plan.gaps:
            if progress is not None:
                progress(f"probing {len(plan.gaps)} gap(s): physical, or missed by the search?")
            plan = probe_gaps(self.solver, plan)
        return plan


_WORKER_RUNS: dict[str, Run] = {}


def run_stage_job_remote(scenario_json: str, job: StageJob) -> StageOutcome:
    """Solve a stage problem in a worker process (the run is built once per worker)."""
    key = hashlib.sha256(scenario_json.encode()).hexdigest()
    run = _WORKER_RUNS.get(key)
    if run is None:
        run = Run.build(Scenario.model_validate_json(scenario_json))
        _WORKER_RUNS.clear()
        _WORKER_RUNS[key] = run
    return run.solver.solve(job)


def describe(run: Run) -> dict[str, Any]:
    """A few facts about a run, for reports."""
    return {
        "robot": run.robot.name,
        "dof": run.robot.dof,
        "reach_m": run.robot.reach_m,
        "horizontal_reach_m": run.solver.reach_h,
        "cells": len(run.cells),
        "path_length_m": run.cells.path_length,
    }
