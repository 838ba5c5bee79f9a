"""The staging folder a run writes into, and the removal of folders and files of ours."""

from __future__ import annotations

import contextlib
import hashlib
import os
import stat

from ..errors import OutputError
from . import fs
from .fs import _DIR_FLAGS, _UMASK, _lstat, _token
from .manifest import _reserved, _safe_rel
from .place import _Place

#: The mark inside a staging folder beside the target (removed as it becomes the target): a
#: folder named like a leftover stage without it (a folder of the user's, a run's output
#: written there) is never removed.
_STAGE_MARK = ".assistme-study.stage"
_STAGE_TEXT = b"assistme-study staging folder; removed by the next run if left here\n"


def _remove_ours(dir_fd: int, name: str) -> None:
    st = _lstat(name, dir_fd)
    if st is None or st.st_uid != os.geteuid():
        return
    with contextlib.suppress(OSError):
        if stat.S_ISDIR(st.st_mode):
            fs._fs.rmtree(name, dir_fd)
        else:
            fs._fs.unlink(name, dir_fd)



def _is_our_stage(pfd: int, name: str) -> bool:
    """``name`` beside the target is a staging folder of ours: a folder (not a link), ours,
    holding our mark (:data:`_STAGE_MARK`, exactly its text)."""
    st = _lstat(name, pfd)
    if st is None or not stat.S_ISDIR(st.st_mode) or st.st_uid != os.geteuid():
        return False
    try:
        sfd = os.open(name, _DIR_FLAGS, dir_fd=pfd)
    except OSError:
        return False
    try:
        mst = _lstat(_STAGE_MARK, sfd)
        if mst is None or not stat.S_ISREG(mst.st_mode) or mst.st_size != len(_STAGE_TEXT):
            return False
        fd = os.open(_STAGE_MARK, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=sfd)
        try:
            return os.pread(fd, len(_STAGE_TEXT) + 1, 0) == _STAGE_TEXT
        finally:
            os.close(fd)
    except OSError:
        return False
    finally:
        os.close(sfd)


def _remove_stage_mark(pfd: int, name: str) -> None:
    """The mark of the staging folder that became the target ``name``, removed."""
    with contextlib.suppress(OSError):
        tfd = os.open(name, _DIR_FLAGS, dir_fd=pfd)
        try:
            st = _lstat(_STAGE_MARK, tfd)
            if st is not None and stat.S_ISREG(st.st_mode):
                fs._fs.unlink(_STAGE_MARK, tfd)
        finally:
            os.close(tfd)



class _Stage:
    """The folder a run writes into: beside a target that does not exist yet (it becomes the
    target), inside one that does (its files move into place, on one file system)."""

    def __init__(self, place: _Place, pfd: int, tfd: int | None):
        self.where = "parent" if tfd is None else "target"
        self.dir_fd = os.dup(pfd if tfd is None else tfd)  # held until close()
        base = place.parent if tfd is None else place.real
        prefix = place.stage_prefix if tfd is None else ".assistme-study.tmp-"
        while True:
            self.name = prefix + _token()
            try:
                fs._fs.mkdir(self.name, self.dir_fd, 0o700)
                break
            except FileExistsError:  # pragma: no cover - 37**8 names
                continue
            except OSError as exc:  # (a read-only target): named, not the staging folder
                raise OSError(exc.errno, exc.strerror, place.display) from None
        self.path = os.path.join(base, self.name)
        if self.where == "parent":  # marked ours, so only ours is ever removed as a leftover
            try:
                sfd = os.open(self.name, _DIR_FLAGS, dir_fd=self.dir_fd)
                try:
                    fs._fs.write(_STAGE_MARK, _STAGE_TEXT, sfd)
                finally:
                    os.close(sfd)
            except BaseException as exc:
                with contextlib.suppress(OSError):
                    fs._fs.rmtree(self.name, self.dir_fd)
                os.close(self.dir_fd)
                if isinstance(exc, OSError):
                    raise OSError(exc.errno, exc.strerror, place.display) from None
                raise

    def scan(self, display: str) -> dict[str, str]:
        """Files (rel -> sha256) the run wrote; gives them the usual modes."""
        files: dict[str, str] = {}
        for root, dirs, names in os.walk(self.path):
            dirs.sort()
            rel_root = os.path.relpath(root, self.path).replace(os.sep, "/")
            rel_root = "" if rel_root == "." else rel_root
            for name in sorted(dirs + names):
                full = os.path.join(root, name)
                rel = f"{rel_root}/{name}" if rel_root else name
                if rel == _STAGE_MARK and self.where == "parent":
                    continue  # our mark, not an output
                st = os.lstat(full)
                if _reserved(rel) or not _safe_rel(rel):
                    raise OutputError(f"{os.path.join(display, *rel.split('/'))}: a reserved "
                                      f"name; outputs may not use it")
                if stat.S_ISDIR(st.st_mode):
                    continue
                if stat.S_ISREG(st.st_mode):
                    os.chmod(full, 0o666 & ~_UMASK)
                    h = hashlib.sha256()
                    with open(full, "rb") as fh:
                        for block in iter(lambda fh=fh: fh.read(1 << 20), b""):
                            h.update(block)
                    files[rel] = h.hexdigest()
                else:
                    raise OutputError(f"{os.path.join(display, *rel.split('/'))}: the run "
                                      f"made something not a file or a folder")
        return files

    def remove(self) -> None:
        _remove_ours(self.dir_fd, self.name)

    def close(self) -> None:
        os.close(self.dir_fd)
