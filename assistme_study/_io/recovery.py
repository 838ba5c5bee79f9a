"""Back to a settled folder: an unfinished commit rolled back, what killed runs left removed."""

from __future__ import annotations

import contextlib
import os
import stat

from . import fs
from .fs import _lstat
from .journal import _rollback
from .lock import _LOCK_TEXT, _Lock
from .manifest import _INSIDE, _read_manifest
from .place import _Place
from .stage import _is_our_stage, _remove_ours, _remove_stage_mark


def _tidy(place: _Place, pfd: int, memo: dict | None = None) -> None:
    """With the lock held: roll back an unfinished commit, then remove what killed runs left
    (staging folders beside and inside the target, temporary manifests, kept bytes)."""
    tfd = place.open_target(pfd)
    try:
        if tfd is not None:
            m = _read_manifest(tfd, place.display, memo)
            if m is not None and m.journal is not None:
                _rollback(place, pfd, tfd, m.journal)
            for name in os.listdir(tfd):
                if _INSIDE.match(name):
                    _remove_ours(tfd, name)
            if _is_our_stage(pfd, place.name):  # a run killed as its stage became the target
                _remove_stage_mark(pfd, place.name)
        for name in os.listdir(pfd):
            if place.leftover.match(name):
                _remove_stage_leftover(pfd, name)
            elif place.lock_tmp.match(name):
                _remove_lock_leftover(pfd, name)
    finally:
        if tfd is not None:
            os.close(tfd)



def _remove_stage_leftover(pfd: int, name: str) -> None:
    """A killed run's staging folder beside the target: removed when it is marked ours;
    an empty folder of that name is removed too (nothing is lost), any other one kept."""
    if _is_our_stage(pfd, name):
        _remove_ours(pfd, name)
        return
    st = _lstat(name, pfd)
    if st is not None and stat.S_ISDIR(st.st_mode) and st.st_uid == os.geteuid():
        with contextlib.suppress(OSError):
            fs._fs.rmdir(name, pfd)  # only if empty (a run killed before it marked it)


def _remove_lock_leftover(pfd: int, name: str) -> None:
    """A lock file a killed run left under its temporary name: removed when it is one (that
    text, one link, not locked by a run making it now)."""
    import fcntl

    try:
        fd = os.open(name, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=pfd)
    except OSError:
        return
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_nlink != 1 or st.st_uid != os.geteuid():
            return
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return  # a run is making its lock from it
        if _LOCK_TEXT.match(os.pread(fd, 64, 0)):
            with contextlib.suppress(OSError):
                fs._fs.unlink(name, pfd)
    finally:
        os.close(fd)


def tidy_output_dir(target: str | os.PathLike) -> None:
    """Bring ``target`` back to a settled state, as the next run would before writing: roll
    back a commit cut short by a crash, remove a killed run's staging folders. Refused (an
    :class:`~assistme_study.errors.OutputError`) while another run holds the folder's lock."""
    place = _Place(target)
    if not os.path.isdir(place.parent):
        return
    pfd = place.open_parent()
    try:
        lock = _Lock(place, pfd)
        try:
            _tidy(place, pfd)
        finally:
            lock.release()
    finally:
        os.close(pfd)
