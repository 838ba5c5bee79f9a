"""Running batches of simulated trials on Dask (``simulate --workers N | --scheduler ADDR``).

Each batch is a chunk of participants with their own seeds (:func:`~.study.simulate_study`), so
where a batch runs does not change its trials: the results are the in-process ones, byte for
byte. Dask is imported here only (the ``[dask]`` extra).
"""

from __future__ import annotations

import re

from ..errors import ParameterError

__all__ = ["run_batches", "dask_available"]


def dask_available() -> bool:
    import importlib.util

    return (importlib.util.find_spec("dask") is not None
            and importlib.util.find_spec("distributed") is not None)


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
    if scheduler is not None and not (isinstance(scheduler, str) and re.fullmatch(
            r"[a-z][a-z0-9+.-]*://\S+", scheduler)):
        raise ParameterError(f"scheduler must be an address such as tcp://HOST:PORT, got "
                             f"{scheduler!r}")
    from distributed import Client, LocalCluster, as_completed

    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout=timeout)
            except (OSError, TimeoutError) as exc:
                raise ParameterError(f"scheduler: cannot reach the Dask scheduler at "
                                     f"{scheduler} ({type(exc).__name__}: {exc})") from None
        else:
            import logging

            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=processes,
                                   dashboard_address=None, silence_logs=logging.CRITICAL)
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
