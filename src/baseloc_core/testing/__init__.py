"""The contract-test kit: checks every baseloc plugin must pass, for third parties too.

With pytest::

    from baseloc_core.testing import parametrize_with_checks

    @parametrize_with_checks([MyModel({"arm": "x"}), MyBackend()])
    def test_contract(plugin, check):
        check(plugin)

Test ids read ``<plugin>-<check>`` so ``pytest -k "my_model and roundtrip"`` selects one.
Without pytest::

    from baseloc_core.testing import check_plugin
    report = check_plugin(MyModel())  # raises ContractError listing every failed check
    print(report)                     # passed, skipped (with reasons) and failed checks

Which checks apply is read from the plugin's group and its ``tags()``. A plugin lists
known failures in ``contract_xfail`` (``{check_name: reason}``); they are marked xfail
with that reason (pytest) or skipped and reported (``check_plugin``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from baseloc_core.interfaces import Plugin
from baseloc_core.testing.checks import CheckReport, ContractError, checks_for

Check = Callable[[Plugin], None]

__all__ = ["CheckReport", "ContractError", "check_plugin", "checks_for", "parametrize_with_checks"]


def _named(fn: Callable[..., None], name: str) -> Check:
    def run(plugin: Plugin) -> None:
        fn(plugin)

    run.__name__ = name
    run.__qualname__ = name
    return run


def check_plugin(plugin: Plugin) -> CheckReport:
    """Run every applicable check on ``plugin``; raise ``ContractError`` if any fails.

    Checks named in the plugin's ``contract_xfail`` are not run; the report lists them as
    skipped, with their reasons.

    Returns
    -------
    CheckReport
        The passed and skipped checks (iterating over it gives the passed names).

    Raises
    ------
    ContractError
        When a check fails: its message lists every failed check (and the skipped ones),
        its ``report`` holds the whole outcome.
    """
    xfail: dict[str, str] = getattr(plugin, "contract_xfail", {})
    passed: list[str] = []
    skipped: dict[str, str] = {}
    failed: dict[str, str] = {}
    for name, fn in checks_for(plugin):
        if name in xfail:
            skipped[name] = xfail[name]
            continue
        try:
            fn(plugin)
        except Exception as err:  # collect every failure, then report them together
            failed[name] = f"{type(err).__name__}: {err}"
        else:
            passed.append(name)
    report = CheckReport(plugin.name, tuple(passed), skipped, failed)
    if failed:
        raise ContractError(report)
    return report


def parametrize_with_checks(plugins: Iterable[Plugin]) -> Any:
    """A ``pytest.mark.parametrize("plugin, check", ...)`` over every applicable check.

    Ids are ``<plugin>-<check>``; checks named in a plugin's ``contract_xfail`` are
    marked ``xfail`` with the reason given there.
    """
    import pytest

    params = []
    for plugin in plugins:
        xfail: dict[str, str] = getattr(plugin, "contract_xfail", {})
        for name, fn in checks_for(plugin):
            marks = [pytest.mark.xfail(reason=xfail[name], strict=True)] if name in xfail else []
            params.append(
                pytest.param(plugin, _named(fn, name), id=f"{plugin.name}-{name}", marks=marks)
            )
    return pytest.mark.parametrize("plugin, check", params)
