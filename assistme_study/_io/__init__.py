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

The package, bottom up: :mod:`.fs` (the seam ``_fs`` every change goes through, folders by
descriptor), :mod:`.atomic` (one file), :mod:`.inputs` (reading an input whole, up to a limit),
:mod:`.manifest`, :mod:`.place` (where a run writes), :mod:`.lock`, :mod:`.signals`,
:mod:`.stage`, :mod:`.journal` (the commit and its rollback), :mod:`.recovery` (tidying) and
:mod:`.output` (:func:`output_dir`). A test that replaces a private step patches it in the module
that calls it (``_io.fs._fs``; ``_io.fs._lstat`` as :class:`~.fs._Dirs` sees it;
``_io.journal._rollback``): those are not re-exported here, so that a patch of the package's name
cannot silently miss.
"""

from __future__ import annotations

from .atomic import atomic_path, save_png, write_csv, write_csvs, write_text
from .fs import _FileSystem as _FileSystem
from .inputs import read_input
from .manifest import MANIFEST
from .output import output_dir
from .recovery import tidy_output_dir
from .signals import commit_mark as commit_mark
from .signals import committed_since as committed_since
from .stage import _STAGE_TEXT as _STAGE_TEXT

__all__ = ["atomic_path", "write_text", "write_csv", "write_csvs", "save_png", "output_dir",
           "tidy_output_dir", "MANIFEST", "read_input"]
