"""Run folders for the Python trainers (the baselines and the integrations),
with the same rules as ``concomm train`` (learners/src/run_folder.rs and
lock.rs):

- a run writes only into a folder that is new, empty or already a run: it
  leaves a marker file, :data:`MARKER_FILE`, when it starts; a folder that
  holds anything else is the user's and :func:`claim` refuses it, naming
  what it holds;
- one writer per folder: an exclusive advisory lock on ``DIR/.lock``
  (``fcntl.flock``; ``msvcrt.locking`` on Windows), held until the run ends
  and released by the operating system however the process exits, so a
  killed run leaves no stale lock. The holder's pid is in the file, and a
  second writer's :class:`RunFolderBusy` names it.
"""

from __future__ import annotations

import os
from pathlib import Path

MARKER_FILE = ".concomm-run"
"""The marker a run leaves in its folder (shared with the native learners)."""

LOCK_FILE = ".lock"
"""The lock file inside a run folder (shared with the native learners)."""


class RunFolderError(FileExistsError):
    """The folder holds files that are not a run's: nothing was written."""


class RunFolderBusy(OSError):
    """Another process is writing the folder."""


def is_run_folder(out: str | os.PathLike, checkpoint: str | None = None) -> bool:
    """Whether ``out`` holds a run: the marker, or (runs made before it
    existed) the trainer's ``checkpoint`` file."""
    out = Path(out)
    return (out / MARKER_FILE).is_file() or (checkpoint is not None and (out / checkpoint).is_file())


def check_new_run_folder(out: str | os.PathLike, checkpoint: str | None = None) -> None:
    """Raises :class:`RunFolderError` when ``out`` exists and is not a run
    folder but holds files (the user's own would be overwritten)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise RunFolderError(f"{os.fspath(out)}: it is a file; expected a folder (new, empty, or one that holds a run)")
    if not out.is_dir() or is_run_folder(out, checkpoint):
        return
    held = sorted(p.name for p in out.iterdir() if p.name != LOCK_FILE)
    if held:
        shown = ", ".join(held[:5]) + (f" and {len(held) - 5} more" if len(held) > 5 else "")
        raise RunFolderError(
            f"{os.fspath(out)} holds files that are not a concomm run ({shown}); a run writes only into a new "
            "or empty folder or one that holds a run, so choose another folder"
        )


class RunLock:
    """The lock of one run folder, held until :meth:`release` (or the end of
    a ``with`` block, or the process)."""

    def __init__(self, out: Path):
        self.out = out
        path = out / LOCK_FILE
        self._file = open(path, "a+b")  # noqa: SIM115 (held for the run's life)
        try:
            _lock(self._file)
        except OSError:
            self._file.seek(0)
            holder = self._file.read().decode(errors="replace").strip()
            self._file.close()
            who = f"another process (pid {holder})" if holder.isdigit() else "another process"
            raise RunFolderBusy(
                f"{os.fspath(out)} is being written by {who}: wait for that run to finish, or choose another folder"
            ) from None
        self._file.seek(0)
        self._file.truncate()
        self._file.write(str(os.getpid()).encode())
        self._file.flush()

    def release(self) -> None:
        """Releases the lock (closing the file releases it)."""
        if self._file is not None and not self._file.closed:
            self._file.close()

    # A pickled or copied lock is a record of the folder, not a second hold
    # on it (regression: BenchMARL pickles its callbacks, which hold the
    # run's log and so its lock, and failed on the open file).
    def __getstate__(self) -> dict:
        return {"out": self.out}

    def __setstate__(self, state: dict) -> None:
        self.out, self._file = state["out"], None

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _lock(file) -> None:
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt

        file.seek(0)
        msvcrt.locking(file.fileno(), msvcrt.LK_NBLCK, 1)
        return
    fcntl.flock(file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)


def claim(out: str | os.PathLike, checkpoint: str | None = None) -> RunLock:
    """Makes ``out`` this run's folder: refuses a folder of someone's own
    files (:class:`RunFolderError`) or one another process is writing
    (:class:`RunFolderBusy`), then creates it, locks it and marks it. Hold
    the returned lock until the run ends."""
    out = Path(out)
    check_new_run_folder(out, checkpoint)
    out.mkdir(parents=True, exist_ok=True)
    lock = RunLock(out)
    try:
        check_new_run_folder(out, checkpoint)  # again under the lock: a file may have come meanwhile
        marker = out / MARKER_FILE
        if not marker.is_file():
            from .files import write_atomically

            write_atomically(marker, b"a concomm run folder: training writes and removes only its own files here\n")
    except BaseException:
        lock.release()
        raise
    return lock
