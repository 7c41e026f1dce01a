"""Durable writes: data and names that survive a power loss or a pulled USB stick.

A file's data reach the medium with ``fsync`` of the file; a new or renamed name in a folder
with ``fsync`` of the folder (POSIX leaves both to the caller; Linux keeps them in the page
cache for up to half a minute, and a controller's USB stick taken out after "written" would
hold truncated tables).
"""

from __future__ import annotations

import os


def fsync_file(path: str | os.PathLike[str]) -> None:
    """Write the file's data to the medium (raises OSError as ``os.fsync`` does)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_dir(path: str | os.PathLike[str]) -> None:
    """fsync the folder ``path`` (its entries: a file created or renamed in it); where the
    platform cannot open or sync a folder, nothing."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return  # not possible on this platform
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
