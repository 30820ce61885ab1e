"""A Dask cluster: an existing scheduler, or a LocalCluster started for the run."""

from __future__ import annotations

import concurrent.futures
import importlib.util
from collections.abc import Callable
from typing import Any, ClassVar, ParamSpec, TypeVar

from pydantic import BaseModel, ConfigDict, Field

from baseloc_core.interfaces import ExecutorFactory, ExecutorTags

P = ParamSpec("P")
T = TypeVar("T")


class _ClusterExecutor(concurrent.futures.Executor):
    """Delegates to a ``distributed.Client`` executor; shutting it down closes the client
    (and the cluster when this executor started it)."""

    def __init__(self, client: Any, cluster: Any | None) -> None:
        self._client = client
        self._cluster = cluster
        self._inner = client.get_executor(pure=False)

    def submit(
        self, fn: Callable[P, T], /, *args: P.args, **kwargs: P.kwargs
    ) -> concurrent.futures.Future[T]:
        return self._inner.submit(fn, *args, **kwargs)  # type: ignore[no-any-return]

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._inner.shutdown(wait=wait)
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


class DaskExecutorFactory(ExecutorFactory):
    """Runs jobs on a Dask cluster (``pip install 'baseloc[dask]'``).

    With ``address`` the jobs go to that scheduler (a cluster of many machines); without
    it a ``distributed.LocalCluster`` of worker processes is started for the run and
    closed afterwards. Without ``distributed`` installed the constructor raises, so that
    the registry reports the plugin as broken before a run starts.
    """

    name: ClassVar[str] = "dask"

    class Params(BaseModel):
        model_config = ConfigDict(extra="forbid", frozen=True)

        address: str | None = Field(
            None, description="Scheduler address, e.g. 'tcp://10.0.0.5:8786'; none: local."
        )
        n_workers: int = Field(2, ge=1, description="Local cluster: worker processes (count).")
        threads_per_worker: int = Field(
            1, ge=1, description="Local cluster: threads per worker (count)."
        )

    params: Params

    def __init__(self, params: BaseModel | dict[str, Any] | None = None) -> None:
        # find_spec looks for the package without importing it (importing takes a second)
        if importlib.util.find_spec("distributed") is None:
            raise ModuleNotFoundError(
                "the dask executor needs the dask extra: pip install 'baseloc[dask]'",
                name="distributed",
            )
        super().__init__(params)

    def tags(self) -> ExecutorTags:
        """Worker processes; on other machines only through a scheduler ``address``."""
        return ExecutorTags(
            parallel=True, separate_processes=True, multi_machine=self.params.address is not None
        )

    def create(self) -> concurrent.futures.Executor:
        from distributed import Client, LocalCluster

        p = self.params
        if p.address is not None:
            return _ClusterExecutor(Client(p.address), None)  # type: ignore[no-untyped-call]
        cluster = LocalCluster(  # type: ignore[no-untyped-call]
            n_workers=p.n_workers,
            threads_per_worker=p.threads_per_worker,
            processes=True,
            dashboard_address=None,
        )
        return _ClusterExecutor(Client(cluster), cluster)  # type: ignore[no-untyped-call]
