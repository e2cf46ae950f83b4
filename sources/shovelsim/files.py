"""Writes that cannot lose a user's data (docs/architecture.md, "What the tools promise").

- A file is written under a temporary name beside it and renamed over the old one only once complete
  (:func:`replacing`, :func:`write_text`): a full disk, a size limit or a signal leaves the old file as it was.
- A folder that a command writes whole (a run's) is claimed first (:func:`claim_folder`): it must be absent,
  empty, or an earlier output of the same command (its marker file says so); anything else is refused before
  any work. A symbolic link to a folder is followed, and the link kept.
- A finished staging folder takes the old folder's place in two renames (:func:`swap_in`); if that fails, the
  message says where the finished results are.
- A folder that several processes could write at once (a campaign's) is locked (:class:`FolderLock`).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import tempfile
from pathlib import Path

from shovelsim.errors import ShovelsimError

MARKER = ".shovelsim.json"  # in a folder shovelsim wrote whole: {"kind": ..., ...}
LOCK = ".shovelsim.lock"


class OutputError(ShovelsimError, OSError):
    """An output that cannot be written safely: one line naming the path and what to do."""


def reason(err: OSError) -> str:
    """An OSError's reason in words ("File too large"), without the errno's number."""
    if err.strerror:
        return err.strerror
    return os.strerror(err.errno) if err.errno else str(err)


@contextlib.contextmanager
def replacing(path: Path):
    """Yields a temporary path beside ``path``; once the block has written it without an error it replaces
    ``path`` (os.replace), else it is removed and ``path`` stays as it was."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        descriptor, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as err:
        raise OutputError(f"{path}: cannot be written ({reason(err)})") from err
    os.close(descriptor)
    temporary = Path(name)
    try:
        yield temporary
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    except OSError as err:
        raise OutputError(f"{path}: cannot be written ({reason(err)}); any earlier {path.name} is as it was") from err
    finally:
        temporary.unlink(missing_ok=True)


def write_text(path: Path, text: str) -> Path:
    """``text`` into ``path``, atomically (see :func:`replacing`)."""
    with replacing(path) as temporary:
        temporary.write_text(text, encoding="utf-8")
    return Path(path)


def _marker(folder: Path) -> dict | None:
    try:
        doc = json.loads((folder / MARKER).read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def output_folder(folder: Path) -> tuple[Path, list[str]]:
    """The real folder ``folder`` names (a symbolic link followed) and its entries ([] when absent): OutputError for
    a loop of links, a file, a folder that cannot be read."""
    folder = Path(folder)
    try:
        os.stat(folder)
    except FileNotFoundError:
        pass  # absent, or a link to a folder still to make
    except OSError as err:  # a loop of links, a path through a file, no permission
        raise OutputError(f"--out {folder}: cannot be used ({reason(err)})") from err
    real = Path(os.path.realpath(folder))
    if real.exists() and not real.is_dir():
        raise OutputError(f"--out {folder}: exists and is not a folder")
    try:
        return real, sorted(p.name for p in real.iterdir()) if real.is_dir() else []
    except OSError as err:
        raise OutputError(f"--out {folder}: cannot be read ({reason(err)})") from err


def foreign_files(folder: Path, names: list[str], what: str) -> OutputError:
    """The error for a folder holding files that are not ``what``'s: a few of them named."""
    return OutputError(f"--out {folder}: holds files that are not {what} ({', '.join(names[:3])}"
                       f"{', ...' if len(names) > 3 else ''}): choose an empty or new folder")


def claim_folder(folder: Path, kind: str, legacy: set[str] = frozenset()) -> Path:
    """The real folder to write ``kind``'s output into, checked before any work: ``folder`` (or the folder a
    symbolic link names) is absent, empty, marked as ``kind``'s output, or holds only ``legacy`` files (what
    an earlier version wrote without a marker). OutputError otherwise, naming a file that would be lost."""
    real, entries = output_folder(folder)
    marker = _marker(real) if entries else None
    ours = marker is not None and marker.get("kind") == kind
    foreign = [name for name in entries if name not in legacy and name != MARKER]
    if foreign and not ours:
        raise foreign_files(Path(folder), foreign, f"a shovelsim {kind}'s")
    return real


def mark(folder: Path, kind: str, **info) -> None:
    """Mark ``folder`` as ``kind``'s output (see :func:`claim_folder`)."""
    write_text(Path(folder) / MARKER, json.dumps({"kind": kind, **info}) + "\n")


def staging_beside(real: Path, shown: Path) -> Path:
    """A fresh hidden folder beside ``real`` to build the output in (``shown``: the path the user gave)."""
    try:
        real.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{real.name}.", suffix=".partial", dir=real.parent))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(staging, 0o777 & ~umask)  # a folder as mkdir makes it, not mkdtemp's private one
        return staging
    except OSError as err:
        raise OutputError(f"--out {shown}: cannot be written ({reason(err)})") from err


def swap_in(staging: Path, real: Path, shown: Path) -> None:
    """The finished ``staging`` folder in place of ``real`` (the old one removed once the new one is there).
    If a rename fails, OutputError says where the finished results are (staging is kept)."""
    old = None
    try:
        if real.exists():
            old = real.with_name(f".{real.name}.old-{os.getpid()}")
            real.rename(old)
        staging.rename(real)
    except OSError as err:
        if old is not None and not real.exists():
            with contextlib.suppress(OSError):
                old.rename(real)
        raise OutputError(f"--out {shown}: the finished results could not be put there ({reason(err)}); they are "
                          f"in {staging}") from err
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


class FolderLock:
    """An exclusive lock on a folder for as long as the ``with`` block runs (flock on its LOCK file): a second
    process asking for it gets OutputError at once. The lock goes with the process, however it ends."""

    def __init__(self, folder: Path, what: str):
        self.folder, self.what, self.file = Path(folder), what, None

    def __enter__(self):
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            self.file = open(self.folder / LOCK, "a+")
        except OSError as err:
            raise OutputError(f"{self.folder}: cannot be written ({reason(err)})") from err
        try:
            fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            self.file.seek(0)
            holder = self.file.read().strip() or "another process"
            self.file.close()
            if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise OutputError(f"{self.folder}: {self.what} is already running in it ({holder}); wait for it "
                                  "or choose another --out") from err
            raise OutputError(f"{self.folder}: cannot be locked ({reason(err)})") from err
        self.file.seek(0)
        self.file.truncate()
        self.file.write(f"pid {os.getpid()}\n")
        self.file.flush()
        return self

    def __exit__(self, *exc):
        self.file.close()  # releases the lock
        return False
