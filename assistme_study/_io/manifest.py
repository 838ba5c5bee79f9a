"""The manifest of an output folder: the files of the last run with their SHA-256, or the
journal of an unfinished commit; read, validated (never believed when malformed) and written
atomically."""

from __future__ import annotations

import contextlib
import json
import os
import re
import stat

from ..errors import OutputError
from . import fs
from .fs import _lstat, _token

#: Name of the manifest that :func:`output_dir` writes into every folder it fills. It lists
#: the files of the last run with the SHA-256 of their bytes, so that the next run replaces or
#: removes exactly those (and never a file this program did not write).
MANIFEST = ".assistme-study-outputs.json"
_FORMAT = "assistme_study.outputs"
_VERSION = 2
#: Names of ours inside a target: staging folders, temporary manifests, kept earlier bytes.
_INSIDE = re.compile(r"^\.assistme-study\.(tmp|bak)-[a-z0-9_]{8}$")
_RESERVED = (MANIFEST, ".assistme-study.")
_HEX64 = re.compile(r"^[0-9a-f]{64}$")
_KIND = re.compile(r"^[a-z][a-z0-9_-]{0,63}$")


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
            fs._fs.unlink(MANIFEST, tfd)
        return
    tmp = f".assistme-study.tmp-{_token()}"
    try:
        fs._fs.write(tmp, text.encode("utf-8"), tfd)
        fs._fs.rename(tmp, MANIFEST, tfd, tfd)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            fs._fs.unlink(tmp, tfd)
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise OSError(exc.errno, exc.strerror, os.path.join(display, MANIFEST)) from None
        raise
