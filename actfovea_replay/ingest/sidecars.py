"""Files found beside a log: ``<stem>.policy.yaml`` and ``<stem>.topics.yaml``.

For a file ``run.mcap`` the sidecar of kind K is ``run.K.yaml`` beside it. For a rosbag2
directory ``run/`` it is ``run.K.yaml`` beside the directory, else ``K.yaml`` inside it.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import yaml

from actfovea_replay.atomic import write_text_atomically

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


def write_sidecars(log_path: Path, records: Mapping[str, Mapping[str, str]]) -> None:
    """Write metadata records a format cannot hold as sidecar YAML files beside the log."""
    for name, values in records.items():
        kind = SIDECAR_KIND_OF_METADATA.get(name)
        if kind is None:
            continue
        target = sidecar_candidates(log_path, kind)[0]
        write_text_atomically(target, yaml.safe_dump(dict(values), sort_keys=True))
