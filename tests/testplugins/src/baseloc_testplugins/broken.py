"""A plugin module whose import fails, like one with a missing dependency."""

import a_dependency_that_is_not_installed  # noqa: F401
