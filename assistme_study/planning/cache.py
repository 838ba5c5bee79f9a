"""Chunk cache: every finished chunk is a small JSON file that records the hash of its
parameters and a checksum of its content; a chunk that does not verify is recomputed."""

from __future__ import annotations

import hashlib
import json
import os

from ..errors import ParameterError

#: Version of the chunk computation; part of every chunk's parameter hash.
_CACHE_VERSION = 3
_CHUNK_FORMAT = "assistme-study power chunk"
_CHUNK_MAX_BYTES = 1_000_000


def _chunk_params(base_key: str, n: int, c: int, m: int, metrics) -> str:
    return hashlib.sha256(json.dumps({"base": base_key, "n": n, "chunk": c, "m": m,
                                      "metrics": list(metrics)}, sort_keys=True).encode()
                          ).hexdigest()


def _checksum(params: str, counts, method: str) -> str:
    body = json.dumps({"params": params, "counts": counts, "exact_method": method},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(body.encode()).hexdigest()


def _cache_path(cache: str, key: str, n: int, c: int, m: int) -> str:
    return os.path.join(cache, f"power-{key[:16]}-n{n}-c{c}-m{m}.json")


def _valid_counts(counts, n_metrics: int, n_cols: int, m: int) -> bool:
    if not isinstance(counts, list) or len(counts) != n_metrics:
        return False
    for row in counts:
        if not isinstance(row, list) or len(row) != n_cols:
            return False
        for cell in row:
            if not isinstance(cell, list) or len(cell) != 3:
                return False
            if any(type(x) is not int or not 0 <= x <= m for x in cell):
                return False
            rej, rej_nd, deg = cell
            if rej_nd > rej or rej - rej_nd > deg:
                return False
    return True


def _no_constants(name):
    raise ValueError(f"{name} is not a count")


def _cache_read(cache, key, n, c, m, metrics, n_cols):
    """``(result, status)``: status ``missing`` (no file), ``ok`` or ``bad`` (present but it
    does not verify; never raises)."""
    path = _cache_path(cache, key, n, c, m)
    try:
        flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0)
        fd = os.open(path, flags)
    except FileNotFoundError:
        return None, "missing"
    except OSError:
        return None, "bad"
    try:
        with os.fdopen(fd, "rb") as fh:
            import stat

            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                return None, "bad"
            raw = fh.read(_CHUNK_MAX_BYTES + 1)
        if len(raw) > _CHUNK_MAX_BYTES:
            return None, "bad"
        doc = json.loads(raw.decode("utf-8"), parse_constant=_no_constants)
    except (OSError, ValueError, RecursionError, UnicodeDecodeError):
        return None, "bad"
    params = _chunk_params(key, n, c, m, metrics)
    if (not isinstance(doc, dict) or doc.get("format") != _CHUNK_FORMAT
            or doc.get("params") != params or not isinstance(doc.get("exact_method"), str)
            or len(doc["exact_method"]) > 500
            or not _valid_counts(doc.get("counts"), len(metrics), n_cols, m)
            or doc.get("checksum") != _checksum(params, doc["counts"], doc["exact_method"])):
        return None, "bad"
    return {"counts": doc["counts"], "exact_method": doc["exact_method"]}, "ok"


def _cache_write(cache, key, n, c, m, metrics, res) -> bool:
    """Store a finished chunk (atomically; a link of its name is replaced, not followed);
    False when it cannot be stored (the run goes on: the cache is an optimisation)."""
    from .._io import write_text

    params = _chunk_params(key, n, c, m, metrics)
    doc = {"format": _CHUNK_FORMAT, "params": params, "n": n, "chunk": c, "studies": m,
           "metrics": list(metrics), "counts": res["counts"],
           "exact_method": res["exact_method"],
           "checksum": _checksum(params, res["counts"], res["exact_method"])}
    try:
        os.makedirs(cache, exist_ok=True)
        write_text(_cache_path(cache, key, n, c, m), json.dumps(doc) + "\n")
    except OSError:
        return False
    return True


def _cache_key(cache, src, spec: dict) -> tuple[str | None, str | None]:
    """``(cache_dir, base_key)``: the cache folder (checked) and the hash of everything a
    chunk's counts depend on but its size and index (the source's fingerprint, the
    parameters ``spec``); ``(None, None)`` without a cache."""
    if cache is None:
        return None, None
    if not isinstance(cache, str | os.PathLike) or not os.fspath(cache):
        raise ParameterError(f"cache must be a folder path, got {cache!r}")
    cache_dir = os.fspath(cache)
    if os.path.lexists(cache_dir) and not os.path.isdir(cache_dir):
        raise ParameterError(f"cache: {cache_dir} exists and is not a folder")
    base_key = hashlib.sha256(json.dumps(
        {"v": _CACHE_VERSION, "source": src.fingerprint,
         **{key: v for key, v in spec.items() if key != "metrics"}},
        sort_keys=True, default=list).encode()).hexdigest()
    return cache_dir, base_key
