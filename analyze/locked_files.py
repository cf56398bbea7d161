"""Files written whole or not at all, by any number of writers at once: the replays and
reports here, and ``simulate``'s recordings and sweep indexes (``simulate`` may use the
analysis side's plain helpers; ``analyze`` never imports ``simulate``).

A file is written under a temporary name beside its target, ``.NAME.PID-RANDOM.tmp``, and
renamed over the target when complete: the target holds the previous file or a finished
one, never a torso. Its writer holds an exclusive ``flock`` on the temporary for as long as
it writes, so a temporary nobody holds locked was left by a killed writer, and the next
writer of the same target removes it. The lock, not the PID in the name, tells live from
stale: a PID says nothing of a writer in another PID namespace (containers sharing a
volume), nor once the PID is reused; the kernel drops the lock when its holder dies, however
it dies. The random part keeps apart writers that share a PID (PID 1 of two containers).
(On NFS, Linux maps ``flock`` to byte-range locks, which the server arbitrates.)

A folder written whole (``simulate study``'s) is built the same way: a temporary folder
``.NAME.RANDOM.tmp`` beside the target, renamed into place when complete, and locked by an
``flock`` on the file ``.lock`` inside it, which its writer holds until it is done.
"""

from __future__ import annotations

import errno
import fcntl
import glob
import os
import secrets
import shutil
import stat
import tempfile
from pathlib import Path

ATTEMPTS = 10  # creating a temporary races only with a clean-up that got there first
FOLDER_LOCK = ".lock"  # the file in a temporary folder that its writer holds locked


class LockedTemporary:
    """A new temporary file beside ``target``, locked by this process until ``commit`` renames
    it over the target or ``discard`` removes it (either also closes it). ``file`` is open for
    writing; a writer that opens ``path`` itself (e.g. a library's file sink) must truncate it
    in place rather than replace it, so that the lock stays on the file it writes."""

    def __init__(self, target: str | Path):
        self.target = Path(target)
        self.path, descriptor = _create_locked(self.target)
        self.file = os.fdopen(descriptor, "wb")

    def commit(self, target: str | Path | None = None) -> None:
        """Move the complete file to ``target`` (default: the one it was created for)."""
        self.file.flush()
        os.replace(self.path, target or self.target)  # still locked: no clean-up can take it meanwhile
        self.file.close()

    def discard(self) -> None:
        self.path.unlink(missing_ok=True)
        try:
            self.file.close()
        except OSError:  # its last buffered bytes could not be written either (a full disk)
            pass

    def __enter__(self) -> LockedTemporary:
        return self

    def __exit__(self, *exc) -> None:
        if not self.file.closed:  # neither committed nor discarded: an error on the way
            self.discard()


def write_atomically(target: str | Path, data: bytes) -> None:
    """``data`` at ``target``, complete or not at all (see the module's docstring)."""
    remove_stale_temporaries(target)
    with LockedTemporary(target) as temporary:
        temporary.file.write(data)
        temporary.commit()


def remove_stale_temporaries(target: str | Path) -> None:
    """Remove the temporaries of ``target`` that no live writer holds locked."""
    target = Path(target)
    for leftover in target.parent.glob(f".{glob.escape(target.name)}.*.tmp"):
        _remove_if_abandoned(leftover)


def _remove_if_abandoned(path: Path) -> None:
    try:
        descriptor = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:  # gone meanwhile, a link, or not ours to read: leave it
        return
    try:
        if not stat.S_ISREG(os.fstat(descriptor).st_mode):
            return
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:  # held: its writer is alive (or locks are not to be had: cannot tell)
            return
        # held by us now, so no writer can be using it; unlinked only if the name still
        # is the file we locked (a writer may have renamed it into place just before)
        if _names(path, descriptor):
            path.unlink(missing_ok=True)
    finally:
        os.close(descriptor)


def _create_locked(target: Path) -> tuple[Path, int]:
    for _ in range(ATTEMPTS):
        path = target.with_name(f".{target.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            if _names(path, descriptor):
                return path, descriptor
        except BlockingIOError:
            pass  # a clean-up locked it between its creation and our lock: it is removing it
        except BaseException:
            os.close(descriptor)
            raise
        os.close(descriptor)
    raise OSError(errno.EAGAIN, f"no temporary file could be created beside {str(target)!r}")


def _names(path: Path, descriptor: int) -> bool:
    """Whether ``path`` still names the open file ``descriptor``."""
    try:
        named = os.stat(path, follow_symlinks=False)
    except FileNotFoundError:
        return False
    opened = os.fstat(descriptor)
    return (named.st_dev, named.st_ino) == (opened.st_dev, opened.st_ino)


def create_locked_folder(target: str | Path) -> tuple[Path, int]:
    """A new, empty temporary folder beside ``target`` (but for its lock file) and the open
    descriptor of that lock file, which this process holds locked: until the descriptor is
    closed, no clean-up (``remove_stale_temporary_folders``) takes the folder."""
    target = Path(target)
    for _ in range(ATTEMPTS):
        folder = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp"))
        os.chmod(folder, 0o777 & ~_umask())  # as mkdir would make it: mkdtemp's 0700 would hide the results
        descriptor = _lock_folder(folder)
        if descriptor is not None:
            return folder, descriptor
        # a clean-up took the new folder for a killed writer's before we locked it: it removes it
    raise OSError(errno.EAGAIN, f"no temporary folder could be created beside {str(target)!r}")


def _umask() -> int:
    umask = os.umask(0)  # the only way to read it is to set it
    os.umask(umask)
    return umask


def remove_stale_temporary_folders(target: str | Path) -> None:
    """Remove the temporary folders of ``target`` that no live writer holds locked (a folder
    without a lock file, as an older driftlab made them, is a killed writer's too)."""
    target = Path(target)
    for leftover in target.parent.glob(f".{glob.escape(target.name)}.*.tmp"):
        if leftover.is_symlink() or not leftover.is_dir():
            continue  # a file's temporary (remove_stale_temporaries) or not ours
        try:
            descriptor = _lock_folder(leftover)
        except OSError:  # not ours to write in: leave it
            continue
        if descriptor is not None:
            try:
                shutil.rmtree(leftover, ignore_errors=True)  # under the lock: no writer can take it up meanwhile
            finally:
                os.close(descriptor)


def _lock_folder(folder: Path) -> int | None:
    """A descriptor of ``folder``'s lock file (created if missing), locked by us; None if
    someone holds it, or the folder or its lock file went meanwhile. Writer and clean-up
    both lock the same way, so of a new folder and a clean-up only one gets it."""
    lock = folder / FOLDER_LOCK
    try:
        descriptor = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    except FileNotFoundError:  # the folder was removed meanwhile
        return None
    try:
        fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        if _names(lock, descriptor):  # (not removed by a clean-up that held it just before us)
            return descriptor
    except BlockingIOError:
        pass  # held: its writer is alive, or a clean-up is removing it
    except BaseException:
        os.close(descriptor)
        raise
    os.close(descriptor)
    return None


__all__ = ["LockedTemporary", "write_atomically", "remove_stale_temporaries", "create_locked_folder",
           "remove_stale_temporary_folders", "FOLDER_LOCK"]
