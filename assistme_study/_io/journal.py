"""The commit of a run's files into the target under a journal, and its rollback."""

from __future__ import annotations

import contextlib
import os
import stat

from ..errors import OutputError
from . import fs
from .fs import _DIR_FLAGS, _UMASK, _Dirs, _lstat, _sha256_at, _token
from .manifest import _INSIDE, MANIFEST, _Manifest, _manifest_doc, _read_manifest, _write_manifest
from .place import _Place
from .signals import _COMMITS, _signals_deferred
from .stage import _is_our_stage, _remove_ours, _remove_stage_mark, _Stage


def _rollback(place: _Place, pfd: int, tfd: int, journal: dict) -> None:
    """Undo an unfinished commit from its journal; every step may be repeated (a rollback
    that is itself cut short is finished by the next run)."""
    dirs = _Dirs(tfd, place.display)
    try:
        new = journal["files"]
        moved = list(journal["replace"]) + list(journal["remove"])
        replaced = set(journal["replace"])
        bfd = dirs.get(journal["backup"], strict=False)
        for rel, digest in new.items():  # the new run's files that had no earlier namesake
            if rel in replaced:
                continue
            parent, _, leaf = rel.rpartition("/")
            fd = dirs.get(parent, strict=False)
            if fd is not None and _sha256_at(leaf, fd) == digest:
                fs._fs.unlink(leaf, fd)
        for i, rel in enumerate(moved):  # the earlier bytes, back where they were
            if bfd is None or _lstat(str(i), bfd) is None:
                continue
            parent, _, leaf = rel.rpartition("/")
            fd = dirs.get(parent, strict=False)
            if fd is None:
                continue  # its folder is gone (or a link now): the bytes stay in the backup
            there = _lstat(leaf, fd)
            if there is not None:
                if _sha256_at(leaf, fd) != new.get(rel):
                    continue  # not the new run's file: never removed; the backup is kept
                fs._fs.unlink(leaf, fd)
            fs._fs.rename(str(i), leaf, bfd, fd)
        for rel in reversed(journal["dirs"]):  # folders the commit made, if empty again
            parent, _, leaf = rel.rpartition("/")
            fd = dirs.get(parent, strict=False)
            dirs.forget(rel)
            if fd is not None:
                with contextlib.suppress(OSError):
                    fs._fs.rmdir(leaf, fd)
        _write_manifest(tfd, journal.get("old"), place.display)
    finally:
        dirs.close()
    _remove_ours(tfd, journal["backup"])
    if journal["stage_in"] == "parent":  # only a stage of ours, marked
        if place.leftover.match(journal["stage"]) and _is_our_stage(pfd, journal["stage"]):
            _remove_ours(pfd, journal["stage"])
    elif _INSIDE.match(journal["stage"]):
        _remove_ours(tfd, journal["stage"])



def _plan(place: _Place, tfd: int, dirs: _Dirs, old: _Manifest | None,
          new: dict[str, str]) -> tuple[list[str], list[str], list[str]]:
    """(files to replace, stale files to remove, folders to make); refuses a write into a link
    or a non-folder, onto a folder, or onto a file the manifest does not vouch for."""
    owned = old.files if old is not None else {}
    replace, make = [], []
    missing: set[str] = set()
    for rel in sorted(new):
        parent, _, leaf = rel.rpartition("/")
        if parent and parent not in missing:
            parts = parent.split("/")
            for k in range(1, len(parts) + 1):
                sub = "/".join(parts[:k])
                if sub in missing or dirs.get(sub) is None:
                    if sub not in missing:
                        missing.add(sub)
                        make.append(sub)
        if parent in missing:
            continue
        fd = dirs.get(parent)
        st = _lstat(leaf, fd)
        if st is None:
            continue
        where = dirs.show(rel)
        if stat.S_ISLNK(st.st_mode):
            raise OutputError(f"{where}: is a symbolic link, not a file this program wrote; "
                              f"remove it or choose another output folder")
        if stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{where}: is a folder, cannot write a file there")
        if rel not in owned:
            raise OutputError(f"{where}: exists and was not written here by assistme-study (its "
                              f"{MANIFEST} does not list it); move it away or choose another "
                              f"output folder")
        if _sha256_at(leaf, fd) != owned[rel]:
            raise OutputError(f"{where}: changed since assistme-study wrote it (its bytes no "
                              f"longer match the checksum in {MANIFEST}); move it away or "
                              f"choose another output folder")
        replace.append(rel)
    remove = []
    probe = _Dirs(tfd, place.display, probe=True)  # a manifest may list millions of files
    try:
        for rel, digest in owned.items():
            if rel in new:
                continue
            parent, _, leaf = rel.rpartition("/")
            fd = probe.get(parent, strict=False)
            if fd is not None and _sha256_at(leaf, fd) == digest:
                remove.append(rel)
    finally:
        probe.close()
    return replace, remove, make


def _check_inputs(place: _Place, inputs, new: dict[str, str], remove: list[str]) -> None:
    real = os.path.realpath(place.real)
    touched = set(new) | set(remove)
    for src in inputs:
        path = os.path.realpath(os.fspath(src))
        if path != real and not path.startswith(real.rstrip(os.sep) + os.sep):
            continue
        rel = os.path.relpath(path, real).replace(os.sep, "/")
        if os.path.isdir(path):
            hit = sorted(p for p in touched if rel == "." or p.startswith(rel + "/"))
            if hit:
                raise OutputError(f"{src}: an input folder of this run; writing to "
                                  f"{place.display} would change {hit[0]} in it; choose "
                                  f"another output folder")
        elif rel in touched:
            raise OutputError(f"{src}: an input of this run would be "
                              f"{'overwritten' if rel in new else 'removed'} by writing to "
                              f"{place.display}; choose another output folder")


def _commit_new(place: _Place, pfd: int, stage: _Stage, kind: str,
                files: dict[str, str]) -> None:
    """A target that does not exist: the staging folder, manifest included, becomes it."""
    sfd = os.open(stage.name, _DIR_FLAGS, dir_fd=pfd)
    try:
        fs._fs.write(MANIFEST, _manifest_doc(kind, files).encode("utf-8"), sfd)
    finally:
        os.close(sfd)
    os.chmod(stage.name, 0o777 & ~_UMASK, dir_fd=pfd)  # a folder of ours (0700 until now)
    with _signals_deferred() as held:
        held.check()
        try:
            fs._fs.rename(stage.name, place.name, pfd, pfd)  # the commit point
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, place.display) from None
        _COMMITS.append(place.display)
        _remove_stage_mark(pfd, place.name)  # (if killed first: by the next run's tidying)


def _commit_in_place(place: _Place, pfd: int, tfd: int, stage: _Stage, kind: str,
                     files: dict[str, str], inputs, memo: dict | None = None) -> None:
    """Move the staged files into an existing target under a journal (see the package notes)."""
    dirs = _Dirs(tfd, place.display)
    try:
        old = _read_manifest(tfd, place.display, memo)
        if old is not None and old.kind != kind:
            raise OutputError(f"{place.display}: holds the output of '{old.kind}' (see its "
                              f"{MANIFEST}); write the {kind} output to another folder")
        _check_inputs(place, inputs, files, [])  # named as inputs before as unowned files
        replace, remove, make = _plan(place, tfd, dirs, old, files)
        _check_inputs(place, inputs, files, remove)
        journal = {"kind": kind, "files": files, "replace": replace, "remove": remove,
                   "dirs": make, "backup": f".assistme-study.bak-{_token()}",
                   "stage_in": stage.where, "stage": stage.name,
                   "old": None if old is None else old.raw}
        with _signals_deferred() as held:
            # the journal: the earlier manifest's text (put back by a rollback) and the plan
            _write_manifest(tfd, _manifest_doc(old.kind if old else kind, {}, journal),
                            place.display)
            try:
                _apply(place, tfd, dirs, stage, journal, held)
            except BaseException:
                with contextlib.suppress(Exception):
                    _rollback(place, pfd, tfd, journal)
                raise
            _COMMITS.append(place.display)
            _finish(tfd, dirs, journal)
    finally:
        dirs.close()


def _apply(place: _Place, tfd: int, dirs: _Dirs, stage: _Stage, journal: dict,
           held: _signals_deferred) -> None:
    def fail(exc: OSError, rel: str):
        return OSError(exc.errno, exc.strerror, dirs.show(rel))

    fs._fs.mkdir(journal["backup"], tfd, 0o700)
    bfd = dirs.get(journal["backup"])
    for i, rel in enumerate(journal["replace"] + journal["remove"]):
        parent, _, leaf = rel.rpartition("/")
        try:
            fs._fs.rename(leaf, str(i), dirs.get(parent), bfd)
        except OSError as exc:
            raise fail(exc, rel) from None
    for rel in journal["dirs"]:
        parent, _, leaf = rel.rpartition("/")
        try:
            fs._fs.mkdir(leaf, dirs.get(parent))
        except OSError as exc:
            raise fail(exc, rel) from None
    sdirs = _Dirs(os.open(stage.name, _DIR_FLAGS, dir_fd=stage.dir_fd), stage.path)
    try:
        for rel in sorted(journal["files"]):
            parent, _, leaf = rel.rpartition("/")
            try:
                fs._fs.rename(leaf, leaf, sdirs.get(parent), dirs.get(parent))
            except OSError as exc:
                raise fail(exc, rel) from None
    finally:
        sdirs.close()
        os.close(sdirs.root)
    held.check()  # a signal so far: rolled back, the folder as it was
    # the commit point: the journal replaced by the new run's manifest
    _write_manifest(tfd, _manifest_doc(journal["kind"], journal["files"]), place.display)


def _finish(tfd: int, dirs: _Dirs, journal: dict) -> None:
    """After the commit point: drop the earlier bytes and the folders stale files left empty."""
    _remove_ours(tfd, journal["backup"])
    dirs.forget(journal["backup"])
    keep = {rel.rpartition("/")[0] for rel in journal["files"]}
    for rel in sorted({r.rpartition("/")[0] for r in journal["remove"]} - {""}, reverse=True):
        folder = rel
        while folder and not any(k == folder or k.startswith(folder + "/") for k in keep):
            parent, _, leaf = folder.rpartition("/")
            fd = dirs.get(parent, strict=False)
            dirs.forget(folder)
            if fd is None:
                break
            try:
                fs._fs.rmdir(leaf, fd)
            except OSError:
                break
            folder = parent
