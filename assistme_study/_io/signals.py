"""Signals held while an output folder changes, and the commits this process has made."""

from __future__ import annotations

import contextlib
import os
import signal
import threading

from ..errors import OutputError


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

