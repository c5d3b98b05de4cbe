"""robomimic / LIBERO demonstration files (HDF5, read with h5py).

``data/demo_N/obs/<key>`` holds the observations (``agentview_rgb``, ``eye_in_hand_rgb``
(T, H, W, 3) uint8; ``joint_states``, ``ee_pos``, ``ee_ori``, ``gripper_states``, ...) and
``data/demo_N/actions`` the executed actions; each demo is one log. The control rate is
``data.attrs["env_args"]``'s ``env_kwargs.control_freq`` when the file says, else the roles'.
Datasets are checked (shapes, row counts, pixel counts) before anything is read into memory.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from actfovea_replay.ingest.datasets.episode_data import (
    CameraFrames,
    DatasetError,
    EpisodeData,
    FeatureInfo,
    rotate_180,
)
from actfovea_replay.ingest.readers.base import DatasetFormat
from actfovea_replay.model.messages import FloatArray, UInt8Array
from actfovea_replay.model.policy import LIBERO_CONTROL_HZ

HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
DEMO_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
#: Largest numeric feature width read (values per row).
MAX_FEATURE_WIDTH = 1 << 16
_HASH_ROWS = 64


def is_hdf5_file(path: Path) -> bool:
    """A file starting with the HDF5 signature."""
    if not path.is_file():
        return False
    try:
        with path.open("rb") as stream:
            return stream.read(8) == HDF5_MAGIC
    except OSError:
        return False


def _open(path: Path) -> Any:
    import h5py

    try:
        return h5py.File(path, "r")
    except OSError as err:
        msg = f"cannot open as HDF5: {err}"
        raise DatasetError(msg) from err


def _demo_key(name: str) -> tuple[int, str]:
    match = re.search(r"(\d+)$", name)
    return (int(match.group(1)) if match else 1 << 62, name)


def demo_names(path: Path) -> list[str]:
    """The demos of ``path`` (``data/<demo>`` groups), in numeric order."""
    import h5py

    with _open(path) as handle:
        data = handle.get("data")
        if not isinstance(data, h5py.Group):
            msg = "no 'data' group (not a robomimic / LIBERO demonstration file)"
            raise DatasetError(msg)
        names = [n for n in data if isinstance(data[n], h5py.Group)]
    bad = [n for n in names if not DEMO_NAME.match(n)]
    if bad:
        msg = f"demo name {bad[0]!r} is not a plain name"
        raise DatasetError(msg)
    return sorted(names, key=_demo_key)


def demo_index(name: str) -> int | None:
    """N of ``demo_N``."""
    match = re.fullmatch(r"demo_?(\d+)", name)
    return int(match.group(1)) if match else None


def _control_freq(handle: Any) -> float | None:
    data = handle["data"]
    text = data.attrs.get("env_args")
    if isinstance(text, bytes):
        text = text.decode("utf-8", "replace")
    if not isinstance(text, str):
        return None
    try:
        document = json.loads(text)
    except json.JSONDecodeError:
        return None
    value = (
        document.get("env_kwargs", {}).get("control_freq") if isinstance(document, dict) else None
    )
    if isinstance(value, int | float) and math.isfinite(value) and 0.001 <= value <= 10000:
        return float(value)
    return None


def _datasets(group: Any) -> dict[str, Any]:
    """Feature name -> h5py dataset: ``obs/<key>``, ``actions`` and the demo's other arrays."""
    import h5py

    found: dict[str, Any] = {}
    for name, item in group.items():
        if isinstance(item, h5py.Dataset):
            found[name] = item
        elif isinstance(item, h5py.Group) and name in ("obs",):
            for key, inner in item.items():
                if isinstance(inner, h5py.Dataset):
                    found[f"{name}/{key}"] = inner
    return found


def _frames(path: Path, demo: str, key: str, rows: int, rotate: bool) -> Iterator[UInt8Array]:
    with _open(path) as handle:
        dataset = handle["data"][demo][key]
        for row in range(rows):
            frame = np.asarray(dataset[row], dtype=np.uint8)
            yield rotate_180(frame) if rotate else np.ascontiguousarray(frame)


def load_demo(path: Path, demo: str, *, max_pixels: int, rotate: bool) -> EpisodeData:
    """Demo ``demo`` of ``path``: numeric features read, camera frames streamed."""
    import h5py

    with _open(path) as handle:
        data = handle.get("data")
        group = data.get(demo) if isinstance(data, h5py.Group) else None
        if not isinstance(group, h5py.Group):
            msg = f"no demo {demo!r} in data/"
            raise DatasetError(msg)
        datasets = _datasets(group)
        if not datasets:
            msg = f"{demo}: no datasets"
            raise DatasetError(msg)
        lengths = {name: int(d.shape[0]) if d.shape else 0 for name, d in datasets.items()}
        rows = lengths.get("actions", max(lengths.values()))
        features: dict[str, FeatureInfo] = {}
        columns: dict[str, FloatArray] = {}
        cameras: dict[str, CameraFrames] = {}
        for name, dataset in sorted(datasets.items()):
            shape = tuple(int(s) for s in dataset.shape)
            if not shape or dataset.dtype.kind not in "fiub":
                continue
            if shape[0] != rows:
                msg = (
                    f"{demo}: {name} has {shape[0]} rows where "
                    f"{'actions has' if 'actions' in lengths else 'the demo has'} {rows}"
                )
                raise DatasetError(msg)
            image = dataset.dtype == np.uint8 and len(shape) == 4 and shape[3] in (1, 3)
            if image:
                height, width = shape[1], shape[2]
                if width * height > max_pixels:
                    msg = (
                        f"{demo}: {name} frames are {width}x{height} pixels, more than "
                        f"{max_pixels} (ingest.max_image_pixels)"
                    )
                    raise DatasetError(msg)
                features[name] = FeatureInfo(name=name, dtype="image", shape=shape[1:])
                cameras[name] = CameraFrames(
                    feature=name,
                    count=rows,
                    width=width,
                    height=height,
                    open=lambda name=name: _frames(path, demo, name, rows, rotate),  # type: ignore[misc]
                    where=f"data/{demo}/{name}",
                )
                continue
            width = int(np.prod(shape[1:])) if len(shape) > 1 else 1
            if width > MAX_FEATURE_WIDTH:
                continue
            names_attr = dataset.attrs.get("names")
            names = (
                tuple(str(n.decode() if isinstance(n, bytes) else n) for n in names_attr)
                if (names_attr is not None and len(names_attr) == width)
                else ()
            )
            features[name] = FeatureInfo(
                name=name, dtype=str(dataset.dtype), shape=shape[1:], names=names
            )
            columns[name] = np.asarray(dataset[()], dtype=np.float64).reshape(rows, width)
        fps = _control_freq(handle)
    times = np.arange(rows, dtype=np.float64) / (fps or LIBERO_CONTROL_HZ)
    return EpisodeData(
        container=path,
        member=demo,
        format=DatasetFormat.HDF5,
        fps=fps,
        times_s=times,
        features=features,
        columns=columns,
        cameras=cameras,
    )


def demo_content_hash(path: Path, demo: str) -> tuple[int, str]:
    """(bytes, ``sha256:``) of demo ``demo``: every dataset's name, dtype, shape and values
    (a LIBERO file holds 50 demos: hashing the whole file once per demo would read it 50
    times), plus the file's ``data`` attributes."""
    import h5py

    digest = hashlib.sha256()
    total = 0
    with _open(path) as handle:
        data = handle["data"]
        for key in sorted(data.attrs):
            digest.update(f"attr {key}={data.attrs[key]!r}\0".encode())
        group = data[demo]
        names: list[str] = []
        group.visit(names.append)
        for name in sorted(names):
            item = group[name]
            if not isinstance(item, h5py.Dataset):
                continue
            digest.update(f"{name}\0{item.dtype.str}\0{item.shape}\0".encode())
            if not item.shape:
                value = np.asarray(item[()])
                digest.update(value.tobytes())
                total += value.nbytes
                continue
            for start in range(0, item.shape[0], _HASH_ROWS):
                block = np.ascontiguousarray(item[start : start + _HASH_ROWS])
                digest.update(block.tobytes())
                total += block.nbytes
    return total, f"sha256:{digest.hexdigest()}"
