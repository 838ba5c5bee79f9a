"""Engines that run the Monte Carlo chunks: in this process, or on a Dask cluster (a local
one of ``workers`` processes, or an existing one at ``scheduler``)."""

from __future__ import annotations

from .._dask import local_cluster
from ..errors import ParameterError
from .montecarlo import run_chunk


class _Local:
    label = "local (in-process)"

    def run(self, tasks, done_cb):
        for spec, key in tasks:
            done_cb(key, run_chunk(spec, self.data, *key))

    def start(self, data):
        self.data = data

    def close(self):
        pass


class _Dask:
    def __init__(self, *, workers, scheduler, processes, timeout):
        self.workers, self.scheduler = workers, scheduler
        self.processes, self.timeout = processes, timeout
        self.client = self.cluster = self.data = None
        self.label = (f"dask ({scheduler})" if scheduler else
                      f"dask LocalCluster ({workers} worker{'s' if workers > 1 else ''})")

    def start(self, data):
        from distributed import Client

        if self.scheduler:
            try:
                self.client = Client(self.scheduler, timeout=self.timeout)
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                raise ParameterError(f"scheduler: cannot reach the Dask scheduler at "
                                     f"{self.scheduler} ({type(exc).__name__}: "
                                     f"{str(exc).splitlines()[0] if str(exc) else ''})"
                                     ) from None
        else:
            self.cluster = local_cluster(self.workers, processes=self.processes)
            self.client = Client(self.cluster)
        self.data = self.client.scatter(data, broadcast=True)

    def run(self, tasks, done_cb):
        from distributed import as_completed

        futs = {self.client.submit(run_chunk, spec, self.data, *key, pure=False): key
                for spec, key in tasks}
        for fut in as_completed(futs):
            done_cb(futs[fut], fut.result())

    def close(self):
        try:
            if self.client is not None:
                self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


def _make_engine(workers, scheduler, processes, timeout):
    """The engine of a sweep: this process, unless ``workers`` (a local Dask cluster) or
    ``scheduler`` (an existing one) is given."""
    return (_Local() if workers is None and not scheduler else
            _Dask(workers=workers, scheduler=scheduler, processes=processes,
                  timeout=timeout))
