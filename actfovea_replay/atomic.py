"""Atomic outputs: write to a temporary sibling, then rename into place.

A crash (or a kill) mid-write leaves at most a hidden ``.<name>.*`` temporary file, never a
half-written report or log under the real name.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path


def _read_umask() -> int:
    # os.umask can only be read by setting it; do it once, at import, before any threads start.
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def temporary_sibling(path: Path, *, directory: bool) -> Path:
    """A fresh temporary path in ``path``'s folder, so the final rename stays on one filesystem."""
    path.parent.mkdir(parents=True, exist_ok=True)
    prefix = f".{path.name}."
    if directory:
        return Path(tempfile.mkdtemp(prefix=prefix, dir=path.parent))
    handle, name = tempfile.mkstemp(prefix=prefix, dir=path.parent)
    os.close(handle)
    # mkstemp creates 0600 files; a finished output gets the permissions open() would give it.
    Path(name).chmod(0o666 & ~_UMASK)
    return Path(name)


def replace_into(temporary: Path, target: Path) -> None:
    """Move ``temporary`` to ``target``, replacing a previous file or directory there."""
    if target.is_dir() and not target.is_symlink():
        shutil.rmtree(target)
    temporary.replace(target)


def write_bytes_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    temporary = temporary_sibling(path, directory=False)
    try:
        temporary.write_bytes(data)
        replace_into(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def write_text_atomically(path: Path, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    write_bytes_atomically(path, text.encode("utf-8"))
