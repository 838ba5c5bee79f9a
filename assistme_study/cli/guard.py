"""The process guard of the command line: a signal or a failure of a standard stream becomes one
line on stderr and an exit code; an AssistmeError one ``error: ...`` line and exit code 2."""

from __future__ import annotations

import functools
import signal
import sys
import warnings

import click

from ..errors import AssistmeError


class _PipeClosed(Exception):
    """stdout's reader went away (``assistme-study analyse ... | head``): not an error."""


class _StdoutFailed(Exception):
    """Writing the standard output failed (a full disk behind ``> file``, a closed stdout):
    not an OSError, so it is never taken for a failure to write the output folder."""

    def __init__(self, exc: OSError):
        super().__init__(exc.strerror or str(exc))
        self.strerror = exc.strerror or str(exc)


class _GuardedStdout:
    """``sys.stdout`` as the command line sees it: a failure to write it (other than a closed
    pipe, which ends the program quietly) is a :class:`_StdoutFailed`."""

    def __init__(self, stream):
        self._stream = stream

    def write(self, text):
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise _StdoutFailed(exc) from None

    def flush(self):
        try:
            return self._stream.flush()
        except BrokenPipeError:
            raise
        except OSError as exc:
            raise _StdoutFailed(exc) from None

    def __getattr__(self, name):
        return getattr(self._stream, name)


class _ClosedStream:
    """Stands in for a standard stream the program was started without (``>&-``): not a
    terminal; writing to it fails as writing to a closed descriptor does."""

    encoding = "utf-8"
    errors = "strict"

    def isatty(self) -> bool:
        return False

    def write(self, text):
        if not isinstance(text, str):
            raise TypeError("write() argument must be str")
        if text:
            import errno

            raise OSError(errno.EBADF, "Bad file descriptor (it was closed)")
        return 0

    def flush(self) -> None:
        pass

    def fileno(self) -> int:
        import io

        raise io.UnsupportedOperation("fileno")


class _DiscardStream(_ClosedStream):
    """Stands in for a closed stderr: what is written there is lost (the exit code stays)."""

    def write(self, text):
        return len(text)


def _one_line(text: str) -> str:
    """A message as one line: a newline or a control character in it (a file name, a label)
    written out as ``visible`` does."""
    from .._text import visible

    return visible(text)


class _Signalled(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised where the program is, so that every clean-up that runs for
    Ctrl-C runs for them too (an output folder's staging is removed, the folder left as it
    was); the program then exits with 128 + the signal's number."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum
        self.line = {signal.SIGTERM: "error: terminated (SIGTERM)",
                     signal.SIGHUP: "error: hung up (SIGHUP)"}.get(signum, "error: interrupted")


def _raise_signalled(signum, frame) -> None:
    for sig in (signal.SIGTERM, signal.SIGHUP):  # once: a second one must not cut clean-up
        signal.signal(sig, signal.SIG_IGN)
    raise _Signalled(signum)


#: ``_io.commit_mark()`` when this command started (set by :func:`_main`).
_MARK = [0]


def _exit_interrupted(exc: BaseException) -> None:
    """Exit 128 + the signal's number when no output folder changed; exit 0 with one warning
    line when the signal came once an output folder's commit had passed its commit point (the
    folder holds the run's complete output: the exit code tells whether DIR changed)."""
    from .. import _io

    line = exc.line if isinstance(exc, _Signalled) else "error: interrupted"
    done = _io.committed_since(_MARK[0])
    if done:
        what = line.removeprefix("error: ")
        click.echo(f"warning: {what} after {_visible_path(done[-1])} was written in full; it "
                   f"holds this run's complete output (what was left to print was not)",
                   err=True)
        sys.exit(0)
    click.echo(line, err=True)
    sys.exit(128 + exc.signum if isinstance(exc, _Signalled) else 130)


def _visible_path(path) -> str:
    """A path as one line of text (a newline or a control character in it shown escaped)."""
    from .._text import visible

    return visible(str(path))


def _handle_errors(fn):
    """Turn AssistmeError into one stderr line and exit 2; print our warnings as one line."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from ..errors import AssistmeWarning

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", AssistmeWarning)
            try:
                if kwargs.get("out") == "":  # '--out ""' would write nowhere, silently
                    from ..errors import ParameterError

                    raise ParameterError("--out must name a folder, got ''")
                result = fn(*args, **kwargs)
            except BrokenPipeError:  # the reader went away (``| head``): quiet, in main();
                raise _PipeClosed from None  # not an OSError, which Click turns into exit 1
            except KeyboardInterrupt as exc:  # before Click's, which prints a blank line
                _exit_interrupted(exc)
            except AssistmeError as exc:  # one line: the run's warnings are moot
                click.echo(_one_line(f"error: {exc}"), err=True)
                sys.exit(2)
            except _StdoutFailed as exc:
                _exit_stdout_failed(exc)
            except OSError as exc:  # an output folder that cannot be written
                where = exc.filename or kwargs.get("out") or "output"
                click.echo(_one_line(f"error: cannot write {where}: {exc.strerror or exc}"),
                           err=True)
                sys.exit(2)
        _flush_warnings(caught)
        try:
            sys.stdout.flush()  # what is left in the buffer: a failure here is stdout's
        except BrokenPipeError:
            raise _PipeClosed from None
        except _StdoutFailed as exc:
            _exit_stdout_failed(exc)
        return result

    return wrapper


def _exit_stdout_failed(exc: _StdoutFailed) -> None:
    """Exit 1 with one line naming the standard output, and whether an output folder was
    written all the same (it was complete before anything was printed)."""
    from .. import _io

    done = _io.committed_since(_MARK[0])
    also = f"; {done[-1]} was written in full" if done else ""
    click.echo(_one_line(f"error: cannot write the standard output: {exc.strerror}{also}"),
               err=True)
    _quiet_stdout()
    sys.exit(1)


def _flush_warnings(caught) -> None:
    for w in caught:
        click.echo(_one_line(f"warning: {w.message}"), err=True)


def _hold_closed_descriptors() -> None:
    """Put /dev/null on descriptors 1 and 2 when the program was started with them closed, so
    that no file it opens later gets one of them (and C code printing there cannot write into
    an output)."""
    import errno
    import os

    for fd in (1, 2):
        try:
            os.fstat(fd)
        except OSError as exc:
            if exc.errno != errno.EBADF:
                continue
            try:
                new = os.open(os.devnull, os.O_WRONLY)
            except OSError:
                continue
            if new != fd:
                os.dup2(new, fd)
                os.close(new)


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush does not fail again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass

