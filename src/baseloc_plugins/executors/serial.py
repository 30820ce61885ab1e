"""Runs every job at once in the calling thread: the deterministic default."""

from __future__ import annotations

import concurrent.futures
from collections.abc import Callable
from typing import ClassVar, ParamSpec, TypeVar

from baseloc_core.interfaces import ExecutorFactory, ExecutorTags

P = ParamSpec("P")
T = TypeVar("T")


class SerialExecutor(concurrent.futures.Executor):
    """An ``Executor`` that runs each submitted call immediately, in the caller's thread."""

    def __init__(self) -> None:
        self._shutdown = False

    def submit(
        self, fn: Callable[P, T], /, *args: P.args, **kwargs: P.kwargs
    ) -> concurrent.futures.Future[T]:
        if self._shutdown:
            raise RuntimeError("cannot submit to a SerialExecutor after shutdown")
        future: concurrent.futures.Future[T] = concurrent.futures.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as err:  # the future carries it, like a pool would
            future.set_exception(err)
        return future

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._shutdown = True


class SerialExecutorFactory(ExecutorFactory):
    """No parallelism: jobs run one after the other in this process."""

    name: ClassVar[str] = "serial"

    def tags(self) -> ExecutorTags:
        return ExecutorTags()

    def create(self) -> concurrent.futures.Executor:
        return SerialExecutor()
