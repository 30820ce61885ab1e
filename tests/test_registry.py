"""The plugin registry: lazy lookup, and the three errors with their exact wording."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import baseloc_core
from baseloc_core.errors import (
    ConfigError,
    PluginError,
    PluginLoadError,
    PluginNotFoundError,
    PluginValidationError,
)
from baseloc_core.interfaces import INTERFACES
from baseloc_core.registry import (
    GROUPS,
    DuplicatePluginError,
    available,
    describe_all,
    load_plugin,
    plugin_class,
)

SHIPPED = {
    "baseloc.kinematic_models": {"analytic_3r", "pinocchio"},
    "baseloc.collision_backends": {"primitives", "coal"},
    "baseloc.space_encoders": {"octree", "path_samples"},
    "baseloc.stage_optimizers": {"nelder_mead", "grid", "differential_evolution"},
    "baseloc.executors": {"serial", "process", "dask"},
}


def test_groups_are_the_interfaces() -> None:
    assert set(GROUPS) == set(INTERFACES) == set(SHIPPED)


@pytest.mark.parametrize("group", sorted(SHIPPED))
def test_shipped_plugins_are_registered(group: str) -> None:
    assert SHIPPED[group] <= set(available(group))


def test_import_is_light() -> None:
    code = (
        "import sys, baseloc_core\n"
        "bad = [m for m in sys.modules if m.startswith(('baseloc_plugins', 'pinocchio', 'coal',"
        " 'matplotlib', 'scipy'))]\n"
        "print(bad)\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_load_plugin_returns_ready_instance() -> None:
    opt = baseloc_core.load_plugin("baseloc.stage_optimizers", "nelder_mead", {"n_starts": 3})
    assert opt.name == "nelder_mead" and opt.params.n_starts == 3


def test_unknown_name_lists_installed_and_suggests() -> None:
    with pytest.raises(PluginNotFoundError) as info:
        load_plugin("baseloc.stage_optimizers", "neldermead")
    msg = str(info.value)
    assert "No plugin named 'neldermead' in group 'baseloc.stage_optimizers'." in msg
    assert "Did you mean 'nelder_mead'?" in msg
    assert "Installed: differential_evolution, grid, nelder_mead" in msg


def test_unknown_group() -> None:
    with pytest.raises(PluginError, match=r"Unknown plugin group 'baseloc.optimizers'"):
        load_plugin("baseloc.optimizers", "grid")


def test_bad_params_are_config_errors() -> None:
    with pytest.raises(
        ConfigError,
        match=r"Invalid params for plugin 'nelder_mead' of group 'baseloc.stage_optimizers': "
        r"params.n_starts: Input should be greater than or equal to 1, given 0 "
        r"\[this field: Simplex searches, from the best start points \(count\)\].",
    ):
        load_plugin("baseloc.stage_optimizers", "nelder_mead", {"n_starts": 0})


@pytest.mark.usefixtures("with_testplugins")
class TestBrokenPlugins:
    """Plugins of the test-only distribution, each broken in its own way."""

    GROUP = "baseloc.stage_optimizers"

    def test_import_failure(self) -> None:
        with pytest.raises(PluginLoadError) as info:
            load_plugin(self.GROUP, "broken_import")
        assert str(info.value) == (
            "Plugin 'broken_import' of group 'baseloc.stage_optimizers' "
            "(baseloc_testplugins.broken:Broken) failed to load: ModuleNotFoundError: "
            "No module named 'a_dependency_that_is_not_installed'"
        )
        assert isinstance(info.value.__cause__, ModuleNotFoundError)

    def test_missing_target(self) -> None:
        with pytest.raises(PluginLoadError) as info:
            load_plugin(self.GROUP, "missing_target")
        assert "(baseloc_testplugins.shapes:DoesNotExist) failed to load: AttributeError" in str(
            info.value
        )
        assert isinstance(info.value.__cause__, AttributeError)

    def test_misnamed(self) -> None:
        with pytest.raises(PluginValidationError) as info:
            load_plugin(self.GROUP, "misnamed")
        assert str(info.value) == (
            "Plugin 'misnamed' of group 'baseloc.stage_optimizers' "
            "(baseloc_testplugins.shapes:Misnamed) does not implement its interface: "
            "Misnamed.name is 'nelder_meed' but it is registered as 'misnamed'; "
            "the two must be equal"
        )

    def test_not_a_subclass(self) -> None:
        with pytest.raises(
            PluginValidationError,
            match=r"NotAPlugin is not a subclass of baseloc_core.interfaces.StageOptimizer",
        ):
            load_plugin(self.GROUP, "not_a_plugin")

    def test_abstract_left(self) -> None:
        with pytest.raises(
            PluginValidationError, match=r"HalfDone leaves abstract methods unimplemented: maximize"
        ):
            load_plugin(self.GROUP, "half_done")

    def test_setup_failure(self) -> None:
        with pytest.raises(PluginLoadError) as info:
            load_plugin(self.GROUP, "exploding_setup")
        assert str(info.value).endswith(
            "failed to load: RuntimeError: the licence server is unreachable"
        )
        assert isinstance(info.value.__cause__, RuntimeError)

    def test_tags_raise(self) -> None:
        with pytest.raises(PluginValidationError) as info:
            load_plugin(self.GROUP, "raising_tags")
        assert str(info.value) == (
            "Plugin 'raising_tags' of group 'baseloc.stage_optimizers' "
            "(baseloc_testplugins.shapes:RaisingTags) does not implement its interface: "
            "tags() raised RuntimeError: the flags are read from a licence server that is down"
        )
        assert isinstance(info.value.__cause__, RuntimeError)

    DUPLICATE = (
        "Plugin 'grid' of group 'baseloc.stage_optimizers' is registered 2 times: "
        "baseloc_plugins.optimizers.grid:GridSearch from distribution 'baseloc'; "
        "baseloc_testplugins.shapes:AnotherGrid from distribution 'baseloc-testplugins'. "
        "A name must be unique within its group: uninstall all but one of these "
        "distributions (pip uninstall <distribution>)."
    )

    def test_duplicate_name(self) -> None:
        with pytest.raises(DuplicatePluginError) as info:
            load_plugin(self.GROUP, "grid")
        assert isinstance(info.value, PluginLoadError)
        assert str(info.value) == self.DUPLICATE
        assert info.value.registrations == [
            ("baseloc_plugins.optimizers.grid:GridSearch", "baseloc"),
            ("baseloc_testplugins.shapes:AnotherGrid", "baseloc-testplugins"),
        ]
        with pytest.raises(DuplicatePluginError):
            plugin_class(self.GROUP, "grid")
        assert available(self.GROUP).count("grid") == 1

    def test_describe_all_lists_broken_plugins(self) -> None:
        infos = {(i.group, i.name, i.distribution): i for i in describe_all()}
        for name in (
            "broken_import",
            "missing_target",
            "misnamed",
            "not_a_plugin",
            "half_done",
            "raising_tags",
        ):
            assert infos[(self.GROUP, name, "baseloc-testplugins")].error is not None
        assert infos[(self.GROUP, "exploding_setup", "baseloc-testplugins")].error is None
        assert infos[(self.GROUP, "nelder_mead", "baseloc")].error is None
        ours = infos[(self.GROUP, "grid", "baseloc")]
        theirs = infos[(self.GROUP, "grid", "baseloc-testplugins")]
        assert ours.target == "baseloc_plugins.optimizers.grid:GridSearch"
        assert theirs.target == "baseloc_testplugins.shapes:AnotherGrid"
        assert ours.error == theirs.error == self.DUPLICATE


def test_cli_plugins_lists_broken(testplugins_dir: Path) -> None:
    env = {"PYTHONPATH": str(testplugins_dir), "PATH": ""}
    out = subprocess.run(
        [sys.executable, "-m", "baseloc_core.cli", "plugins"],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    ).stdout
    for group in GROUPS:
        assert group in out
    assert "broken_import            BROKEN" in out
    assert "No module named 'a_dependency_that_is_not_installed'" in out
    assert "raising_tags             BROKEN" in out
    assert "tags() raised RuntimeError: the flags are read from a licence server" in out
    assert "grid                     BROKEN  baseloc_plugins.optimizers.grid:GridSearch" in out
    assert "grid                     BROKEN  baseloc_testplugins.shapes:AnotherGrid" in out
    assert out.count("Plugin 'grid' of group 'baseloc.stage_optimizers' is registered 2") == 2
    assert "nelder_mead              ok" in out
    assert "failed to load; they cannot be used until fixed." in out


DASK_MISSING = (
    "Plugin 'dask' of group 'baseloc.executors' "
    "(baseloc_plugins.executors.dask:DaskExecutorFactory) failed to load: "
    "ModuleNotFoundError: the dask executor needs the dask extra: pip install 'baseloc[dask]'"
)


def test_dask_without_distributed_is_broken(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if it were not installed
    with pytest.raises(PluginLoadError) as info:
        load_plugin("baseloc.executors", "dask")
    assert str(info.value) == DASK_MISSING
    assert isinstance(info.value.__cause__, ModuleNotFoundError)
    infos = {(i.group, i.name): i for i in describe_all()}
    assert infos[("baseloc.executors", "dask")].error == DASK_MISSING
    assert infos[("baseloc.executors", "process")].error is None


def test_cli_plugins_without_distributed() -> None:
    code = (
        "import sys\n"
        "sys.modules['distributed'] = None\n"
        "from baseloc_core.cli import main\n"
        "raise SystemExit(main(['plugins']))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert "dask                     BROKEN" in out
    assert DASK_MISSING in out
    assert "process                  ok" in out


def test_analytic_path_imports_no_pinocchio() -> None:
    """Planning the paper scenario (analytic_3r + primitives) never loads Pinocchio or Coal."""
    code = (
        "import sys\n"
        "from baseloc_core.scenario import Run, load_builtin\n"
        "plan = Run.build(load_builtin()).plan()\n"
        "assert plan.complete\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('pinocchio', 'coal'))\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
