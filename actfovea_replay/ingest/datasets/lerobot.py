"""LeRobot datasets (``codebase_version`` v3.0 and v2.1) read from a local folder.

v3.0: ``meta/info.json``; ``meta/episodes/chunk-XXX/file-XXX.parquet`` with one row per episode
(``episode_index``, ``data/chunk_index``, ``data/file_index``, ``dataset_from_index``,
``dataset_to_index``, ``videos/<key>/chunk_index``, ``videos/<key>/file_index``,
``videos/<key>/from_timestamp``, ``videos/<key>/to_timestamp``, ``tasks``); many episodes per
``data/chunk-XXX/file-XXX.parquet`` and per ``videos/<key>/chunk-XXX/file-XXX.mp4``.
v2.1: ``meta/episodes.jsonl``; ``data/chunk-XXX/episode_XXXXXX.parquet`` and
``videos/chunk-XXX/<key>/episode_XXXXXX.mp4`` per episode (chunk = index // ``chunks_size``).
The paths come from ``info.json``'s ``data_path`` / ``video_path`` templates. Images are MP4
video (decoded with PyAV: AV1, H.264, ...) or PNG/JPEG bytes in the table. Nothing is written.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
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
from actfovea_replay.ingest.problems import Problem, ProblemKind
from actfovea_replay.ingest.readers.base import DatasetFormat
from actfovea_replay.model.image_header import declared_size
from actfovea_replay.model.messages import FloatArray, UInt8Array

INFO_PATH = "meta/info.json"
V3_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
V3_VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
V21_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
V21_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
#: Columns every LeRobot table has besides the features it declares.
BOOK_KEEPING = ("timestamp", "frame_index", "episode_index", "index", "task_index")
#: Bound on info.json (a JSON document of many megabytes is not a dataset's metadata).
MAX_INFO_BYTES = 16 << 20
NUMERIC_DTYPES = frozenset(
    {"float16", "float32", "float64", "int8", "int16", "int32", "int64", "uint8", "bool"}
)


def is_lerobot_dataset(path: Path) -> bool:
    """A folder holding ``meta/info.json`` (what LeRobot itself opens)."""
    return path.is_dir() and (path / INFO_PATH).is_file()


@dataclass(frozen=True, slots=True, kw_only=True)
class LeRobotInfo:
    """The checked fields of ``meta/info.json``."""

    version: str
    fps: float
    features: dict[str, FeatureInfo]
    data_path: str
    video_path: str | None
    chunks_size: int

    @property
    def log_format(self) -> DatasetFormat:
        """``lerobot-v3.0`` or ``lerobot-v2.1``."""
        return DatasetFormat.LEROBOT_V3 if self.version == "v3.0" else DatasetFormat.LEROBOT_V21


def _names(value: object) -> tuple[str, ...]:
    if isinstance(value, list):
        flat: list[str] = []
        for item in value:
            if isinstance(item, list):
                flat.extend(str(v) for v in item)
            else:
                flat.append(str(item))
        return tuple(flat)
    if isinstance(value, dict):  # {"motors": [...]} (older LeRobot datasets)
        for inner in value.values():
            return _names(inner)
    return ()


def read_info(root: Path) -> LeRobotInfo:  # noqa: PLR0915 - one check per field
    """``meta/info.json``, checked; :class:`DatasetError` (one line) when it is missing or
    unusable."""
    path = root / INFO_PATH
    if not path.is_file():
        msg = "not a LeRobot dataset: no meta/info.json"
        raise DatasetError(msg)
    if path.stat().st_size > MAX_INFO_BYTES:
        msg = f"meta/info.json is larger than {MAX_INFO_BYTES >> 20} MB"
        raise DatasetError(msg)
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as err:
        msg = f"meta/info.json is not UTF-8 JSON: {err}"
        raise DatasetError(msg) from err
    if not isinstance(document, dict):
        msg = "meta/info.json is not a JSON object"
        raise DatasetError(msg)
    version = str(document.get("codebase_version", ""))
    if version not in ("v3.0", "v2.1", "v2.0"):
        msg = f"meta/info.json: codebase_version {version!r} is not read (v3.0 or v2.1)"
        raise DatasetError(msg)
    version = "v3.0" if version == "v3.0" else "v2.1"
    fps = document.get("fps")
    if not isinstance(fps, int | float) or isinstance(fps, bool) or not math.isfinite(fps):
        msg = "meta/info.json: fps is not a number"
        raise DatasetError(msg)
    if not 0.001 <= float(fps) <= 10000:
        msg = f"meta/info.json: fps {fps} is outside [0.001, 10000]"
        raise DatasetError(msg)
    raw_features = document.get("features")
    if not isinstance(raw_features, dict) or not raw_features:
        msg = "meta/info.json: no features"
        raise DatasetError(msg)
    features: dict[str, FeatureInfo] = {}
    for name, spec in raw_features.items():
        if not isinstance(spec, dict) or not isinstance(spec.get("dtype"), str):
            msg = f"meta/info.json: feature {name!r} has no dtype"
            raise DatasetError(msg)
        shape = spec.get("shape", [])
        if not isinstance(shape, list) or not all(
            isinstance(s, int) and not isinstance(s, bool) and 0 < s <= 1 << 20 for s in shape
        ):
            msg = f"meta/info.json: feature {name!r} has shape {shape!r} (positive integers)"
            raise DatasetError(msg)
        features[str(name)] = FeatureInfo(
            name=str(name),
            dtype=str(spec["dtype"]),
            shape=tuple(int(s) for s in shape),
            names=_names(spec.get("names")),
        )
    default_data = V3_DATA_PATH if version == "v3.0" else V21_DATA_PATH
    default_video = V3_VIDEO_PATH if version == "v3.0" else V21_VIDEO_PATH
    data_path = document.get("data_path") or default_data
    video_path = document.get("video_path") or default_video
    chunks_size = document.get("chunks_size", 1000)
    if not isinstance(chunks_size, int) or isinstance(chunks_size, bool) or chunks_size < 1:
        msg = f"meta/info.json: chunks_size {chunks_size!r} is not a positive integer"
        raise DatasetError(msg)
    for template in (data_path, video_path):
        if not isinstance(template, str) or ".." in template or template.startswith("/"):
            msg = f"meta/info.json: path template {template!r} leaves the dataset"
            raise DatasetError(msg)
    return LeRobotInfo(
        version=version,
        fps=float(fps),
        features=features,
        data_path=data_path,
        video_path=video_path,
        chunks_size=chunks_size,
    )


def _episode_rows_v3(root: Path) -> dict[int, dict[str, Any]]:
    import pyarrow.parquet as pq

    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    if not files:
        msg = "meta/episodes/chunk-*/file-*.parquet: no episode table (codebase_version v3.0)"
        raise DatasetError(msg)
    rows: dict[int, dict[str, Any]] = {}
    for file in files:
        try:
            table = pq.read_table(file)
        except Exception as err:
            msg = f"{file.relative_to(root).as_posix()}: cannot read: {err}"
            raise DatasetError(msg) from err
        columns = [c for c in table.column_names if not c.startswith("stats/")]
        for row in table.select(columns).to_pylist():
            index = row.get("episode_index")
            if not isinstance(index, int):
                msg = f"{file.relative_to(root).as_posix()}: a row without episode_index"
                raise DatasetError(msg)
            rows[index] = row
    return rows


def _episode_rows_v21(root: Path) -> dict[int, dict[str, Any]]:
    path = root / "meta" / "episodes.jsonl"
    if not path.is_file():
        msg = "meta/episodes.jsonl: missing (codebase_version v2.1)"
        raise DatasetError(msg)
    rows: dict[int, dict[str, Any]] = {}
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as err:
            msg = f"meta/episodes.jsonl line {number}: not JSON"
            raise DatasetError(msg) from err
        index = row.get("episode_index") if isinstance(row, dict) else None
        if not isinstance(index, int):
            msg = f"meta/episodes.jsonl line {number}: no episode_index"
            raise DatasetError(msg)
        rows[index] = row
    return rows


def episode_rows(root: Path, info: LeRobotInfo) -> dict[int, dict[str, Any]]:
    """Every episode's metadata row, by episode index."""
    return _episode_rows_v3(root) if info.version == "v3.0" else _episode_rows_v21(root)


def _int(row: Mapping[str, Any], key: str, *, what: str) -> int:
    value = row.get(key)
    if not isinstance(value, int) or isinstance(value, bool) or value < 0:
        msg = f"{what}: {key} is {value!r}, not a non-negative integer"
        raise DatasetError(msg)
    return value


def _safe_relative(template: str, **values: Any) -> str:
    try:
        relative = template.format(**values)
    except (KeyError, IndexError, ValueError) as err:
        msg = f"meta/info.json: path template {template!r} cannot be filled: {err}"
        raise DatasetError(msg) from err
    if ".." in Path(relative).parts:
        msg = f"path {relative!r} leaves the dataset"
        raise DatasetError(msg)
    return relative


def _numeric(column: Any, feature: FeatureInfo, rows: int) -> FloatArray:
    """A table column as (rows, width) float64, its shape checked against the declaration."""
    import pyarrow as pa
    import pyarrow.compute as pc

    array = column.combine_chunks() if hasattr(column, "combine_chunks") else column
    width = feature.width
    depth = 0
    while (
        pa.types.is_list(array.type)
        or pa.types.is_fixed_size_list(array.type)
        or (pa.types.is_large_list(array.type))
    ):
        lengths = pc.list_value_length(array).to_numpy(zero_copy_only=False)
        if lengths.size and (np.any(lengths != lengths[0])):
            msg = f"feature {feature.name!r}: rows of different lengths"
            raise DatasetError(msg)
        array = pc.list_flatten(array)
        depth += 1
    values = np.asarray(array.to_numpy(zero_copy_only=False), dtype=np.float64)
    if values.size != rows * width:
        per_row = values.size // rows if rows else 0
        msg = (
            f"feature {feature.name!r}: declared shape {list(feature.shape)} ({width} values) "
            f"but the table holds {per_row} per row"
        )
        raise DatasetError(msg)
    return values.reshape(rows, width)


def _image_frames(blobs: list[bytes | None], max_pixels: int, rotate: bool) -> Iterator[UInt8Array]:
    import cv2

    for number, blob in enumerate(blobs):
        if not blob:
            msg = f"row {number} has no image bytes"
            raise DatasetError(msg)
        size = declared_size(blob)
        if size is None:
            msg = f"row {number}: the image has no PNG/JPEG header with a size"
            raise DatasetError(msg)
        if size[0] * size[1] > max_pixels:
            msg = (
                f"row {number}: the image declares {size[0]}x{size[1]} pixels, more than "
                f"{max_pixels} (ingest.max_image_pixels)"
            )
            raise DatasetError(msg)
        decoded = cv2.imdecode(np.frombuffer(blob, dtype=np.uint8), cv2.IMREAD_COLOR)
        if decoded is None:
            msg = f"row {number}: cannot decode the image"
            raise DatasetError(msg)
        rgb: UInt8Array = np.ascontiguousarray(decoded[:, :, ::-1], dtype=np.uint8)
        yield rotate_180(rgb) if rotate else rgb


def _frame_window(t: float, start_s: float, end_s: float | None, half: float) -> int:
    """Where a frame at time ``t`` lies against an episode's [start, end) with ``half`` a
    period of slack: -1 before it, 0 inside, 1 after it."""
    if t < start_s - half:
        return -1
    if end_s is not None and t >= end_s - half:
        return 1
    return 0


def video_frame_count(path: Path, start_s: float, end_s: float | None, fps: float) -> int:
    """Frames of ``path``'s first video stream with a time in [start, end) (half a period
    of slack either side), counted from the packets without decoding."""
    import av

    half = 0.5 / fps
    count = 0
    with av.open(str(path)) as container:
        if not container.streams.video:
            return 0
        stream = container.streams.video[0]
        base = stream.time_base
        if base is None:
            return 0
        if start_s > half:
            container.seek(int(max(start_s - half, 0.0) / base), stream=stream, backward=True)
        for packet in container.demux(stream):
            if packet.pts is None or packet.size == 0:
                continue
            if _frame_window(float(packet.pts * base), start_s, end_s, half) == 0:
                count += 1
    return count


def video_size(path: Path) -> tuple[int, int] | None:
    """(width, height) the first video stream declares, read without decoding."""
    import av

    with av.open(str(path)) as container:
        if not container.streams.video:
            return None
        context = container.streams.video[0].codec_context
        return int(context.width), int(context.height)


def video_frames(
    path: Path, start_s: float, end_s: float | None, fps: float, *, rotate: bool
) -> Iterator[UInt8Array]:
    """The RGB frames of ``path`` in [start, end), in presentation order."""
    import av

    half = 0.5 / fps
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        base = stream.time_base
        assert base is not None
        if start_s > half:
            container.seek(int(max(start_s - half, 0.0) / base), stream=stream, backward=True)
        width: int | None = None
        for frame in container.decode(stream):
            if frame.pts is None:
                continue
            where = _frame_window(float(frame.pts * base), start_s, end_s, half)
            if where < 0:
                continue
            if where > 0:
                break
            if width is None:
                width = frame.width
            elif frame.width != width:
                msg = f"a frame of width {frame.width} after frames of width {width}"
                raise DatasetError(msg)
            rgb: UInt8Array = np.ascontiguousarray(frame.to_ndarray(format="rgb24"), dtype=np.uint8)
            yield rotate_180(rgb) if rotate else rgb


def _video_camera(
    root: Path,
    relative: str,
    key: str,
    *,
    start_s: float,
    end_s: float | None,
    fps: float,
    rows: int,
    max_pixels: int,
    rotate: bool,
    problems: list[Problem],
    name: str,
) -> CameraFrames:
    path = root / relative

    def none() -> Iterator[UInt8Array]:
        return iter(())

    if not path.is_file():
        problems.append(
            Problem(
                kind=ProblemKind.NO_EVIDENCE,
                file=name,
                topic=f"/{key}",
                detail=f"video {relative} is missing: camera {key} gives no evidence",
                lost_messages=rows,
            )
        )
        return CameraFrames(
            feature=key, count=0, width=None, height=None, open=none, where=relative
        )
    try:
        size = video_size(path)
        count = video_frame_count(path, start_s, end_s, fps)
    except Exception as err:  # PyAV raises its own error tree for damaged files
        problems.append(
            Problem(
                kind=ProblemKind.NO_EVIDENCE,
                file=name,
                topic=f"/{key}",
                detail=f"video {relative} cannot be read ({type(err).__name__}: {err}): "
                f"camera {key} gives no evidence",
                lost_messages=rows,
            )
        )
        return CameraFrames(
            feature=key, count=0, width=None, height=None, open=none, where=relative
        )
    if size is None or size[0] * size[1] > max_pixels or min(size) <= 0:
        detail = (
            f"video {relative} has no video stream"
            if size is None
            else f"video {relative} declares {size[0]}x{size[1]} pixels, more than the limit "
            f"of {max_pixels} (ingest.max_image_pixels)"
        )
        problems.append(
            Problem(
                kind=ProblemKind.DROPPED,
                file=name,
                topic=f"/{key}",
                detail=detail,
                lost_messages=rows,
            )
        )
        return CameraFrames(
            feature=key, count=0, width=None, height=None, open=none, where=relative
        )
    return CameraFrames(
        feature=key,
        count=count,
        width=size[0],
        height=size[1],
        open=lambda: video_frames(path, start_s, end_s, fps, rotate=rotate),
        where=relative,
    )


def _time_problems(
    frame_index: FloatArray | None, times: FloatArray, fps: float, name: str
) -> list[Problem]:
    problems: list[Problem] = []
    if frame_index is not None:
        expected = np.arange(frame_index.size)
        if not np.array_equal(frame_index, expected):
            bad = int(np.flatnonzero(frame_index != expected)[0])
            problems.append(
                Problem(
                    kind=ProblemKind.NON_MONOTONIC,
                    file=name,
                    detail=f"frame_index is not 0, 1, 2, ... (row {bad} holds "
                    f"{frame_index[bad]:g})",
                )
            )
        else:
            off = np.abs(times - frame_index / fps)
            if off.size and float(off.max()) > 0.5 / fps:
                bad = int(np.argmax(off))
                problems.append(
                    Problem(
                        kind=ProblemKind.NON_MONOTONIC,
                        file=name,
                        detail=f"timestamp of row {bad} ({times[bad]:.6f} s) is "
                        f"{off[bad] * 1e3:.1f} ms from frame_index / fps",
                    )
                )
    return problems


def load_episode_data(  # noqa: PLR0915 - the table's checks in one pass
    root: Path,
    info: LeRobotInfo,
    index: int,
    row: Mapping[str, Any],
    *,
    max_pixels: int,
    rotate: bool,
) -> EpisodeData:
    """Episode ``index``: its table rows, numeric features and camera frames (checked)."""
    import pyarrow.parquet as pq

    member = f"ep{index}"
    name = f"{root.name}/{member}"
    what = f"episode {index}"
    if info.version == "v3.0":
        chunk = _int(row, "data/chunk_index", what=what)
        file = _int(row, "data/file_index", what=what)
        relative = _safe_relative(info.data_path, chunk_index=chunk, file_index=file)
    else:
        relative = _safe_relative(
            info.data_path, episode_chunk=index // info.chunks_size, episode_index=index
        )
    data_file = root / relative
    if not data_file.is_file():
        msg = f"{what}: data file {relative} is missing"
        raise DatasetError(msg)
    try:
        table = pq.read_table(data_file, filters=[("episode_index", "=", index)])
    except Exception as err:
        msg = f"{what}: cannot read {relative}: {err}"
        raise DatasetError(msg) from err
    rows = table.num_rows
    if rows == 0:
        msg = f"{what}: {relative} holds no row of this episode"
        raise DatasetError(msg)
    problems: list[Problem] = []
    if info.version == "v3.0" and "dataset_from_index" in row and "dataset_to_index" in row:
        declared = _int(row, "dataset_to_index", what=what) - _int(
            row, "dataset_from_index", what=what
        )
        if declared != rows:
            problems.append(
                Problem(
                    kind=ProblemKind.TRUNCATED,
                    file=name,
                    detail=f"meta/episodes declares {declared} rows, {relative} holds {rows}",
                    lost_messages=max(declared - rows, 0),
                )
            )
    order = None
    if "frame_index" in table.column_names:
        frame_index = np.asarray(table.column("frame_index").to_numpy(), dtype=np.float64)
        order = np.argsort(frame_index, kind="stable")
        frame_index = frame_index[order]
    else:
        frame_index = None
    if "timestamp" in table.column_names:
        times = np.asarray(table.column("timestamp").to_numpy(), dtype=np.float64)
        times = times[order] if order is not None else times
        if not np.all(np.isfinite(times)):
            msg = f"{what}: timestamp holds non-finite values"
            raise DatasetError(msg)
    else:
        times = (frame_index if frame_index is not None else np.arange(rows)) / info.fps
    problems.extend(_time_problems(frame_index, times, info.fps, name))
    columns: dict[str, FloatArray] = {}
    cameras: dict[str, CameraFrames] = {}
    for key, feature in info.features.items():
        if key in BOOK_KEEPING:
            continue
        if feature.dtype == "video":
            cameras[key] = _video_for(
                root,
                info,
                index,
                row,
                key,
                rows=rows,
                max_pixels=max_pixels,
                rotate=rotate,
                problems=problems,
                name=name,
            )
            continue
        if key not in table.column_names:
            continue
        if feature.dtype == "image":
            column = table.column(key).combine_chunks()
            values = column.to_pylist()
            blobs = [v.get("bytes") if isinstance(v, dict) else v for v in values]
            ordered = [blobs[i] for i in order] if order is not None else blobs
            size = declared_size(ordered[0]) if ordered and ordered[0] else None
            cameras[key] = CameraFrames(
                feature=key,
                count=rows,
                width=None if size is None else size[0],
                height=None if size is None else size[1],
                open=lambda ordered=ordered: _image_frames(ordered, max_pixels, rotate),  # type: ignore[misc]
                where=relative,
            )
            continue
        if feature.dtype not in NUMERIC_DTYPES:
            continue
        values_2d = _numeric(table.column(key), feature, rows)
        columns[key] = values_2d[order] if order is not None else values_2d
    tasks = row.get("tasks")
    instruction = (
        tasks[0] if isinstance(tasks, list) and tasks and isinstance(tasks[0], str) else None
    )
    return EpisodeData(
        container=root,
        member=member,
        format=info.log_format,
        fps=info.fps,
        times_s=times,
        features=info.features,
        columns=columns,
        cameras=cameras,
        instruction=instruction,
        problems=problems,
    )


def _video_for(
    root: Path,
    info: LeRobotInfo,
    index: int,
    row: Mapping[str, Any],
    key: str,
    *,
    rows: int,
    max_pixels: int,
    rotate: bool,
    problems: list[Problem],
    name: str,
) -> CameraFrames:
    template = info.video_path or (V3_VIDEO_PATH if info.version == "v3.0" else V21_VIDEO_PATH)
    what = f"episode {index}, video {key}"
    if info.version == "v3.0":
        chunk = _int(row, f"videos/{key}/chunk_index", what=what)
        file = _int(row, f"videos/{key}/file_index", what=what)
        start = row.get(f"videos/{key}/from_timestamp", 0.0)
        end = row.get(f"videos/{key}/to_timestamp")
        if not isinstance(start, int | float) or not math.isfinite(start) or start < 0:
            msg = f"{what}: from_timestamp {start!r} is not a finite time"
            raise DatasetError(msg)
        if end is not None and (not isinstance(end, int | float) or not math.isfinite(end)):
            msg = f"{what}: to_timestamp {end!r} is not a finite time"
            raise DatasetError(msg)
        relative = _safe_relative(template, video_key=key, chunk_index=chunk, file_index=file)
        start_s, end_s = float(start), None if end is None else float(end)
    else:
        relative = _safe_relative(
            template, video_key=key, episode_chunk=index // info.chunks_size, episode_index=index
        )
        start_s, end_s = 0.0, None
    return _video_camera(
        root,
        relative,
        key,
        start_s=start_s,
        end_s=end_s,
        fps=info.fps,
        rows=rows,
        max_pixels=max_pixels,
        rotate=rotate,
        problems=problems,
        name=name,
    )
