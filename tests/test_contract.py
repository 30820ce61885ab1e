"""Every registered plugin of every group through the shipped contract kit.

This walks the entry points installed in the environment (the shipped plugins and any
third-party ones), so a registry nobody walks cannot drift.
"""

from __future__ import annotations

import pytest

from baseloc_core.errors import ConfigError, PluginError
from baseloc_core.interfaces import Plugin
from baseloc_core.registry import GROUPS, available, example_instance, plugin_class
from baseloc_core.testing import ContractError, check_plugin, checks_for, parametrize_with_checks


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
