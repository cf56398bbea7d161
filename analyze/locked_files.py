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
"""

from __future__ import annotations

import errno
import fcntl
import glob
import os
import secrets
import stat
from pathlib import Path

ATTEMPTS = 10  # creating a temporary races only with a clean-up that got there first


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


__all__ = ["LockedTemporary", "write_atomically", "remove_stale_temporaries"]
