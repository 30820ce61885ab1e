"""baseloc: plan the stops of a mobile manipulator along a continuous task path.

``import baseloc_core`` is light: it imports no plugin and no Pinocchio. Plugins are found
through entry points when first asked for (``load_plugin``).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from typing import Any

from baseloc_core.errors import (
    BaselocError,
    ConfigError,
    PluginError,
    PluginLoadError,
    PluginNotFoundError,
    PluginValidationError,
)

try:
    __version__ = version("baseloc")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"


def load_plugin(group: str, name: str, params: Any = None) -> Any:
    """A ready plugin instance; see ``baseloc_core.registry.load_plugin``."""
    from baseloc_core.registry import load_plugin as _load

    return _load(group, name, params)


__all__ = [
    "BaselocError",
    "ConfigError",
    "PluginError",
    "PluginLoadError",
    "PluginNotFoundError",
    "PluginValidationError",
    "__version__",
    "load_plugin",
]
