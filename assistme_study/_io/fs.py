"""The file-system primitives of the output folder: one seam every change goes through, and
folders opened by descriptor, never through a link.

:data:`_fs` is the seam: every change :func:`~assistme_study._io.output_dir` makes to the file
system is a call of one of its methods. The other modules reach it as ``fs._fs`` at the time of
the call, so a test that puts another object there (``_io.fs._fs = ...``) sees every step.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import secrets
import shutil
import stat

from ..errors import OutputError

_UMASK = os.umask(0)
os.umask(_UMASK)
_ALPHABET = "abcdefghijklmnopqrstuvwxyz0123456789_"
_TOKEN = 8
_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC
_MAX_OPEN = 256


class _FileSystem:
    """Every change :func:`output_dir` makes to the file system goes through one of these
    methods (names relative to an open folder's descriptor), so that tests can make any step
    fail, or the process "die" there."""

    def mkdir(self, name: str, dir_fd: int, mode: int = 0o777) -> None:
        os.mkdir(name, mode, dir_fd=dir_fd)

    def rename(self, src: str, dst: str, src_dir_fd: int, dst_dir_fd: int) -> None:
        os.rename(src, dst, src_dir_fd=src_dir_fd, dst_dir_fd=dst_dir_fd)

    def unlink(self, name: str, dir_fd: int) -> None:
        os.unlink(name, dir_fd=dir_fd)

    def rmdir(self, name: str, dir_fd: int) -> None:
        os.rmdir(name, dir_fd=dir_fd)

    def write(self, name: str, data: bytes, dir_fd: int) -> None:
        """A new file (never an existing one, never through a link), with the usual mode."""
        fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC,
                     0o600, dir_fd=dir_fd)
        try:
            os.fchmod(fd, 0o666 & ~_UMASK)
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
        finally:
            os.close(fd)

    def rmtree(self, name: str, dir_fd: int) -> None:
        shutil.rmtree(name, dir_fd=dir_fd)


_fs = _FileSystem()


def _token() -> str:
    return "".join(secrets.choice(_ALPHABET) for _ in range(_TOKEN))


def _short(name: str) -> str:
    """``name``, or for a long one a short stand-in (temporary names must fit in 255 bytes)."""
    raw = name.encode("utf-8", "surrogateescape")
    if len(raw) <= 64:
        return name
    head = raw[:32].decode("utf-8", "ignore")
    return f"{head}~{hashlib.sha256(raw).hexdigest()[:12]}"


def _lstat(name: str, dir_fd: int) -> os.stat_result | None:
    try:
        return os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        return None


def _sha256_at(name: str, dir_fd: int) -> str | None:
    """SHA-256 of the regular file ``name`` (never through a link); None if it is not one."""
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=dir_fd)
    except OSError:
        return None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return None
        h = hashlib.sha256()
        while True:
            block = os.read(fd, 1 << 20)
            if not block:
                return h.hexdigest()
            h.update(block)
    finally:
        os.close(fd)



def _lstat_path(path: str) -> os.stat_result | None:
    try:
        return os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None


class _Dirs:
    """Folders below an open target, opened by descriptor and never through a link.

    A descriptor it returns stays open until :meth:`close` (or :meth:`forget`), unless
    ``probe``: then it only looks (the folders do not change meanwhile), remembers the folders
    it found missing, and keeps at most :data:`_MAX_OPEN` open, so a descriptor it returns is
    valid only until its next call."""

    def __init__(self, root_fd: int, display: str, *, probe: bool = False):
        self.root = root_fd
        self.display = display
        self.fds: dict[str, int] = {}
        self.probe = probe
        self.missing: set[str] = set()

    def show(self, rel: str) -> str:
        return os.path.join(self.display, *rel.split("/")) if rel else self.display

    def get(self, rel: str, *, strict: bool = True) -> int | None:
        """The folder ``rel`` ('' is the target), or None when it does not exist. A link or a
        file on the way is an :class:`OutputError` (``strict``) or None."""
        if not rel:
            return self.root
        fd = self.fds.get(rel)
        if fd is not None:
            return fd
        if rel in self.missing:
            return None
        parent, _, name = rel.rpartition("/")
        pfd = self.get(parent, strict=strict)
        st = None if pfd is None else _lstat(name, pfd)
        if st is None:
            if self.probe:
                self.missing.add(rel)
            return None
        if not stat.S_ISDIR(st.st_mode):
            if not strict:
                return None
            if stat.S_ISLNK(st.st_mode):
                raise OutputError(f"{self.show(rel)}: is a symbolic link; outputs are written "
                                  f"only into real folders inside {self.display}: remove the "
                                  f"link or choose another output folder")
            raise OutputError(f"{self.show(rel)}: exists and is not a folder")
        try:
            fd = os.open(name, _DIR_FLAGS, dir_fd=pfd)
        except OSError as exc:
            if not strict:
                return None
            if exc.errno in (errno.ELOOP, errno.ENOTDIR):  # swapped since the check
                raise OutputError(f"{self.show(rel)}: is a symbolic link or not a folder; "
                                  f"outputs are written only into real folders inside "
                                  f"{self.display}") from None
            raise OSError(exc.errno, exc.strerror, self.show(rel)) from None
        if self.probe and len(self.fds) >= _MAX_OPEN:
            self.close()
        self.fds[rel] = fd
        return fd

    def forget(self, rel: str) -> None:
        for key in [k for k in self.fds if k == rel or k.startswith(rel + "/")]:
            with contextlib.suppress(OSError):
                os.close(self.fds.pop(key))

    def close(self) -> None:
        for fd in self.fds.values():
            with contextlib.suppress(OSError):
                os.close(fd)
        self.fds.clear()

