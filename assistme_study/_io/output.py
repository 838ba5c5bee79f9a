"""``output_dir``: one run's outputs put into a folder all or nothing."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

from ..errors import OutputError
from .journal import _commit_in_place, _commit_new
from .lock import _Lock
from .manifest import _KIND, MANIFEST, _read_manifest
from .place import _Place
from .recovery import _tidy
from .stage import _Stage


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


@contextlib.contextmanager
def output_dir(target: str | os.PathLike, *, kind: str | None = None,
               inputs=()) -> Iterator[Path]:
    """Stage one run's outputs and put them into ``target`` all or nothing.

    Yields a fresh, private staging folder; write every output file under it. When the block
    finishes, the files replace their namesakes in ``target``, the files the previous run of
    this program wrote there (listed with their SHA-256 in its manifest, :data:`MANIFEST`) and
    this run did not write are removed, and a new manifest is written -- under a journal, so
    that a crash at any step leaves the folder as it was once the next run has opened it.
    Files this program did not write are never replaced nor removed: a file with an output's
    name that the manifest does not vouch for is refused. Nothing is written through a
    symbolic link. When the block raises (bad input, a full disk, an interrupt) the staging
    folder is removed and ``target`` is left exactly as it was; an ``OSError`` names the path
    in ``target``, not the temporary one. See the notes of :mod:`assistme_study._io` for the
    whole state machine and for what is not covered.

    ``kind`` names the command whose output this is (``"analyse"``, ``"simulate"``, ...;
    default ``"output"``): a folder that holds another command's output (by its manifest) is
    refused with an :class:`~assistme_study.errors.OutputError`, so that, say, ``analyse
    --out`` into a ``simulate`` folder never removes the simulation's files. ``inputs`` are the
    run's input files and folders: a run that would overwrite or remove one of them (or change
    anything inside an input folder) is refused before anything moves. A second run on the
    same target while this one holds it is refused naming this one's pid.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp()) / "out"
    >>> with output_dir(d) as stage:
    ...     _ = (stage / "a.csv").write_text("x\\n1\\n")
    >>> sorted(p.name for p in d.iterdir())
    ['.assistme-study-outputs.json', 'a.csv']
    """
    kind = _checked_kind(kind)
    inputs = [p for p in inputs if isinstance(p, str | os.PathLike)]
    place = _Place(target)
    created = _make_parent(place)  # ancestors this call creates, removed again on failure
    pfd = lock = stage = None
    committed = False
    try:
        pfd = place.open_parent()
        lock = _Lock(place, pfd)
        memo: dict = {}  # the manifest, read once unless it changes
        stage = _open_stage(place, pfd, kind, memo)
        try:
            yield Path(stage.path)
        except OSError as exc:
            raise _rename_error(exc, stage.path, place.display) from None
        _commit(place, pfd, stage, kind, stage.scan(place.display), inputs, memo)
        committed = True
    finally:
        _release(stage, lock, pfd, [] if committed else created)


def _checked_kind(kind: str | None) -> str:
    """The ``kind`` of :func:`output_dir` (default ``"output"``), refused unless a short name."""
    kind = "output" if kind is None else kind
    if not isinstance(kind, str) or not _KIND.match(kind):
        from ..errors import ParameterError

        raise ParameterError(f"kind must be a short lower-case name, got {kind!r}")
    return kind


def _make_parent(place: _Place) -> list[str]:
    """Make the target's parent; the folders that did not exist before, innermost first."""
    created = []
    p = place.parent
    while not os.path.lexists(p):
        created.append(p)
        p = os.path.dirname(p)
    os.makedirs(place.parent, exist_ok=True)
    return created


def _open_stage(place: _Place, pfd: int, kind: str, memo: dict) -> _Stage:
    """With the lock held: the folder settled (:func:`~.recovery._tidy`), a target holding
    another command's output refused, and the run's staging folder made."""
    _tidy(place, pfd, memo)
    tfd = place.open_target(pfd)
    try:
        if tfd is not None:
            old = _read_manifest(tfd, place.display, memo)
            if old is not None and old.kind != kind:
                raise OutputError(f"{place.display}: holds the output of '{old.kind}' (see "
                                  f"its {MANIFEST}); write the {kind} output to another "
                                  f"folder")
        return _Stage(place, pfd, tfd)
    finally:
        if tfd is not None:
            os.close(tfd)


def _commit(place: _Place, pfd: int, stage: _Stage, kind: str, files: dict[str, str], inputs,
            memo: dict) -> None:
    """The staged ``files`` put into the target: the stage becomes a new target, or its files
    move into the existing one under a journal."""
    tfd = place.open_target(pfd)
    if tfd is None:
        if stage.where != "parent":
            raise OutputError(f"{place.display}: removed while this run wrote into it")
        _commit_new(place, pfd, stage, kind, files)
    else:
        try:
            _commit_in_place(place, pfd, tfd, stage, kind, files, inputs, memo)
        finally:
            os.close(tfd)


def _release(stage: _Stage | None, lock: _Lock | None, pfd: int | None,
             created: list[str]) -> None:
    """Whatever happened: the staging folder removed (empty after a commit, gone when it
    became the target), the lock released, the parent closed, and the ancestors in
    ``created`` removed again."""
    try:
        if stage is not None:
            try:
                stage.remove()  # empty after a commit; gone when it became the target
            finally:
                stage.close()
    finally:
        try:
            if lock is not None:
                lock.release()
        finally:
            if pfd is not None:
                os.close(pfd)
            for p in created:
                with contextlib.suppress(OSError):
                    os.rmdir(p)
