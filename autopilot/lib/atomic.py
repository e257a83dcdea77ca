"""Files that survive a crash: write-then-rename, and the backup copy beside them.

Every file the processes keep (parameters, missions) is replaced atomically (:func:`atomic_write`)
and has its last good copy at :func:`backup_path`.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path


def backup_path(path: Path) -> Path:
    """``<path>.bak``: the last good copy of a file this package writes (params, missions)."""
    return path.with_name(path.name + ".bak")


def atomic_write(path: Path, data: bytes) -> None:
    """Replace path with data so that a crash leaves either the old file or the new one.

    Temp file in the same directory, flush, fsync, os.replace, fsync the directory (so the
    rename itself survives a power cut).
    """
    directory = path.parent
    directory.mkdir(parents=True, exist_ok=True)
    try:
        mode = path.stat().st_mode & 0o777
    except OSError:
        mode = 0o644
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_directory(directory)


def fsync_directory(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return  # platforms that cannot open a directory (Windows) cannot fsync one either
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
