"""Plugin classes that break their interface in different ways."""

from typing import ClassVar

from baseloc_core.interfaces import OptimizerTags, StageOptimizer
from baseloc_plugins.optimizers.grid import GridSearch


class Misnamed(StageOptimizer):
    """Registered as 'misnamed' but declares another name."""

    name: ClassVar[str] = "nelder_meed"

    def maximize(self, objective, bounds, x0, budget, seed):  # type: ignore[no-untyped-def]
        raise NotImplementedError


class NotAPlugin:
    """Not a subclass of any baseloc interface."""

    name = "not_a_plugin"


class HalfDone(StageOptimizer):
    """Leaves the abstract method unimplemented."""

    name: ClassVar[str] = "half_done"


class ExplodingSetup(StageOptimizer):
    """Fails in setup()."""

    name: ClassVar[str] = "exploding_setup"

    def setup(self) -> None:
        raise RuntimeError("the licence server is unreachable")

    def maximize(self, objective, bounds, x0, budget, seed):  # type: ignore[no-untyped-def]
        raise NotImplementedError


class RaisingTags(GridSearch):
    """A working optimizer whose capability flags cannot be read."""

    name: ClassVar[str] = "raising_tags"

    def tags(self) -> OptimizerTags:
        raise RuntimeError("the flags are read from a licence server that is down")


class AnotherGrid(StageOptimizer):
    """A third-party optimizer that takes the name of a shipped one."""

    name: ClassVar[str] = "grid"

    def maximize(self, objective, bounds, x0, budget, seed):  # type: ignore[no-untyped-def]
        raise NotImplementedError
