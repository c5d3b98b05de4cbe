"""Outputs: written atomically (a temporary sibling, then a rename), and kept off the inputs.

A crash (or a kill) mid-write leaves at most a hidden ``.<name>.*`` temporary file, never a
half-written report or log under the real name.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from actfovea_replay.errors import UsageError


def _read_umask() -> int:
    # os.umask can only be read by setting it; do it once, at import, before any threads start.
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


def prepare_output_folder(folder: Path) -> None:
    """Create ``folder`` and its parents; a file in the way is a usage error that names it."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as err:
        blocking = next(
            (p for p in (folder, *folder.parents) if p.exists() and not p.is_dir()), folder
        )
        msg = "a file of that name is in the way of an output folder; choose another output"
        raise UsageError(msg, file=blocking.name or str(blocking)) from err


def check_output_file(log_path: Path, output: Path) -> None:
    """Refuse an output file that is, lies inside or links to the input log, or is a directory.

    (A file written inside a rosbag2 directory would change the log, and its content hash.)
    """
    source = log_path.resolve()
    target = output.resolve()
    log_name = log_path.name or source.name
    if target == source or (source.is_dir() and target.is_relative_to(source)):
        msg = "the output would be written over or into the input log; choose another -o/--output"
        raise UsageError(msg, file=log_name)
    if output.exists() and output.is_dir():
        msg = "the output must be a file, but a directory of that name exists"
        raise UsageError(msg, file=output.name or target.name)
    if output.exists() and log_path.exists() and output.samefile(log_path):
        msg = "the output is a link to the input log; choose another -o/--output"
        raise UsageError(msg, file=log_name)


def temporary_sibling(path: Path, *, directory: bool) -> Path:
    """A fresh temporary path in ``path``'s folder, so the final rename stays on one filesystem."""
    prepare_output_folder(path.parent)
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
