"""One run per output folder: an advisory lock on ``.NAME.lock`` beside the target."""

from __future__ import annotations

import contextlib
import errno
import os
import re
import stat

from ..errors import OutputError
from . import fs
from .fs import _lstat, _token
from .place import _Place

#: What a lock file of ours holds, and nothing else (a file of that name that does not is the
#: user's, never truncated, overwritten nor removed).
_LOCK_TEXT = re.compile(rb"^assistme-study lock: pid [0-9]{1,10}\n$")


class _Lock:
    """``flock`` on ``.NAME.lock`` beside the target, removed on release (the inode is checked
    after locking, so a lock file removed by its holder meanwhile is never shared).

    A lock file is made whole before it has the lock's name: written (``assistme-study lock:
    pid N``) and locked under a temporary name, then hard-linked to ``.NAME.lock``, which
    fails when that name exists. An existing ``.NAME.lock`` is taken over only when it is a
    stale lock of ours (unlocked, one link, that exact text), by removing it and making a new
    one; any other file of that name (a file of the user's, a hard link to one) is refused,
    never written to."""

    def __init__(self, place: _Place, pfd: int):
        self.pfd, self.fd, self.name, self.file = pfd, -1, place.lock_name, True
        self.where = os.path.join(place.parent, self.name)
        while not self._create(place):
            self._take_over_stale(place)

    def _create(self, place: _Place) -> bool:
        """A new lock file under the lock's name; False when that name exists already."""
        import fcntl

        tmp = f"{self.name}-tmp-{_token()}"
        try:
            fs._fs.write(tmp, f"assistme-study lock: pid {os.getpid()}\n".encode(), self.pfd)
        except OSError as exc:
            with contextlib.suppress(OSError):
                if _lstat(tmp, self.pfd) is not None:
                    fs._fs.unlink(tmp, self.pfd)
            if exc.errno in (errno.EACCES, errno.EROFS, errno.EPERM):
                self._lock_the_target(place, self.pfd)  # a parent we may not write into
                return True
            raise OSError(exc.errno, exc.strerror, place.display) from None
        try:
            try:
                fd = os.open(tmp, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=self.pfd)
            except FileNotFoundError:  # pragma: no cover - removed as a leftover meanwhile
                return False
            try:  # a new inode: contended only by the lock holder's tidying, for a moment
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                return False  # the lock is held: refused by _take_over_stale
            try:
                os.link(tmp, self.name, src_dir_fd=self.pfd, dst_dir_fd=self.pfd,
                        follow_symlinks=False)
            except FileExistsError:
                os.close(fd)
                return False
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EPERM, errno.EOPNOTSUPP, errno.ENOTSUP, errno.EMLINK):
                    return self._create_in_place(place)  # a file system without hard links
                raise OSError(exc.errno, exc.strerror, place.display) from None
            except BaseException:
                os.close(fd)
                raise
            self.fd = fd
            return True
        finally:
            try:
                with contextlib.suppress(OSError):
                    fs._fs.unlink(tmp, self.pfd)
            except BaseException:  # the caller gets no lock: none stays held
                if self.fd >= 0:
                    os.close(self.fd)
                    self.fd = -1
                raise

    def _create_in_place(self, place: _Place) -> bool:
        """Where hard links are not supported (FAT, some network file systems): the lock file
        made under its own name, never over an existing one, then locked and written."""
        import fcntl

        try:
            fd = os.open(self.name, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW
                         | os.O_CLOEXEC, 0o644, dir_fd=self.pfd)
        except FileExistsError:
            return False
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, place.display) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            os.pwrite(fd, f"assistme-study lock: pid {os.getpid()}\n".encode(), 0)
        except BlockingIOError:
            os.close(fd)
            return False
        except OSError as exc:
            with contextlib.suppress(OSError):
                fs._fs.unlink(self.name, self.pfd)
            os.close(fd)
            raise OSError(exc.errno, exc.strerror, place.display) from None
        self.fd = fd
        return True

    def _take_over_stale(self, place: _Place) -> None:
        """The existing ``.NAME.lock``: refused while another run holds it, or when it is not
        a lock file of ours; removed when it is a stale one (then a new one is made)."""
        try:
            fd = os.open(self.name, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=self.pfd)
        except FileNotFoundError:
            return  # its holder removed it meanwhile
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise OutputError(f"{self.where}: is a symbolic link; remove it") from None
            raise OSError(exc.errno, exc.strerror, self.where) from None
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise self._not_ours()
            try:
                locked = self._flock(fd, place)  # refused while another run holds it
            except OutputError:
                fd = -1  # closed
                raise
            if not locked:  # replaced meanwhile (closed)
                fd = -1
                return
            text = os.pread(fd, 64, 0)
            if not _LOCK_TEXT.match(text):
                raise self._not_ours()
            if os.fstat(fd).st_nlink != 1:  # killed before it removed its temporary name?
                here = os.fstat(fd)
                for name in os.listdir(self.pfd):
                    there = _lstat(name, self.pfd) if place.lock_tmp.match(name) else None
                    if there is not None and (there.st_ino, there.st_dev) == (here.st_ino,
                                                                              here.st_dev):
                        fs._fs.unlink(name, self.pfd)
                if os.fstat(fd).st_nlink != 1:  # a hard link elsewhere: a file of the user's
                    raise self._not_ours()
            fs._fs.unlink(self.name, self.pfd)  # a stale lock of a killed run (we hold it)
        finally:
            if fd >= 0:
                os.close(fd)

    def _not_ours(self) -> OutputError:
        return OutputError(f"{self.where}: exists and is not a lock file of assistme-study "
                           f"(which keeps its lock there); move it away or choose another "
                           f"output folder")

    def _flock(self, fd: int, place: _Place) -> bool:
        """True: locked (the caller owns ``fd``); False: ``fd`` closed, the name now names
        another file; refused (``fd`` closed) while another run holds it."""
        import fcntl

        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                text = os.pread(fd, 64, 0)
            finally:
                os.close(fd)
            pid = text.split(b"pid ", 1)[1].strip().decode() if _LOCK_TEXT.match(text) \
                else "unknown"
            raise OutputError(f"{place.display} is being written by another assistme-study "
                              f"run (pid {pid})") from None
        here = os.fstat(fd)
        now = _lstat(self.name, self.pfd) if self.file else here
        if now is None or (now.st_ino, now.st_dev) != (here.st_ino, here.st_dev):
            os.close(fd)  # its holder removed it as we opened it: lock the new one
            return False
        return True

    def _lock_the_target(self, place: _Place, pfd: int) -> None:
        fd = place.open_target(pfd)
        if fd is None:
            raise OSError(errno.EACCES, "Permission denied", place.parent)
        self.file = False
        if not self._flock(fd, place):  # pragma: no cover - a folder's inode does not change
            raise OutputError(f"{place.display}: cannot be locked")
        self.fd = fd

    def release(self) -> None:
        if self.fd < 0:
            return
        try:
            if self.file:  # removed while still locked, so no one locks a file on its way out
                here, now = os.fstat(self.fd), _lstat(self.name, self.pfd)
                if now is not None and (now.st_ino, now.st_dev) == (here.st_ino, here.st_dev):
                    with contextlib.suppress(OSError):
                        fs._fs.unlink(self.name, self.pfd)
        finally:
            os.close(self.fd)
            self.fd = -1
