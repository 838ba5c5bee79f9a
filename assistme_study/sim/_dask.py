"""Running batches of simulated trials on Dask (``simulate --workers N | --scheduler ADDR``).

Each batch is a chunk of participants with their own seeds (:func:`~.study.simulate_study`), so
where a batch runs does not change its trials: the results are the in-process ones, byte for
byte. Dask is imported here only (the ``[dask]`` extra).
"""

from __future__ import annotations

from .._dask import check_scheduler, dask_available, local_cluster
from ..errors import ParameterError

__all__ = ["run_batches", "dask_available"]


def _one(spec, circuit, controllers, job, record_inputs, keep_log=True):
    from .engine import run_trials

    traits, rows_of, seeds = job
    return run_trials(spec, circuit, traits, controllers, rows_of, seeds,
                      record_inputs=record_inputs, keep_log=keep_log)


def run_batches(spec, circuit, controllers, jobs, *, record_inputs=False, workers=None,
                scheduler=None, timeout=10.0, progress=None, processes=True, keep_log=True):
    """Run ``jobs`` (``(traits, rows_of, seeds)`` each) on Dask; results in the jobs' order.

    ``progress(batches_done)`` after each batch. ``processes=False`` runs the local cluster's
    workers as threads of this process (tests; the same results).
    """
    if not dask_available():
        raise ParameterError("workers/scheduler need Dask, which is not installed: "
                             "pip install 'assistme_study[dask]'")
    if scheduler is not None:
        scheduler = check_scheduler(scheduler)
    from distributed import Client, as_completed

    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout=timeout)
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                first = str(exc).splitlines()[0] if str(exc) else ""
                raise ParameterError(f"scheduler: cannot reach the Dask scheduler at "
                                     f"{scheduler} ({type(exc).__name__}: {first})") from None
        else:
            cluster = local_cluster(workers, processes=processes)
            client = Client(cluster)
        try:
            shared = client.scatter([spec, circuit, controllers], broadcast=True)
            futs = {client.submit(_one, *shared, job, record_inputs, keep_log, pure=False): i
                    for i, job in enumerate(jobs)}
            out = [None] * len(jobs)
            done = 0
            for fut in as_completed(futs):
                out[futs[fut]] = fut.result()
                done += 1
                if progress is not None:
                    progress(done)
            return out
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()
