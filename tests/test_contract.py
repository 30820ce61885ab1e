"""Every registered plugin of every group through the shipped contract kit.

This walks the entry points installed in the environment (the shipped plugins and any
third-party ones), so a registry nobody walks cannot drift. The kit itself is tested
below: its report, and checks chosen by capability flags failing misdeclared plugins.
"""

from __future__ import annotations

import concurrent.futures
from typing import ClassVar

import pytest
from pydantic import BaseModel, ConfigDict, Field

from baseloc_core.errors import ConfigError, PluginError
from baseloc_core.interfaces import ExecutorFactory, ExecutorTags, OptimizerTags, Plugin
from baseloc_core.registry import GROUPS, available, example_instance, plugin_class
from baseloc_core.testing import (
    ContractError,
    check_plugin,
    checks,
    checks_for,
    parametrize_with_checks,
)
from baseloc_plugins.optimizers.differential_evolution import DifferentialEvolution
from baseloc_plugins.optimizers.grid import GridSearch


def _walk() -> tuple[list[Plugin], dict[str, str]]:
    """Every registered plugin built from its example params, and the ones that fail to."""
    plugins, broken = [], {}
    for group in GROUPS:
        for name in available(group):
            try:
                plugins.append(example_instance(group, name))
            except (PluginError, ConfigError) as err:
                broken[f"{group} {name}"] = str(err)
    return plugins, broken


PLUGINS, BROKEN = _walk()


def test_every_registered_plugin_loads() -> None:
    assert not BROKEN, "\n".join(BROKEN.values())


@parametrize_with_checks(PLUGINS)
def test_contract(plugin: Plugin, check) -> None:  # type: ignore[no-untyped-def]
    check(plugin)


def test_check_plugin_without_pytest() -> None:
    grid = plugin_class("baseloc.stage_optimizers", "grid")({"points_per_axis": 5})
    report = check_plugin(grid)
    assert "optimizer_maximizes" in report and "params_model" in report  # as the old list
    assert list(report) == list(report.passed)
    assert "tags" in report.passed and "optimizer_seed_independent" in report.passed
    assert not report.skipped and not report.failed
    assert str(report).startswith(f"grid: {len(report.passed)} passed, 0 skipped, 0 failed")


def test_check_plugin_reports_failures() -> None:
    # a grid too coarse to find the bowl's maximum: the kit must say which check failed
    grid = plugin_class("baseloc.stage_optimizers", "grid")(
        {"points_per_axis": 2, "refinements": 0}
    )
    with pytest.raises(ContractError) as info:
        check_plugin(grid)
    assert "grid fails 1 contract check(s)" in str(info.value)
    assert "optimizer_maximizes: AssertionError: maximum of a bowl missed" in str(info.value)
    assert list(info.value.report.failed) == ["optimizer_maximizes"]
    assert "optimizer_deterministic" in info.value.report.passed


class CoarseGrid(GridSearch):
    """A grid that knows it misses the bowl's maximum."""

    name: ClassVar[str] = "coarse_grid"
    contract_xfail: ClassVar[dict[str, str]] = {
        "optimizer_maximizes": "two points per axis cannot find an interior maximum"
    }


def test_check_plugin_reports_skipped_checks() -> None:
    report = check_plugin(CoarseGrid({"points_per_axis": 2, "refinements": 0}))
    assert report.skipped == {
        "optimizer_maximizes": "two points per axis cannot find an interior maximum"
    }
    assert "optimizer_maximizes" not in report and not report.failed
    assert "  skipped optimizer_maximizes: two points per axis cannot find" in str(report)


@pytest.mark.usefixtures("with_testplugins")
def test_kit_reports_tags_that_raise() -> None:
    from baseloc_testplugins.shapes import RaisingTags

    plugin = RaisingTags()
    names = [name for name, _ in checks_for(plugin)]
    assert "tags" in names and "optimizer_maximizes" in names
    assert "optimizer_seed_independent" not in names  # chosen by flags nobody can read
    with pytest.raises(ContractError) as info:
        check_plugin(plugin)
    assert str(info.value) == (
        "raising_tags fails 1 contract check(s):\n"
        "  tags: AssertionError: tags() raised RuntimeError: the flags are read from a "
        "licence server that is down; the checks chosen by its flags were not run"
    )


def _failed(plugin: Plugin) -> list[str]:
    try:
        check_plugin(plugin)
    except ContractError as err:
        return list(err.report.failed)
    return []


class UndeclaredRandom(DifferentialEvolution):
    """Uses its seed but declares it does not."""

    name: ClassVar[str] = "undeclared_random"

    def tags(self) -> OptimizerTags:
        return OptimizerTags(uses_x0=True, stochastic=False)


class ClaimsX0(GridSearch):
    """Ignores its starting points but declares it uses them."""

    name: ClassVar[str] = "claims_x0"

    def tags(self) -> OptimizerTags:
        return OptimizerTags(uses_x0=True, stochastic=False)


def test_optimizer_flags_are_checked() -> None:
    assert _failed(UndeclaredRandom()) == ["optimizer_seed_independent"]
    assert _failed(ClaimsX0()) == ["optimizer_keeps_x0"]


class ThreadPool(ExecutorFactory):
    """A thread pool whose declared ``parallel`` flag is a parameter."""

    name: ClassVar[str] = "thread_pool"

    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid", frozen=True)

        max_workers: int = Field(2, ge=1, description="Threads (count).")
        parallel: bool = Field(True, description="The parallel flag it declares.")

    params: Params

    def tags(self) -> ExecutorTags:
        return ExecutorTags(parallel=self.params.parallel)

    def create(self) -> concurrent.futures.Executor:
        return concurrent.futures.ThreadPoolExecutor(self.params.max_workers)


def test_executor_flags_are_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    report = check_plugin(ThreadPool())
    assert "executor_runs_concurrently" in report and "executor_shares_process" in report
    assert _failed(ThreadPool({"parallel": False})) == ["executor_runs_in_caller"]
    monkeypatch.setattr(checks, "_MEET_TIMEOUT_S", 0.2)
    assert _failed(ThreadPool({"max_workers": 1})) == ["executor_runs_concurrently"]
