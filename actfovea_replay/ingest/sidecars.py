"""Files found beside a log: ``<stem>.policy.yaml`` and ``<stem>.topics.yaml``.

For a file ``run.mcap`` the sidecar of kind K is ``run.K.yaml`` beside it. For a rosbag2
directory ``run/`` it is ``run.K.yaml`` beside the directory, else ``K.yaml`` inside it.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import yaml

from actfovea_replay.atomic import write_text_atomically
from actfovea_replay.textfiles import TextFileError, parse_yaml, read_text

POLICY_METADATA_NAME = "actfovea.policy"
SIDECAR_KIND_OF_METADATA = {POLICY_METADATA_NAME: "policy"}


def sidecar_candidates(log_path: Path, kind: str) -> list[Path]:
    """Where a sidecar of ``kind`` ("policy", "topics") may be, in search order."""
    stem = log_path.name if log_path.is_dir() else log_path.stem
    candidates = [log_path.parent / f"{stem}.{kind}.yaml"]
    if log_path.is_dir():
        candidates.append(log_path / f"{kind}.yaml")
    return candidates


def find_sidecar(log_path: Path, kind: str) -> Path | None:
    """The first existing sidecar of ``kind`` for ``log_path``."""
    return next((path for path in sidecar_candidates(log_path, kind) if path.is_file()), None)


#: Sidecar kind holding every other record of a format without metadata (ROS 1): name -> map.
METADATA_SIDECAR_KIND = "metadata"


def write_sidecars(log_path: Path, records: Mapping[str, Mapping[str, str]]) -> None:
    """Write metadata records a format cannot hold as sidecar YAML files beside the log.

    The policy record becomes ``<stem>.policy.yaml`` (the file users edit); all other records
    go together into ``<stem>.metadata.yaml``, which :func:`read_metadata_sidecar` reads back.
    """
    others: dict[str, dict[str, str]] = {}
    for name, values in records.items():
        kind = SIDECAR_KIND_OF_METADATA.get(name)
        if kind is None:
            others[name] = {str(k): str(v) for k, v in values.items()}
            continue
        target = sidecar_candidates(log_path, kind)[0]
        write_text_atomically(target, yaml.safe_dump(dict(values), sort_keys=True))
    if others:
        target = sidecar_candidates(log_path, METADATA_SIDECAR_KIND)[0]
        write_text_atomically(target, yaml.safe_dump(others, sort_keys=True))


def read_metadata_sidecar(log_path: Path) -> dict[str, dict[str, str]]:
    """The records of ``<stem>.metadata.yaml`` beside ``log_path`` (empty when absent/invalid)."""
    path = find_sidecar(log_path, METADATA_SIDECAR_KIND)
    if path is None:
        return {}
    try:
        document = parse_yaml(read_text(path))
    except TextFileError:
        return {}
    if not isinstance(document, dict):
        return {}
    return {
        str(name): {str(k): str(v) for k, v in values.items()}
        for name, values in document.items()
        if isinstance(values, dict)
    }
