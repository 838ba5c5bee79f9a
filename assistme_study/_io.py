"""Atomic output: one file (temporary file + rename) or one run's folder (:func:`output_dir`)."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import OutputError

__all__ = ["atomic_path", "write_text", "write_csv", "write_csvs", "save_png", "output_dir",
           "MANIFEST"]

_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[str]:
    """Yield a temporary path next to ``path``; on success rename it to ``path``.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    path = os.fspath(path)
    folder = os.path.dirname(path) or "."
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=suffix or os.path.splitext(path)[1],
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


#: Name of the manifest that :func:`output_dir` writes into every folder it fills. It lists
#: the files of the last run, so that the next run can remove exactly those (and never a file
#: this program did not write).
MANIFEST = ".assistme-study-outputs.json"


def _manifest(target: str) -> dict:
    path = os.path.join(target, MANIFEST)
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except FileNotFoundError:
        return {}
    except (OSError, ValueError):
        return {}  # unreadable: treat as absent, remove nothing
    return doc if isinstance(doc, dict) else {}


def _read_manifest(target: str) -> list[str]:
    files = _manifest(target).get("files", [])
    return [f for f in files if isinstance(f, str) and _safe_rel(f)] \
        if isinstance(files, list) else []


def _inside(path: str, folder: str) -> bool:
    path, folder = os.path.realpath(path), os.path.realpath(folder)
    return path == folder or path.startswith(folder.rstrip(os.sep) + os.sep)


def _safe_rel(rel: str) -> bool:
    parts = rel.replace("\\", "/").split("/")
    return bool(rel) and not os.path.isabs(rel) and ".." not in parts and "" not in parts


def _staged_files(stage: str) -> list[str]:
    out = []
    for root, dirs, files in os.walk(stage):
        dirs.sort()
        for name in sorted(files):
            rel = os.path.relpath(os.path.join(root, name), stage)
            out.append(rel.replace(os.sep, "/"))
    return sorted(out)


def _rename_error(exc: OSError, stage: str, target: str) -> OSError:
    """The same error, naming the real target instead of the staging folder."""

    def fix(name):
        if isinstance(name, str) and name.startswith(stage):
            return target + name[len(stage):]
        return name

    if exc.filename is None or fix(exc.filename) == exc.filename:
        return exc
    new = type(exc)(exc.errno, exc.strerror, fix(exc.filename))
    if exc.filename2 is not None:
        new.filename2 = fix(exc.filename2)
    return new


def _check_target(target: str) -> None:
    if os.path.exists(target) and not os.path.isdir(target):
        raise OutputError(f"{target}: exists and is not a folder")


def _conflicts(target: str, files: list[str]) -> None:
    """Refuse before any rename when a new file's place is taken by a folder (or vice versa)."""
    for rel in files:
        dest = os.path.join(target, *rel.split("/"))
        if os.path.isdir(dest):
            raise OutputError(f"{dest}: is a folder, cannot write a file there")
        parent = os.path.dirname(dest)
        while len(parent) > len(target):
            if os.path.exists(parent) and not os.path.isdir(parent):
                raise OutputError(f"{parent}: exists and is not a folder")
            parent = os.path.dirname(parent)


@contextlib.contextmanager
def output_dir(target: str | os.PathLike, *, kind: str | None = None,
               inputs=()) -> Iterator[Path]:
    """Stage one run's outputs and put them into ``target`` all or nothing.

    Yields a fresh temporary folder beside ``target``; write every output file under it.
    When the block finishes, the files replace their namesakes in ``target``, the files an
    earlier run of this program wrote there (listed in its manifest, :data:`MANIFEST`) and
    this run did not write are removed, and a new manifest is written. Files that this program
    did not write are never touched. When the block raises (bad input, a full disk, an
    interrupt) the staging folder is removed and ``target`` is left exactly as it was; an
    ``OSError`` names the path in ``target``, not the temporary one.

    ``kind`` names the command whose output this is (``"analyse"``, ``"simulate"``, ...): a
    folder that holds another command's output (by its manifest) is refused with an
    :class:`~assistme_study.errors.OutputError`, so that, say, ``analyse --out`` into a
    ``simulate`` folder never removes the simulation's files. ``inputs`` are the run's input
    files: a run that would overwrite or remove one of them is refused before anything moves.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp()) / "out"
    >>> with output_dir(d) as stage:
    ...     _ = (stage / "a.csv").write_text("x\\n1\\n")
    >>> sorted(p.name for p in d.iterdir())
    ['.assistme-study-outputs.json', 'a.csv']
    """
    target = os.path.abspath(os.fspath(target))
    _check_target(target)
    owner = _manifest(target).get("kind") if os.path.isdir(target) else None
    if kind is not None and owner is not None and owner != kind:
        raise OutputError(f"{target}: holds the output of '{owner}' (see its {MANIFEST}); "
                          f"write the {kind} output to another folder")
    inputs = [os.fspath(p) for p in inputs if isinstance(p, str | os.PathLike)]
    parent = os.path.dirname(target)
    created = []  # ancestors this call creates, removed again on failure
    p = parent
    while not os.path.exists(p):
        created.append(p)
        p = os.path.dirname(p)
    os.makedirs(parent, exist_ok=True)
    stage = tempfile.mkdtemp(prefix=f".{os.path.basename(target)}.tmp-", dir=parent)
    committed = False
    try:
        try:
            yield Path(stage)
        except OSError as exc:
            raise _rename_error(exc, stage, target) from None
        files = _staged_files(stage)
        _check_target(target)
        _conflicts(target, files)
        stale = [f for f in _read_manifest(target) if f not in set(files) and f != MANIFEST]
        for src in inputs:
            if not _inside(src, target):
                continue
            rel = os.path.relpath(os.path.realpath(src), os.path.realpath(target))
            rel = rel.replace(os.sep, "/")
            if rel in files or rel in stale:
                raise OutputError(f"{src}: an input of this run would be "
                                  f"{'overwritten' if rel in files else 'removed'} by "
                                  f"writing to {target}; choose another output folder")
        doc = {"written_by": "assistme_study", "files": files}
        if kind is not None:
            doc["kind"] = kind
        manifest = json.dumps(doc, indent=1)
        for root, _, names in os.walk(stage):
            for name in names:
                os.chmod(os.path.join(root, name), 0o666 & ~_UMASK)
        if not os.path.exists(target):
            with open(os.path.join(stage, MANIFEST), "w", encoding="utf-8") as fh:
                fh.write(manifest + "\n")
            os.chmod(stage, 0o777 & ~_UMASK)
            os.rename(stage, target)
            committed = True
            return
        for rel in files:
            dest = os.path.join(target, *rel.split("/"))
            os.makedirs(os.path.dirname(dest), exist_ok=True)
            os.replace(os.path.join(stage, *rel.split("/")), dest)
        committed = True
        for rel in stale:
            dest = os.path.join(target, *rel.split("/"))
            if os.path.isfile(dest) or os.path.islink(dest):
                with contextlib.suppress(OSError):
                    os.unlink(dest)
                folder = os.path.dirname(dest)
                while len(folder) > len(target):  # folders the earlier run made, now empty
                    try:
                        os.rmdir(folder)
                    except OSError:
                        break
                    folder = os.path.dirname(folder)
        write_text(os.path.join(target, MANIFEST), manifest + "\n")
    finally:
        if os.path.isdir(stage):
            shutil.rmtree(stage, ignore_errors=True)
        if not committed:
            for p in created:
                with contextlib.suppress(OSError):
                    os.rmdir(p)
