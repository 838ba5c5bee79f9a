"""Dask plumbing shared by ``power`` and ``simulate`` (a module at the bottom of the package:
it imports nothing of the package's but its errors)."""

from __future__ import annotations

import os

from .errors import ParameterError

__all__ = ["dask_available", "check_scheduler", "cores", "local_cluster"]


def dask_available() -> bool:
    import importlib.util

    return (importlib.util.find_spec("dask") is not None
            and importlib.util.find_spec("distributed") is not None)


_PROTOCOLS = ("tcp", "tls", "inproc", "ucx", "ws", "wss")


def check_scheduler(address) -> str:
    """A Dask scheduler address, checked here so a malformed one is one clear line."""
    from urllib.parse import urlsplit

    hint = "write tcp://HOST:PORT"
    if not isinstance(address, str) or not address.strip():
        raise ParameterError(f"scheduler must be an address such as tcp://HOST:PORT, got "
                             f"{address!r}")
    if any(ch.isspace() for ch in address) or "://" not in address:
        raise ParameterError(f"scheduler must be an address such as tcp://HOST:PORT, got "
                             f"{address!r}")
    try:
        u = urlsplit(address)
        host, port = u.hostname, u.port
    except ValueError as exc:
        raise ParameterError(f"scheduler: {address!r} is not a valid address ({exc}); "
                             f"{hint}") from None
    scheme = u.scheme.lower()
    if scheme not in _PROTOCOLS:
        raise ParameterError(f"scheduler: {scheme or '(none)'}:// is not a protocol a Dask "
                             f"scheduler listens on ({', '.join(_PROTOCOLS)}); {hint}")
    if scheme != "inproc":
        if not host:
            raise ParameterError(f"scheduler: {address!r} names no host; {hint}")
        if u.path not in ("", "/") or u.query or u.fragment:
            raise ParameterError(f"scheduler: {address!r} has a path or query after the "
                                 f"host; {hint}")
        if port == 0:
            raise ParameterError(f"scheduler: port 0 in {address!r}; {hint}")
    return address


def cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def local_cluster(workers: int, *, processes: bool = True):
    """A ``distributed.LocalCluster`` of ``workers`` single-threaded workers, quiet, and with its
    HTTP server on a free loopback port: it starts one even without a dashboard, and on the
    default 8787, taken by another cluster on the machine, it warns and moves."""
    import logging

    from distributed import LocalCluster

    # silence_logs: shutdown races (a last heartbeat) are logged as errors otherwise
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=processes,
                        dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL)
