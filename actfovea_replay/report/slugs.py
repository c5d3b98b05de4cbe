"""Output folder names: one folder per log inside the output folder, deterministic and safe."""

from __future__ import annotations

import hashlib
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

from actfovea_replay.errors import (
    ActFoveaError,
    printable,
)
from actfovea_replay.ingest.datasets import split_member
from actfovea_replay.report.identity import absolute_path

_SLUG_JOINER = "-"


#: Longest slug part in UTF-8 bytes: with parent names, ``-N`` and a temporary file's prefix
#: and suffix, a folder name stays below the 255 bytes most file systems allow.
SLUG_PART_BYTES = 64


_SLUG_HASH_CHARS = 8


def safe_slug_part(name: str) -> str:
    """``name`` made safe as (part of) one folder name, the same for the same name.

    Path separators, control and format characters become ``_``; leading dots too, so no slug
    is ``.``, ``..`` or a hidden folder; an empty name is ``log``. A name longer than
    :data:`SLUG_PART_BYTES` is cut and gets a hash of the whole name, so two long names that
    share a beginning still differ.
    """
    cleaned = "".join(
        "_" if char in "/\\" or not (char.isprintable() or char == " ") else char for char in name
    ).strip(" ")
    stripped = cleaned.lstrip(".")
    cleaned = "_" * (len(cleaned) - len(stripped)) + stripped
    if not cleaned:
        return "log"
    encoded = cleaned.encode("utf-8")
    if len(encoded) <= SLUG_PART_BYTES:
        return cleaned
    digest = hashlib.sha256(name.encode("utf-8", "surrogateescape")).hexdigest()
    keep = SLUG_PART_BYTES - _SLUG_HASH_CHARS - 1
    head = encoded[:keep].decode("utf-8", "ignore")
    return f"{head}-{digest[:_SLUG_HASH_CHARS]}"


def _dataset_part(container: Path) -> str:
    absolute = absolute_path(container)
    name = absolute.name or "dataset"
    return safe_slug_part(name if absolute.is_dir() else (Path(name).stem or name))


def base_slug(path: Path) -> str:
    """A log's name without its extension, made safe (:func:`safe_slug_part`); a (rosbag2)
    directory keeps its whole name; a dataset episode is ``<dataset>/<member>`` (a folder in a
    folder)."""
    member = split_member(path)
    if member is not None:
        return f"{_dataset_part(member.container)}/{safe_slug_part(member.member)}"
    absolute = absolute_path(path)
    name = absolute.name or "log"
    if absolute.is_dir():
        return safe_slug_part(name)
    stem = Path(name).stem
    return safe_slug_part(stem or name)


def is_safe_slug(slug: str) -> bool:
    """True when ``slug`` names one folder directly inside the output folder, or one folder
    inside such a folder (``<dataset>/ep3``)."""
    parts = slug.split("/")
    if len(parts) == 2:
        return all(_is_safe_part(part) for part in parts)
    return _is_safe_part(slug)


def _is_safe_part(slug: str) -> bool:
    return (
        bool(slug)
        and not slug.startswith(".")
        and not any(char in "/\\" or not (char.isprintable() or char == " ") for char in slug)
        and len(slug.encode("utf-8")) < 255
    )


def slug_folder(output_dir: Path, slug: str) -> Path:
    """``output_dir/slug``, after checking that it is one folder directly inside ``output_dir``
    (a slug is never ``.``, ``..`` or a path, whatever the log was called)."""
    if not is_safe_slug(slug):
        msg = f"internal error, unsafe output folder name {printable(slug)!r}"
        raise ActFoveaError(msg)
    return output_dir / slug


def _slug_candidates(path: Path) -> list[str]:
    """The slug with 0, 1, 2 ... parent folder names in front, most specific last."""
    member = split_member(path)
    absolute = absolute_path(member.container if member is not None else path)
    base = base_slug(path)
    parents = [safe_slug_part(parent.name) for parent in absolute.parents if parent.name]
    return [
        _SLUG_JOINER.join([*reversed(parents[:depth]), base]) for depth in range(len(parents) + 1)
    ]


def slug_for(paths: Sequence[Path]) -> list[str]:
    """One output folder name per log in ``paths`` (same order), unique and deterministic.

    The slug is the log's file name without extension (a rosbag2 directory keeps its name).
    Logs whose slugs collide (compared case-insensitively, for case-insensitive file systems)
    get their parent folder names prepended, one level at a time, until they differ. Logs in
    the same folder that still collide (``run.mcap`` beside a bag directory ``run``, or the same
    path twice) are numbered ``-2``, ``-3`` ... in the order of their paths. The result depends
    only on the set of paths (and the working directory for relative ones), not on their order.
    """
    candidates = [_slug_candidates(path) for path in paths]
    folders = [str(absolute_path(_container(path)).parent) for path in paths]
    depth = [0] * len(paths)
    while True:
        slugs = [candidates[i][depth[i]] for i in range(len(paths))]
        groups: dict[str, list[int]] = defaultdict(list)
        for index, slug in enumerate(slugs):
            groups[slug.casefold()].append(index)
        progressed = False
        for members in groups.values():
            member_folders = {folders[i] for i in members}
            if len(member_folders) < 2:
                continue  # siblings: parent names cannot separate them
            for index in members:
                if depth[index] + 1 < len(candidates[index]):
                    depth[index] += 1
                    progressed = True
        if not progressed:
            break
    return _number_duplicates(slugs, paths)


def _container(path: Path) -> Path:
    member = split_member(path)
    return member.container if member is not None else path


def _number_duplicates(slugs: list[str], paths: Sequence[Path]) -> list[str]:
    groups: dict[str, list[int]] = defaultdict(list)
    for index, slug in enumerate(slugs):
        groups[slug.casefold()].append(index)
    used = {slug.casefold() for slug in slugs}
    result = list(slugs)
    for key in sorted(groups):
        members = sorted(groups[key], key=lambda i: (str(absolute_path(paths[i])), slugs[i]))
        number = 2
        for index in members[1:]:
            while f"{slugs[index]}-{number}".casefold() in used:
                number += 1
            result[index] = f"{slugs[index]}-{number}"
            used.add(result[index].casefold())
    return result
