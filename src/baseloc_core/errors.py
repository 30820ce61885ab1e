"""Errors a user can meet, and the CLI exit codes they map to.

Every error here is a sentence (or a short paragraph) that names what is wrong and what
to do; the CLI prints it without a traceback.
"""

from __future__ import annotations

EXIT_OK = 0
"""Success (for ``baseloc run``: the plan covers the whole path)."""
EXIT_INTERNAL = 1
"""An unexpected internal error (a bug): reported with a traceback."""
EXIT_BAD_INPUT = 2
"""Bad input: a missing or invalid file, field, plugin or argument."""
EXIT_INCOMPLETE = 3
"""``baseloc run`` wrote a plan, but it does not cover the whole path (see its gaps)."""


class BaselocError(Exception):
    """Base of every error baseloc reports to users."""

    exit_code = EXIT_BAD_INPUT


class InternalError(BaselocError):
    """baseloc found a bug in itself (e.g. a plan failing its own verification); the
    message says what and asks for a report. Exit code 1, like any internal error."""

    exit_code = EXIT_INTERNAL


class ConfigError(BaselocError):
    """A scenario file, or a value in it, is invalid."""


class PluginError(BaselocError):
    """A plugin cannot be found, loaded or used."""


class PluginNotFoundError(PluginError):
    """No plugin of that name is installed in the group."""

    def __init__(self, group: str, name: str, available: list[str], suggestion: str | None):
        self.group, self.name, self.available, self.suggestion = group, name, available, suggestion
        hint = f" Did you mean '{suggestion}'?" if suggestion else ""
        names = ", ".join(available) if available else "none"
        super().__init__(
            f"No plugin named '{name}' in group '{group}'.{hint} Installed: {names}. "
            f"Check the spelling, or install the package that provides it."
        )


class PluginLoadError(PluginError):
    """A plugin's entry point failed to import or its constructor or setup failed."""

    def __init__(self, group: str, name: str, target: str, cause: BaseException):
        self.group, self.name, self.target = group, name, target
        super().__init__(
            f"Plugin '{name}' of group '{group}' ({target}) failed to load: "
            f"{type(cause).__name__}: {cause}"
        )


class PluginValidationError(PluginError):
    """A plugin class does not honour its interface."""

    def __init__(self, group: str, name: str, target: str, problem: str):
        self.group, self.name, self.target = group, name, target
        super().__init__(
            f"Plugin '{name}' of group '{group}' ({target}) does not implement its "
            f"interface: {problem}"
        )
