"""Reading and writing files safely, for every Python part of the project
(the rules of ``env_core::files`` in Rust):

- :func:`write_atomically` writes a file so that a crash or a full disk
  leaves the old one or the new one, never a mix (temp file in the same
  folder, fsync, rename);
- :func:`read_limited` reads a whole file only when it is a regular file
  (a pipe would block forever, ``/dev/zero`` never ends) of at most a limit
  of bytes, checked before the first byte is read.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

CONFIG_FILE_LIMIT = 1 << 20
"""The most a config file may hold: 1 MiB (as ``env_core::files``)."""


def memory_limit() -> int:
    """Half of this machine's physical memory (16 GiB where it is unknown):
    the most one checkpoint may hold, as the native learners allow."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
    except (AttributeError, ValueError, OSError):
        return 16 << 30


def read_limited(path: str | os.PathLike, limit: int, what: str = "file") -> bytes:
    """The bytes of ``path``; an ``OSError`` naming ``what`` and the path
    for a folder, a pipe, a socket or a device, or a file over ``limit``."""
    name = os.fspath(path)
    st = os.stat(name)
    if stat.S_ISDIR(st.st_mode):
        raise IsADirectoryError(f"{what} {name!r} is a folder; expected a regular file")
    if not stat.S_ISREG(st.st_mode):
        raise OSError(f"{what} {name!r} is not a regular file (a pipe, a socket or a device); expected a regular file")
    if st.st_size > limit:
        raise OSError(f"{what} {name!r} holds {st.st_size} bytes, above the {limit} allowed")
    with open(name, "rb") as f:
        data = f.read(limit + 1)  # bounds a file that grows while it is read
    if len(data) > limit:
        raise OSError(f"{what} {name!r} holds more than the {limit} bytes allowed")
    return data


def write_atomically(path: str | os.PathLike, data: bytes) -> None:
    """temp file, fsync, rename: a crash leaves the old file or the new one."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def check_allocation(setting: str, what: str, nbytes: int) -> None:
    """A ``ValueError`` naming ``setting`` when ``what`` would need more than
    :func:`memory_limit` bytes: checked before allocating, so a setting too
    large for the machine is an error, not an out-of-memory kill later (the
    rule of ``env_core::memory`` for the native learners)."""
    limit = memory_limit()
    if nbytes > limit:
        raise ValueError(
            f"{setting}: needs {nbytes / 1e9:.1f} GB for {what}, above the {limit / 1e9:.1f} GB allowed "
            f"(half of this machine's memory); lower {setting}"
        )
