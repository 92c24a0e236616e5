"""One writer per results folder (issue 18 R6): the lock file ``<out>/.leaderboard.lock``.

``python -m leaderboard`` takes the lock before it writes anything in ``--out`` and holds it
until it exits. The lock is an exclusive ``fcntl.flock`` on the file (atomic, and released by
the kernel when the owner dies, even by ``kill -9``); the file's content names the owner
(pid, host, start time, command) so that a second run can say who holds it.

* A second run on the same folder fails with :class:`FolderLocked` naming the running one.
* A lock file left behind by a crashed run (the ``flock`` is free, the file still names a
  pid of this host) is *stale*: it is taken over and :func:`acquire`
  reports it (the caller prints a note).
* A free lock whose file names a process on another host (a shared folder: its liveness
  cannot be checked) is not taken over: :class:`FolderLocked` again, saying how to remove
  it by hand.
* :meth:`ResultsLock.release` removes the file while still holding the ``flock``; a waiter
  that opened the old file notices (the path no longer names the inode it locked) and tries
  again, so two runs never both believe they hold the folder.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

__all__ = ["LOCK_NAME", "FolderLocked", "ResultsLock", "acquire", "describe"]

LOCK_NAME = ".leaderboard.lock"
MAX_LOCK_BYTES = 64 * 1024
"""A lock file is a small JSON document; a bigger one is not ours and is not read whole."""
_ATTEMPTS = 20  # re-opens when the file is replaced under us (a release racing our open)


class FolderLocked(RuntimeError):
    """The results folder is in use by another run (or has a lock file we cannot clear)."""


def _host() -> str:
    return socket.gethostname()


def describe(owner: dict[str, Any]) -> str:
    """``pid N on host H, started T, command: C`` of a lock file's owner document."""
    cmd = owner.get("command")
    cmd_text = " ".join(str(c) for c in cmd) if isinstance(cmd, list) else "unknown"
    return (
        f"pid {owner.get('pid', '?')} on host {owner.get('host', '?')}, started "
        f"{owner.get('started_utc', '?')}, command: {cmd_text}"
    )


@dataclass
class ResultsLock:
    """A held lock on a results folder (use :func:`acquire`)."""

    path: Path
    fd: int
    owner: dict[str, Any]
    took_over: dict[str, Any] | None = None
    """The owner named by a stale lock file this lock replaced (``None`` if there was none)."""

    def release(self) -> None:
        """Remove the lock file and free the lock (idempotent)."""
        if self.fd < 0:
            return
        try:
            if _same_file(self.path, self.fd):
                self.path.unlink()
        except OSError:
            pass  # a folder removed under us: nothing to clean
        finally:
            os.close(self.fd)  # frees the flock
            self.fd = -1

    def __enter__(self) -> ResultsLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _same_file(path: Path, fd: int) -> bool:
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return False
    fst = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (fst.st_dev, fst.st_ino)


def _read_owner(fd: int) -> dict[str, Any] | None:
    """The owner document in the lock file ``fd`` (``None``: empty or not ours)."""
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        data = os.read(fd, MAX_LOCK_BYTES + 1)
    except OSError:
        return None
    if not data.strip() or len(data) > MAX_LOCK_BYTES:
        return None
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        return None
    return doc if isinstance(doc, dict) else None


def acquire(out_dir: str | Path, command: list[str]) -> ResultsLock:
    """Create ``out_dir`` if needed and take its lock; raises :class:`FolderLocked` if another
    run holds it, ``OSError`` if the folder cannot be written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    owner = {
        "pid": os.getpid(),
        "host": _host(),
        "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "command": list(command),
    }
    for _ in range(_ATTEMPTS):
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            holder = _read_owner(fd)
            os.close(fd)
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            who = describe(holder) if holder else "a process that has not written its name yet"
            raise FolderLocked(
                f"results folder {out} is in use by another leaderboard run ({who}); wait for "
                f"it to finish or use another --out (lock file {path})"
            ) from None
        if not _same_file(path, fd):  # released and removed between our open and flock
            os.close(fd)
            continue
        previous = _read_owner(fd)
        if previous is not None:
            try:
                refusal = _refuse_takeover(previous, path)
            except BaseException:
                os.close(fd)
                raise
            if refusal:
                os.close(fd)
                raise FolderLocked(refusal)
        try:
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, (json.dumps(owner) + "\n").encode())
        except BaseException:
            os.close(fd)
            raise
        return ResultsLock(path=path, fd=fd, owner=owner, took_over=previous)
    raise FolderLocked(f"results folder {out}: the lock file {path} keeps being replaced")


def _refuse_takeover(previous: dict[str, Any], path: Path) -> str | None:
    """Why a free lock file naming ``previous`` must not be taken over (``None``: stale).

    On this host the ``flock`` decides: it is free, so its owner is gone (a live process
    with the same pid is a reused pid, not a run: a run holds the ``flock`` until it exits).
    A file of another host (a shared folder) is left alone: that run cannot be checked."""
    if previous.get("host") != _host():
        return (
            f"results folder {path.parent} has a lock file of another host "
            f"({describe(previous)}); its run cannot be checked from here: if it is not "
            f"running, remove {path}"
        )
    return None
