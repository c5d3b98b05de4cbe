"""A log's identity in a report: its name, size and content hash."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

from actfovea_replay.ingest.datasets import member_content_hash, split_member

_HASH_BLOCK = 1 << 20


def log_identity(path: Path, *, log_format: str | None) -> dict[str, Any]:
    """``{name, format, size_bytes, content_hash}`` of a log (a file, or a rosbag2 directory)."""
    size, digest = content_hash(path)
    return {
        "name": display_name(path),
        "format": log_format,
        "size_bytes": size,
        "content_hash": digest,
    }


def absolute_path(path: Path) -> Path:
    """``path`` made absolute and normalised (``..`` folded), symlinks left as given."""
    return Path(os.path.normpath(path.absolute()))


def display_name(path: Path) -> str:
    """The log's file or directory name (also for ``.`` or a trailing slash); a dataset
    episode is ``<dataset>/<member>``."""
    member = split_member(path)
    if member is not None:
        return member.display_name
    return path.name or absolute_path(path).name or "log"


def content_hash(path: Path) -> tuple[int, str]:
    """(size in bytes, ``sha256:<hex>``) of a file's bytes, or of a directory's files.

    A directory hashes, for each file in sorted relative-path order, the POSIX relative path,
    the size and the bytes, so renaming or moving a file inside it changes the hash. A dataset
    episode hashes what its audit reads (:func:`member_content_hash`).
    """
    member = split_member(path)
    if member is not None:
        return member_content_hash(member)
    digest = hashlib.sha256()
    if path.is_dir():
        files = sorted((p.relative_to(path).as_posix(), p) for p in path.rglob("*") if p.is_file())
        total = 0
        for relative, file in files:
            size = file.stat().st_size
            digest.update(f"{relative}\0{size}\0".encode())
            _hash_into(digest, file)
            total += size
        return total, f"sha256:{digest.hexdigest()}"
    _hash_into(digest, path)
    return path.stat().st_size, f"sha256:{digest.hexdigest()}"


def _hash_into(digest: Any, path: Path) -> None:
    with path.open("rb") as stream:
        while block := stream.read(_HASH_BLOCK):
            digest.update(block)
