"""One file written atomically: a temporary file beside it, renamed over it when complete."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator

from .fs import _UMASK


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[str]:
    """Yield a temporary path next to ``path``; on success rename it to ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    path = os.fspath(path)
    folder = os.path.dirname(path) or "."
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix or os.path.splitext(path)[1][:16],
                               dir=folder)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_text(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(text)


def write_csv(path: str | os.PathLike, frame, **kwargs) -> None:
    """Write a DataFrame as CSV atomically (``index=False`` unless given)."""
    kwargs.setdefault("index", False)
    kwargs.setdefault("lineterminator", "\n")
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, **kwargs)


def write_csvs(folder: str | os.PathLike, frames, **kwargs) -> list[str]:
    """Write several DataFrames as ``folder/<name>.csv``, all or nothing.

    Every table is first written to a temporary file in ``folder``; only when all are written
    are they renamed into place, so a failure leaves no partial set of tables behind.
    """
    kwargs.setdefault("index", False)
    kwargs.setdefault("lineterminator", "\n")
    folder = os.fspath(folder)
    os.makedirs(folder, exist_ok=True)
    done: list[tuple[str, str]] = []
    try:
        for name, frame in frames.items():
            fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".csv", dir=folder)
            os.close(fd)
            done.append((tmp, os.path.join(folder, f"{name}.csv")))
            frame.to_csv(tmp, **kwargs)
            os.chmod(tmp, 0o666 & ~_UMASK)
    except BaseException:
        for tmp, _ in done:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise
    for tmp, path in done:
        os.replace(tmp, path)
    return [path for _, path in done]


def save_png(fig, path: str | os.PathLike, dpi: int = 100) -> str:
    """Save a matplotlib figure as PNG atomically, without a creation date in its metadata
    (the same figure gives the same bytes). Returns the path."""
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi, format="png", metadata={"Software": None})
    return os.fspath(path)
