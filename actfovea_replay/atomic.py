"""Outputs: written atomically (a temporary sibling, then a rename), and kept off the inputs.

A crash (or a kill) mid-write leaves at most a hidden ``.<name>.*`` temporary file, never a
half-written report or log under the real name.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Sequence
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


#: Files that commands read as their input (the audit's and the replay's outputs, read by
#: ``view``, ``export``, ``regress`` and the HTML report): no single-file output replaces one.
COMMAND_INPUT_FILES = frozenset(
    {
        "report.json",
        "steps.parquet",
        "summary.json",
        "summary.parquet",
        "replay.json",
        "decisions.parquet",
        "metadata.yaml",
    }
)


def check_output_file(log_path: Path, output: Path, *, inputs: Sequence[Path] = ()) -> None:
    """Refuse an output file that is, lies inside or links to the input log or any of
    ``inputs`` (the command's other input files: an audit's report, a topic map, a URDF ...),
    that carries the name of a file other commands read (:data:`COMMAND_INPUT_FILES`), or is a
    directory.

    (A file written inside a rosbag2 directory would change the log, and its content hash.)
    """
    source = log_path.resolve()
    target = output.resolve()
    log_name = log_path.name or source.name
    if target == source or (source.is_dir() and target.is_relative_to(source)):
        msg = "the output would be written over or into the input log; choose another -o/--output"
        raise UsageError(msg, file=log_name)
    for other in inputs:
        resolved = other.resolve()
        inside = resolved.is_dir() and target.is_relative_to(resolved)
        linked = output.exists() and other.exists() and output.samefile(other)
        if target == resolved or inside or linked:
            msg = (
                f"the output would replace the input {other.name or resolved.name}; "
                "choose another -o/--output"
            )
            raise UsageError(msg, file=output.name or target.name)
    if target.name in COMMAND_INPUT_FILES:
        msg = (
            f"the output may not be named {target.name}: other commands read files of that "
            "name as their input; choose another -o/--output"
        )
        raise UsageError(msg, file=output.name or target.name)
    if output.exists() and output.is_dir():
        msg = "the output must be a file, but a directory of that name exists"
        raise UsageError(msg, file=output.name or target.name)
    if output.exists() and log_path.exists() and output.samefile(log_path):
        msg = "the output is a link to the input log; choose another -o/--output"
        raise UsageError(msg, file=log_name)


class OutputError(UsageError):
    """An output cannot be written where it was asked to go (a read-only or missing folder)."""


def output_error(err: OSError, path: Path) -> OutputError:
    """The one-line error for ``err`` met while writing ``path`` (named by its file name)."""
    reason = err.strerror or type(err).__name__
    return OutputError(f"cannot write the output here: {reason}", file=path.name or str(path))


def temporary_sibling(path: Path, *, directory: bool) -> Path:
    """A fresh temporary path in ``path``'s folder, so the final rename stays on one filesystem.

    Raises :class:`OutputError` (exit 2) when the folder cannot be created or written to.
    """
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        prepare_output_folder(path.parent)  # names the file in the way
    except OSError as err:
        raise output_error(err, path) from err
    prefix = f".{path.name}."
    try:
        if directory:
            return Path(tempfile.mkdtemp(prefix=prefix, dir=path.parent))
        handle, name = tempfile.mkstemp(prefix=prefix, dir=path.parent)
    except OSError as err:
        raise output_error(err, path) from err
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
