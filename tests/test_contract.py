"""Every registered plugin of every group through the shipped contract kit.

This walks the entry points installed in the environment (the shipped plugins and any
third-party ones), so a registry nobody walks cannot drift.
"""

from __future__ import annotations

from baseloc_core.interfaces import Plugin
from baseloc_core.registry import GROUPS, available, plugin_class
from baseloc_core.testing import ContractError, check_plugin, parametrize_with_checks


def _instances() -> list[Plugin]:
    out = []
    for group in GROUPS:
        for name in available(group):
            cls = plugin_class(group, name)
            out.append(cls(cls.example_params()))
    return out


@parametrize_with_checks(_instances())
def test_contract(plugin: Plugin, check) -> None:  # type: ignore[no-untyped-def]
    check(plugin)


def test_check_plugin_without_pytest() -> None:
    grid = plugin_class("baseloc.stage_optimizers", "grid")({"points_per_axis": 5})
    passed = check_plugin(grid)
    assert "optimizer_maximizes" in passed and "params_model" in passed


def test_check_plugin_reports_failures() -> None:
    # a grid too coarse to find the bowl's maximum: the kit must say which check failed
    grid = plugin_class("baseloc.stage_optimizers", "grid")(
        {"points_per_axis": 2, "refinements": 0}
    )
    try:
        check_plugin(grid)
    except ContractError as err:
        assert "grid fails 1 contract check(s)" in str(err)
        assert "optimizer_maximizes: AssertionError: maximum of a bowl missed" in str(err)
    else:
        raise AssertionError("a failing plugin passed")
