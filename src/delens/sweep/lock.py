"""An exclusive lock on a sweep output: one writer at a time.

The lock is the file ``<stem>.lock`` beside the table path (one lock for all the outputs of a
scene run: ``<stem>.parquet``, ``<stem>_curves.parquet``, ..., ``<stem>.partial/``). It holds an
``fcntl.flock`` for as long as the run lasts and the owner's pid, host, start time and scene
name as JSON. The kernel releases a ``flock`` when its process ends, however it ends (kill -9
included), so a lock file whose lock can be taken is stale: the new run says whose it was and
takes it over. A lock held by a live process refuses the second writer with a
:class:`OutputLocked` (a ValueError) naming the owner.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import time
import warnings
from pathlib import Path


class OutputLocked(ValueError):
    """Another process is writing this output."""


class StaleLockWarning(UserWarning):
    """A lock file left by a run that ended without releasing it (it was killed)."""


def _describe(owner: dict) -> str:
    started = owner.get("started")
    since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(started)) if isinstance(started, (int, float)) else "?"
    return f"pid {owner.get('pid', '?')} on host {owner.get('host', '?')} (scene {owner.get('scene', '?')}, since {since})"


def _read(fd: int) -> dict:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        data = os.read(fd, 65536)
        owner = json.loads(data.decode()) if data.strip() else {}
        return owner if isinstance(owner, dict) else {}
    except (OSError, ValueError):
        return {}


class OutputLock:
    """``with OutputLock(path, scene_name):`` hold the exclusive lock on an output (see the module)."""

    def __init__(self, path, scene: str = "?"):
        self.path = Path(path)
        self.scene = scene
        self.fd: int | None = None
        self.stale: dict | None = None

    def acquire(self) -> OutputLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as error:
                owner = _read(fd)
                os.close(fd)
                if error.errno in (errno.EAGAIN, errno.EACCES):
                    raise OutputLocked(
                        f"out: {self.path.with_suffix('')}* is being written by another sweep, {_describe(owner)}; "
                        f"wait for it to finish, or stop it (lock file {self.path})"
                    ) from None
                raise
            # The file may have been removed (released) between our open and our flock: retry on the new one.
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        owner = _read(fd)
        if owner.get("pid") is not None:
            self.stale = owner
            warnings.warn(
                f"{self.path}: stale lock of {_describe(owner)}, which ended without releasing it (killed?); taking it over",
                StaleLockWarning,
                stacklevel=3,
            )
        me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time(), "scene": self.scene}
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, json.dumps(me).encode())
        os.fsync(fd)
        self.fd = fd
        return self

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        finally:
            os.close(self.fd)  # closing the descriptor releases the flock
            self.fd = None

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
