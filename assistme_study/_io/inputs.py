"""Input files read whole, up to a limit (a device or an endless stream is refused)."""

from __future__ import annotations

import os
import stat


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
    from ..errors import DataError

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
