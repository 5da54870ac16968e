"""Files that survive a crash whole: the one way the project writes state it must not lose.

``write_atomic`` writes a temporary file beside the target, ``fsync``s it, ``os.replace``s
it over the target and ``fsync``s the folder, so a reader (or the process started after a
``kill -9``) sees the old content or the new, never half of one. ``move_aside`` renames a
file that cannot be read to the first free ``NAME.damaged-N``: it is evidence, and is never
silently overwritten. Used by the agent's mission state (``agent.mission_store``), its
parameters (``agent.params``) and signing keys (``models.signing``).
"""

from __future__ import annotations

import os
from pathlib import Path


def write_atomic(path: Path, data: bytes, mode: int = 0o644) -> None:
    """Replace ``path`` with ``data`` atomically and durably; the file gets ``mode``. On an ``OSError``
    the temporary file is removed and ``path`` is untouched."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
        try:
            os.fchmod(fd, mode)
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass  # the folder refuses changes: then no tmp file was made either
        raise
    folder = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(folder)
    finally:
        os.close(folder)


def move_aside(path: Path) -> Path:
    """Rename ``path`` to the first free ``NAME.damaged-N``; the new path."""
    n = 1
    while path.with_name(f"{path.name}.damaged-{n}").exists():
        n += 1
    target = path.with_name(f"{path.name}.damaged-{n}")
    os.replace(path, target)
    return target
