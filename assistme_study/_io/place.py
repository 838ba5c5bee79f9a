"""Where a run writes: the target as the user named it, the real folder, its parent, and the
names of the lock and the staging folders made from it."""

from __future__ import annotations

import os
import re
import stat

from ..errors import OutputError
from .fs import _DIR_FLAGS, _TOKEN, _lstat, _lstat_path, _short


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
