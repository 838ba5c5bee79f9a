r"""Atomic output: one file (temporary file + rename) or one run's folder (:func:`output_dir`).

The output folder is a small state machine, driven only by :func:`output_dir`:

``absent`` or ``settled``
    The folder does not exist, or it holds one complete run: the files its manifest
    (:data:`MANIFEST`) lists, each with the SHA-256 of the bytes this program wrote, beside any
    files of the user's.
``committing``
    A run is moving its files in. The manifest is then the journal of the commit: the earlier
    manifest's text, the new files with their SHA-256, what is replaced, what is removed, the
    folders made, where the earlier bytes are kept (``.assistme-study.bak-*`` inside the
    target) and where the new ones wait (the staging folder). Whoever next opens the folder --
    the same run on a failure, or the next run after a crash or ``SIGKILL`` -- rolls the
    commit back from the journal (every step of which may be repeated), so the folder is
    ``settled`` again and holds the earlier run exactly, its manifest byte for byte. The commit
    point, after which the new run stands, is the atomic replacement (``rename``) of the
    journal by the new run's manifest; what is left then (the earlier bytes, empty folders) is
    removed.

Rules that hold in every state:

* Nothing is written, renamed or removed through a symbolic link: every folder below the
  target is opened with ``O_NOFOLLOW`` relative to its parent's descriptor, a run that would
  write into a linked (or non-folder) subfolder is refused, and a removal is an ``unlink`` of
  a regular file inside the target. (The target itself may be a link to a folder: it is
  resolved once, when the run starts.)
* A file is replaced or removed only when the manifest lists it *and* its bytes still have
  the SHA-256 recorded there; any other file with an output's name is refused (one line naming
  it), never overwritten. A manifest that does not parse, has no ``kind`` or holds a malformed
  entry is refused, never believed.
* One run per folder: an advisory lock (``fcntl.flock``) on ``.NAME.lock`` beside the target is
  held from the start of :func:`output_dir` to the end of its commit; a second run is refused
  naming the first one's pid. The lock file is made whole under a temporary name and
  hard-linked into place; an existing ``.NAME.lock`` is taken over only when it is a stale
  lock of ours (that text, one link, unlocked), never written to otherwise. Staging
  folders (``.NAME.tmp-*`` beside the target, marked ours by :data:`_STAGE_MARK` inside,
  or ``.assistme-study.tmp-*`` inside it) and kept earlier bytes (``.assistme-study.bak-*``)
  left by a killed run are removed by the next run that gets the lock; a folder named like
  a staging folder beside the target without the mark is the user's, kept.

Not covered: another program that writes into the folder without taking the lock, at the same
time as a run; a power failure (nothing is ``fsync``-ed: the guarantees are those of a crashed
or killed *process*); someone who can write the manifest and knows the exact bytes of a file
inside the folder (a listed file whose checksum matches is taken for an output).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import secrets
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

from .errors import OutputError

__all__ = ["atomic_path", "write_text", "write_csv", "write_csvs", "save_png", "output_dir",
           "tidy_output_dir", "MANIFEST", "read_input"]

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


# --------------------------------------------------------------------------------------------
# input files: read whole, up to a limit
# --------------------------------------------------------------------------------------------
def _size(n: int) -> str:
    return f"{n / 2**20:,.0f} MiB" if n >= 10 * 2**20 else f"{n:,} bytes"


def read_input(path: str | os.PathLike, limit: int, what: str, advice: str = "") -> bytes:
    r"""The bytes of the input file ``path``, or a :class:`~assistme_study.errors.DataError`
    when it holds more than ``limit`` bytes: before reading a regular file (by its size), as
    soon as reading passes the limit otherwise (a pipe); a device (``/dev/zero``) is
    refused before reading.
    ``what`` names the kind of file in the message ("trial file", "circuit file");
    ``advice`` ends the message about a file over the limit with what to do about it, which
    depends on the kind of file (trials can be split into several files, a circuit cannot).

    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "t.csv")
    >>> with open(p, "w") as fh:
    ...     _ = fh.write("participant,condition\n")
    >>> read_input(p, 1024, "trial file")
    b'participant,condition\n'
    """
    from .errors import DataError

    name = os.fspath(path)
    try:
        fd = os.open(name, os.O_RDONLY | os.O_CLOEXEC)
    except OSError as exc:
        raise DataError(f"{name}: cannot read: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise DataError(f"{name}: is a directory, not a data file")
        if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode):
            raise DataError(f"{name}: is a device, not a data file")
        if stat.S_ISREG(st.st_mode) and st.st_size > limit:
            raise DataError(f"{name}: {_size(st.st_size)}, more than the {_size(limit)} a "
                            f"{what} may have" + (f"; {advice}" if advice else ""))
        parts, got = [], 0
        while True:
            try:
                block = os.read(fd, min(1 << 20, limit + 1 - got))
            except OSError as exc:
                raise DataError(f"{name}: cannot read: {exc.strerror or exc}") from None
            if not block:
                return b"".join(parts)
            parts.append(block)
            got += len(block)
            if got > limit:
                raise DataError(f"{name}: more than the {_size(limit)} a {what} may have (a "
                                f"device or a stream without an end?)")
    finally:
        os.close(fd)


# --------------------------------------------------------------------------------------------
# the output folder
# --------------------------------------------------------------------------------------------
#: Name of the manifest that :func:`output_dir` writes into every folder it fills. It lists
#: the files of the last run with the SHA-256 of their bytes, so that the next run replaces or
#: removes exactly those (and never a file this program did not write).
MANIFEST = ".assistme-study-outputs.json"
_FORMAT = "assistme_study.outputs"
_VERSION = 2
_ALPHABET = "abcdefghijklmnopqrstuvwxyz0123456789_"
_TOKEN = 8
#: Names of ours inside a target: staging folders, temporary manifests, kept earlier bytes.
_INSIDE = re.compile(r"^\.assistme-study\.(tmp|bak)-[a-z0-9_]{8}$")
_RESERVED = (MANIFEST, ".assistme-study.")
#: The mark inside a staging folder beside the target (removed as it becomes the target): a
#: folder named like a leftover stage without it (a folder of the user's, a run's output
#: written there) is never removed.
_STAGE_MARK = ".assistme-study.stage"
_STAGE_TEXT = b"assistme-study staging folder; removed by the next run if left here\n"
_HEX64 = re.compile(r"^[0-9a-f]{64}$")
_KIND = re.compile(r"^[a-z][a-z0-9_-]{0,63}$")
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


def _safe_rel(rel) -> bool:
    """A relative path of files below a folder: no empty, '.' or '..' part, not absolute."""
    if not isinstance(rel, str) or not rel or "\0" in rel or "\\" in rel:
        return False
    if "/." not in "/" + rel and "//" not in rel and rel[0] != "/" and rel[-1] != "/":
        return True  # the common case, in one pass (a manifest may list millions)
    parts = rel.split("/")
    return not os.path.isabs(rel) and all(p not in ("", ".", "..") for p in parts)


def _reserved(rel: str) -> bool:
    if rel[0] != ".":
        return False
    top = rel.split("/", 1)[0]
    return top == MANIFEST or top.startswith(_RESERVED[1])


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


# -- the manifest ----------------------------------------------------------------------------
class _Manifest:
    """A parsed, validated manifest: ``kind``, ``files`` (rel -> sha256), the raw text, and
    the journal of an unfinished commit (``None`` when settled)."""

    def __init__(self, kind: str, files: dict[str, str], raw: str, journal: dict | None):
        self.kind, self.files, self.raw, self.journal = kind, files, raw, journal


def _manifest_doc(kind: str, files: dict[str, str], journal: dict | None = None) -> str:
    doc = {"format": _FORMAT, "version": _VERSION, "written_by": "assistme_study",
           "kind": kind, "files": dict(sorted(files.items()))}
    if journal is not None:
        doc["state"] = "committing"
        doc["commit"] = journal
    return json.dumps(doc, indent=1) + "\n"


def _bad_manifest(display: str, why: str) -> OutputError:
    return OutputError(f"{os.path.join(display, MANIFEST)}: not a valid manifest ({why}): the "
                       f"earlier outputs in {display} cannot be told from other files; remove "
                       f"the manifest (and the files it lists) or choose another output folder")


#: Any part of a listed path that is not a plain name below the folder, or one of our names
#: at its top (one search over all the paths, one per line: a manifest may list millions).
_BAD_PATHS = re.compile(r"(?:^|/)\.\.?(?:/|$)|^/|//|/$|^$|[\\\0]"
                        r"|^\.assistme-study(?:-outputs\.json(?:/|$)|\.)", re.M)


def _files_of(doc_files, display: str, where: str) -> dict[str, str]:
    if not isinstance(doc_files, dict):
        raise _bad_manifest(display, f"'{where}' is not a mapping of file -> sha256")
    rels = "\n".join(doc_files)
    digests = list(doc_files.values())
    fast = (rels.count("\n") == max(len(doc_files) - 1, 0) and not _BAD_PATHS.search(rels)
            and set(map(type, digests)) <= {str}
            and all(map(_HEX64.match, digests)))  # the common case, at C speed
    if fast:
        return doc_files
    for rel, digest in doc_files.items():
        if not _safe_rel(rel) or _reserved(rel):
            raise _bad_manifest(display, f"'{where}' lists {str(rel)[:80]!r}, not a file "
                                         f"inside the folder")
        if not isinstance(digest, str) or not _HEX64.match(digest):
            raise _bad_manifest(display, f"'{where}' gives {str(rel)[:80]!r} no sha256")
    return doc_files


def _check_journal(c, display: str) -> dict:
    if not isinstance(c, dict):
        raise _bad_manifest(display, "'commit' is not a table")
    new = _files_of(c.get("files"), display, "commit.files")
    for key in ("replace", "remove", "dirs"):
        v = c.get(key)
        if not isinstance(v, list) or not all(_safe_rel(x) for x in v):
            raise _bad_manifest(display, f"'commit.{key}' is not a list of files")
    if not all(x in new for x in c["replace"]):
        raise _bad_manifest(display, "the commit replaces a file it does not write")
    backup, where, name = c.get("backup"), c.get("stage_in"), c.get("stage")
    if not (isinstance(backup, str) and _INSIDE.match(backup) and ".bak-" in backup):
        raise _bad_manifest(display, "'commit.backup' is not a folder of ours")
    if where not in ("target", "parent") or not isinstance(name, str) or "/" in name \
            or not re.search(r"\.tmp-[a-z0-9_]{8}$", name):
        raise _bad_manifest(display, "'commit.stage' is not a folder of ours")
    if c.get("old") is not None and not isinstance(c["old"], str):
        raise _bad_manifest(display, "'commit.old' is not text")
    return {**c, "files": new}


def _read_manifest(tfd: int, display: str, memo: dict | None = None) -> _Manifest | None:
    """The target's manifest, None if there is none; an :class:`OutputError` if it cannot be
    believed (not a regular file, not JSON, another format, a malformed entry). ``memo``
    keeps what one run read: the same file (device, inode, size, times) is parsed once."""
    st = _lstat(MANIFEST, tfd)
    if st is None:
        return None
    if not stat.S_ISREG(st.st_mode):
        raise OutputError(f"{os.path.join(display, MANIFEST)}: is not a regular file (a folder "
                          f"or a link): remove it or choose another output folder")
    key = (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    if memo is not None and key in memo:
        return memo[key]
    m = _parse_manifest(tfd, display)
    if memo is not None:
        memo.clear()
        memo[key] = m
    return m


def _parse_manifest(tfd: int, display: str) -> _Manifest:
    try:
        fd = os.open(MANIFEST, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC, dir_fd=tfd)
        with open(fd, "rb") as fh:
            raw = fh.read().decode("utf-8")
        doc = json.loads(raw)
    except UnicodeDecodeError:
        raise _bad_manifest(display, "not UTF-8 text") from None
    except RecursionError:
        raise _bad_manifest(display, "nested too deeply") from None
    except ValueError as exc:
        raise _bad_manifest(display, f"not JSON: {str(exc)[:80]}") from None
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, os.path.join(display, MANIFEST)) from None
    if not isinstance(doc, dict):
        raise _bad_manifest(display, "not a JSON object")
    if doc.get("format") != _FORMAT or doc.get("version") != _VERSION:
        if doc.get("written_by") == "assistme_study" and "version" not in doc:
            raise OutputError(
                f"{os.path.join(display, MANIFEST)}: written by an earlier version of "
                f"assistme-study, without checksums, so the files it lists cannot be told "
                f"from other files: remove them and the manifest, or choose another output "
                f"folder")
        raise _bad_manifest(display, f"format {doc.get('format')!r} version "
                                     f"{doc.get('version')!r}, expected {_FORMAT!r} version "
                                     f"{_VERSION}")
    kind = doc.get("kind")
    if not isinstance(kind, str) or not _KIND.match(kind):
        raise _bad_manifest(display, "no 'kind' naming the command that wrote it")
    files = _files_of(doc.get("files"), display, "files")
    journal = None
    if "state" in doc or "commit" in doc:
        if doc.get("state") != "committing":
            raise _bad_manifest(display, f"unknown state {doc.get('state')!r}")
        journal = _check_journal(doc.get("commit"), display)
    return _Manifest(kind, files, raw, journal)


def _write_manifest(tfd: int, text: str | None, display: str) -> None:
    """Replace the manifest atomically by ``text`` (None: remove it)."""
    if text is None:
        with contextlib.suppress(FileNotFoundError):
            _fs.unlink(MANIFEST, tfd)
        return
    tmp = f".assistme-study.tmp-{_token()}"
    try:
        _fs.write(tmp, text.encode("utf-8"), tfd)
        _fs.rename(tmp, MANIFEST, tfd, tfd)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            _fs.unlink(tmp, tfd)
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise OSError(exc.errno, exc.strerror, os.path.join(display, MANIFEST)) from None
        raise


# -- where a run writes ------------------------------------------------------------------------
class _Place:
    """The target as shown to the user (``display``), the real folder it names (``real``), its
    parent and name, and the short name that temporary names are made of."""

    def __init__(self, target):
        display = os.path.abspath(os.fspath(target))
        st = _lstat_path(display)
        if st is not None and stat.S_ISLNK(st.st_mode):
            real = os.path.realpath(display)
            rst = _lstat_path(real)
            if rst is None or not stat.S_ISDIR(rst.st_mode):
                raise OutputError(f"{display}: is a symbolic link to "
                                  f"{'nothing' if rst is None else 'something not a folder'}")
        elif st is not None and not stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{display}: exists and is not a folder")
        else:
            real = os.path.join(os.path.realpath(os.path.dirname(display)),
                                os.path.basename(display))
        self.display, self.real = display, real
        self.parent, self.name = os.path.dirname(real), os.path.basename(real)
        if not self.name:
            raise OutputError(f"{display}: choose a folder below the root folder")
        short = _short(self.name)
        self.lock_name = f".{short}.lock"
        self.lock_tmp = re.compile(rf"^{re.escape(self.lock_name)}-tmp-[a-z0-9_]{{{_TOKEN}}}$")
        self.stage_prefix = f".{short}.tmp-"
        self.leftover = re.compile(rf"^{re.escape(self.stage_prefix)}[a-z0-9_]{{{_TOKEN}}}$")

    def open_parent(self) -> int:
        return os.open(self.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)

    def open_target(self, pfd: int) -> int | None:
        """The target's descriptor (a link only when the user named one), None if absent."""
        st = _lstat(self.name, pfd)
        if st is None:
            return None
        if not stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{self.display}: exists and is not a folder")
        return os.open(self.name, _DIR_FLAGS, dir_fd=pfd)


def _lstat_path(path: str) -> os.stat_result | None:
    try:
        return os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):
        return None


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
            _fs.write(tmp, f"assistme-study lock: pid {os.getpid()}\n".encode(), self.pfd)
        except OSError as exc:
            with contextlib.suppress(OSError):
                if _lstat(tmp, self.pfd) is not None:
                    _fs.unlink(tmp, self.pfd)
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
                    _fs.unlink(tmp, self.pfd)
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
                _fs.unlink(self.name, self.pfd)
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
                        _fs.unlink(name, self.pfd)
                if os.fstat(fd).st_nlink != 1:  # a hard link elsewhere: a file of the user's
                    raise self._not_ours()
            _fs.unlink(self.name, self.pfd)  # a stale lock of a killed run (we hold it)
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
                        _fs.unlink(self.name, self.pfd)
        finally:
            os.close(self.fd)
            self.fd = -1


class _HeldSignal(BaseException):
    """A signal came while a commit was under way, before its commit point: the commit is
    rolled back, then the signal acts (:class:`_signals_deferred`)."""


#: Targets whose commit passed its commit point in this process, in order (the command line
#: tells from it whether a signal that stopped a run came before or after DIR changed).
_COMMITS: list[str] = []


def commit_mark() -> int:
    """A mark for :func:`committed_since` (the number of commits this process has made)."""
    return len(_COMMITS)


def committed_since(mark: int) -> list[str]:
    """The targets (as the user named them) committed since :func:`commit_mark` gave
    ``mark``."""
    return list(_COMMITS[mark:])


class _signals_deferred:
    """Hold SIGINT, SIGTERM and SIGHUP while the folder changes; each acts right after, as
    its handler would have (a signal of the default action is sent again then).

    :meth:`check`, called just before the commit point, turns a signal held so far into a
    rollback: the folder is left as it was, then the signal acts. One that comes after the
    commit point acts once the commit is finished (the folder holds the new run; the command
    line says so, from :func:`committed_since`). A signal whose handler is ``SIG_IGN`` (or not
    set from Python) is left alone.

    Done with Python-level handlers, not a signal mask: in a process with threads a signal
    can be taken by another thread, and its Python handler still runs in the main thread at
    any point. (Outside the main thread Python cannot change handlers: nothing is held.)"""

    def __enter__(self):
        self.got: list[int] = []
        self.saved: dict = {}
        if threading.current_thread() is not threading.main_thread():
            return self
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            with contextlib.suppress(ValueError, OSError):
                old = signal.getsignal(sig)
                if callable(old) or old == signal.SIG_DFL:
                    self.saved[sig] = signal.signal(sig, self._hold)
        return self

    def _hold(self, signum, frame) -> None:
        self.got.append(signum)

    def check(self) -> None:
        """Before the commit point: a signal held so far stops the commit (rolled back)."""
        if self.got:
            raise _HeldSignal(self.got[0])

    def __exit__(self, exc_type, exc, tb) -> None:
        for sig, old in self.saved.items():
            signal.signal(sig, old)
        if not self.got:
            return
        old = self.saved.get(self.got[0])
        if callable(old):
            old(self.got[0], None)  # raises KeyboardInterrupt, or the command line's error
        elif old == signal.SIG_DFL:
            os.kill(os.getpid(), self.got[0])
        if exc_type is _HeldSignal:  # a handler that returned: the run did not commit
            raise OutputError(f"signal {self.got[0]} came while the output folder was being "
                              f"written; it was left as it was") from None


# -- recovery and leftovers --------------------------------------------------------------------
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
                _fs.unlink(leaf, fd)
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
                _fs.unlink(leaf, fd)
            _fs.rename(str(i), leaf, bfd, fd)
        for rel in reversed(journal["dirs"]):  # folders the commit made, if empty again
            parent, _, leaf = rel.rpartition("/")
            fd = dirs.get(parent, strict=False)
            dirs.forget(rel)
            if fd is not None:
                with contextlib.suppress(OSError):
                    _fs.rmdir(leaf, fd)
        _write_manifest(tfd, journal.get("old"), place.display)
    finally:
        dirs.close()
    _remove_ours(tfd, journal["backup"])
    if journal["stage_in"] == "parent":  # only a stage of ours, marked
        if place.leftover.match(journal["stage"]) and _is_our_stage(pfd, journal["stage"]):
            _remove_ours(pfd, journal["stage"])
    elif _INSIDE.match(journal["stage"]):
        _remove_ours(tfd, journal["stage"])


def _remove_ours(dir_fd: int, name: str) -> None:
    st = _lstat(name, dir_fd)
    if st is None or st.st_uid != os.geteuid():
        return
    with contextlib.suppress(OSError):
        if stat.S_ISDIR(st.st_mode):
            _fs.rmtree(name, dir_fd)
        else:
            _fs.unlink(name, dir_fd)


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
                _fs.unlink(_STAGE_MARK, tfd)
        finally:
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
            _fs.rmdir(name, pfd)  # only if empty (a run killed before it marked it)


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
                _fs.unlink(name, pfd)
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


# -- staging ---------------------------------------------------------------------------------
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
                _fs.mkdir(self.name, self.dir_fd, 0o700)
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
                    _fs.write(_STAGE_MARK, _STAGE_TEXT, sfd)
                finally:
                    os.close(sfd)
            except BaseException as exc:
                with contextlib.suppress(OSError):
                    _fs.rmtree(self.name, self.dir_fd)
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


# -- the commit ----------------------------------------------------------------------------------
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
        _fs.write(MANIFEST, _manifest_doc(kind, files).encode("utf-8"), sfd)
    finally:
        os.close(sfd)
    os.chmod(stage.name, 0o777 & ~_UMASK, dir_fd=pfd)  # a folder of ours (0700 until now)
    with _signals_deferred() as held:
        held.check()
        try:
            _fs.rename(stage.name, place.name, pfd, pfd)  # the commit point
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, place.display) from None
        _COMMITS.append(place.display)
        _remove_stage_mark(pfd, place.name)  # (if killed first: by the next run's tidying)


def _commit_in_place(place: _Place, pfd: int, tfd: int, stage: _Stage, kind: str,
                     files: dict[str, str], inputs, memo: dict | None = None) -> None:
    """Move the staged files into an existing target under a journal (see the module notes)."""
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

    _fs.mkdir(journal["backup"], tfd, 0o700)
    bfd = dirs.get(journal["backup"])
    for i, rel in enumerate(journal["replace"] + journal["remove"]):
        parent, _, leaf = rel.rpartition("/")
        try:
            _fs.rename(leaf, str(i), dirs.get(parent), bfd)
        except OSError as exc:
            raise fail(exc, rel) from None
    for rel in journal["dirs"]:
        parent, _, leaf = rel.rpartition("/")
        try:
            _fs.mkdir(leaf, dirs.get(parent))
        except OSError as exc:
            raise fail(exc, rel) from None
    sdirs = _Dirs(os.open(stage.name, _DIR_FLAGS, dir_fd=stage.dir_fd), stage.path)
    try:
        for rel in sorted(journal["files"]):
            parent, _, leaf = rel.rpartition("/")
            try:
                _fs.rename(leaf, leaf, sdirs.get(parent), dirs.get(parent))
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
                _fs.rmdir(leaf, fd)
            except OSError:
                break
            folder = parent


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
    in ``target``, not the temporary one. See the module's notes for the whole state machine
    and for what is not covered.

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
    kind = "output" if kind is None else kind
    if not isinstance(kind, str) or not _KIND.match(kind):
        from .errors import ParameterError

        raise ParameterError(f"kind must be a short lower-case name, got {kind!r}")
    inputs = [p for p in inputs if isinstance(p, str | os.PathLike)]
    place = _Place(target)
    created = []  # ancestors this call creates, removed again on failure
    p = place.parent
    while not os.path.lexists(p):
        created.append(p)
        p = os.path.dirname(p)
    os.makedirs(place.parent, exist_ok=True)
    pfd = lock = stage = None
    committed = False
    try:
        pfd = place.open_parent()
        lock = _Lock(place, pfd)
        memo: dict = {}  # the manifest, read once unless it changes
        _tidy(place, pfd, memo)
        tfd = place.open_target(pfd)
        try:
            if tfd is not None:
                old = _read_manifest(tfd, place.display, memo)
                if old is not None and old.kind != kind:
                    raise OutputError(f"{place.display}: holds the output of '{old.kind}' (see "
                                      f"its {MANIFEST}); write the {kind} output to another "
                                      f"folder")
            stage = _Stage(place, pfd, tfd)
        finally:
            if tfd is not None:
                os.close(tfd)
        try:
            yield Path(stage.path)
        except OSError as exc:
            raise _rename_error(exc, stage.path, place.display) from None
        files = stage.scan(place.display)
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
        committed = True
    finally:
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
                if not committed:
                    for p in created:
                        with contextlib.suppress(OSError):
                            os.rmdir(p)
