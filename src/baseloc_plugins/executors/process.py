"""A pool of worker processes on this machine."""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

from baseloc_core.interfaces import ExecutorFactory, ExecutorTags


class ProcessExecutorFactory(ExecutorFactory):
    """``concurrent.futures.ProcessPoolExecutor`` with a chosen start method.

    ``spawn`` (the default) starts clean interpreters, which is safe with the OpenMP
    thread pools of Pinocchio and Coal; ``fork`` starts faster.
    """

    name: ClassVar[str] = "process"

    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid", frozen=True)

        max_workers: int | None = Field(
            None, ge=1, description="Worker processes (count); default: the CPU count."
        )
        start_method: Literal["spawn", "forkserver", "fork"] = Field(
            "spawn", description="How worker processes are started."
        )

    params: Params

    @classmethod
    def example_params(cls) -> dict[str, object]:
        """Two workers: the contract checks run two jobs at once, whatever the CPU count."""
        return {"max_workers": 2}

    def tags(self) -> ExecutorTags:
        return ExecutorTags(parallel=True, separate_processes=True)

    def create(self) -> concurrent.futures.Executor:
        workers = self.params.max_workers or os.cpu_count() or 1
        context = multiprocessing.get_context(self.params.start_method)
        return concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=context)
