"""Writing episodes as datasets: LeRobot v3.0 (or v2.1) with MP4 video through PyAV's encoder
(libx264, libsvtav1 or mpeg4, whichever the installed FFmpeg has), or robomimic-style HDF5.

The writer takes plain arrays (:class:`EpisodeArrays`), so ``actfovea convert`` and the tests
build datasets the same way. Output files are written into a new folder (or file) only; an
existing one is refused. Besides the dataset, the sidecars the readers look for are written:
``roles.yaml`` (and ``calibration.yaml``, ``robot.urdf`` when given) inside a LeRobot folder,
``<stem>.roles.yaml`` ... beside an HDF5 file.
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, cast

import numpy as np
import yaml

from actfovea_replay.errors import ActFoveaError, UsageError
from actfovea_replay.model.messages import FloatArray, UInt8Array

#: Codec names per ``--codec``, first available wins.
CODECS: dict[str, tuple[str, ...]] = {
    "h264": ("libx264", "h264", "mpeg4"),
    "av1": ("libsvtav1", "libaom-av1", "av1"),
    "mpeg4": ("mpeg4",),
}
CHUNK_FEATURE = "actfovea.action_chunk"
CHUNK_STEP_FEATURE = "actfovea.chunk_step"


@dataclass(slots=True, kw_only=True)
class EpisodeArrays:
    """One episode to write: a time per row, numeric features, frames per camera view."""

    times_s: FloatArray
    columns: dict[str, FloatArray]
    names: dict[str, tuple[str, ...]] = field(default_factory=dict)
    shapes: dict[str, tuple[int, ...]] = field(default_factory=dict)
    frames: dict[str, list[UInt8Array]] = field(default_factory=dict)
    instruction: str = ""

    @property
    def rows(self) -> int:
        """Rows of the episode."""
        return int(self.times_s.shape[0])


def pick_codec(name: str) -> str:
    """The first encoder of ``--codec name`` the installed FFmpeg has."""
    import av

    for candidate in CODECS.get(name, ()):
        try:
            av.codec.Codec(candidate, "w")
        except Exception:  # PyAV raises UnknownCodecError (not exported on every version)
            continue
        return candidate
    tried = ", ".join(CODECS.get(name, ()))
    msg = f"--codec {name}: no encoder for it in this FFmpeg (tried {tried})"
    raise UsageError(msg)


class VideoFile:
    """One MP4 file, its frames appended episode after episode (pts = frame number)."""

    def __init__(self, path: Path, *, codec: str, fps: float, width: int, height: int) -> None:
        import av

        if width % 2 or height % 2:
            msg = f"frames of {width}x{height}: yuv420p video needs even sides"
            raise ActFoveaError(msg)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self.fps = fps
        self.frames = 0
        self.container = av.open(str(path), mode="w")
        rate = Fraction(fps).limit_denominator(1001)
        self.stream: Any = cast(Any, self.container.add_stream(codec, rate=rate))
        self.stream.width = width
        self.stream.height = height
        self.stream.pix_fmt = "yuv420p"
        self.stream.codec_context.thread_count = 1  # the same bytes on every run
        options: dict[str, dict[str, str]] = {
            "libx264": {"crf": "12", "g": "2", "preset": "veryfast"},
            "libsvtav1": {"crf": "20", "g": "2", "preset": "10"},
        }
        self.stream.options = options.get(codec, {"g": "2"})
        if codec == "mpeg4":
            self.stream.codec_context.bit_rate = 8_000_000
        self.size = (width, height)

    def append(self, frames: Sequence[UInt8Array]) -> tuple[float, float]:
        """Append ``frames``; their (from, to) time range in the file, in seconds."""
        import av

        start = self.frames
        for rgb in frames:
            if (rgb.shape[1], rgb.shape[0]) != self.size:
                size = f"{self.size[0]}x{self.size[1]}"
                msg = f"a {rgb.shape[1]}x{rgb.shape[0]} frame in a {size} video"
                raise ActFoveaError(msg)
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
            frame.pts = self.frames
            for packet in self.stream.encode(frame):
                self.container.mux(packet)
            self.frames += 1
        return start / self.fps, self.frames / self.fps

    def close(self) -> None:
        """Flush the encoder and close the file."""
        for packet in self.stream.encode(None):
            self.container.mux(packet)
        self.container.close()


def _png(rgb: UInt8Array) -> bytes:
    import cv2

    ok, buffer = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]))
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 image
        msg = "cv2.imencode failed"
        raise ActFoveaError(msg)
    return bytes(buffer.tobytes())


def _feature_spec(name: str, episode: EpisodeArrays, dtype: str) -> dict[str, Any]:
    shape = list(episode.shapes.get(name, (episode.columns[name].shape[1],)))
    names = list(episode.names.get(name, ())) or None
    return {"dtype": dtype, "shape": shape, "names": names}


def _write_parquet(table: Any, path: Path) -> None:
    import pyarrow.parquet as pq

    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path, compression="zstd")


def _table(
    episodes: Sequence[EpisodeArrays],
    first_index: int,
    start_row: int,
    images: dict[str, str],
    fps: float,
) -> Any:
    import pyarrow as pa

    template = episodes[0]
    arrays: dict[str, Any] = {}
    for name in sorted(template.columns):
        dtype = "int64" if name == CHUNK_STEP_FEATURE else "float32"
        values = np.concatenate([e.columns[name] for e in episodes]).astype(dtype)
        if name == CHUNK_STEP_FEATURE:
            arrays[name] = pa.array(values[:, 0])
            continue
        flat = pa.array(values.reshape(-1))
        arrays[name] = pa.FixedSizeListArray.from_arrays(flat, values.shape[1])
    for view, key in images.items():
        blobs = [{"bytes": _png(f), "path": None} for e in episodes for f in e.frames[view]]
        arrays[key] = pa.array(
            blobs, type=pa.struct([("bytes", pa.binary()), ("path", pa.string())])
        )
    lengths = [e.rows for e in episodes]
    arrays["timestamp"] = pa.array(np.concatenate([e.times_s for e in episodes]).astype(np.float32))
    arrays["frame_index"] = pa.array(
        np.concatenate([np.arange(n) for n in lengths]).astype(np.int64)
    )
    arrays["episode_index"] = pa.array(
        np.concatenate([np.full(n, first_index + i) for i, n in enumerate(lengths)]).astype(
            np.int64
        )
    )
    arrays["index"] = pa.array(np.arange(start_row, start_row + sum(lengths), dtype=np.int64))
    arrays["task_index"] = pa.array(np.zeros(sum(lengths), dtype=np.int64))
    del fps
    return pa.table(arrays)


def write_lerobot(  # noqa: PLR0915 - both layouts in one place, as LeRobot documents them
    root: Path,
    episodes: Sequence[EpisodeArrays],
    *,
    fps: float,
    codec: str = "h264",
    version: str = "v3.0",
    images: str = "video",
    sidecars: Mapping[str, str] | None = None,
    image_keys: Mapping[str, str] | None = None,
) -> None:
    """Write ``episodes`` as a LeRobot dataset at ``root`` (a new folder).

    ``images``: ``video`` (MP4, ``codec``) or ``parquet`` (PNG bytes in the table). ``version``
    ``v3.0`` (every episode in one data file and one video per camera) or ``v2.1`` (one of
    each per episode). ``sidecars`` maps a file name inside ``root`` to its text.
    """
    import pyarrow as pa

    if root.exists():
        msg = "the output exists; convert writes a new dataset folder"
        raise UsageError(msg, file=root.name)
    if not episodes:
        msg = "no episode to write"
        raise ActFoveaError(msg)
    template = episodes[0]
    encoder = pick_codec(codec) if images == "video" and template.frames else ""
    views = sorted(template.frames)
    keys = dict(image_keys or {})
    feature_keys = {view: keys.get(view, f"observation.images.{view}") for view in views}
    features: dict[str, Any] = {}
    for name in sorted(template.columns):
        dtype = "int64" if name == CHUNK_STEP_FEATURE else "float32"
        features[name] = _feature_spec(name, template, dtype)
    for view in views:
        height, width = template.frames[view][0].shape[:2]
        features[feature_keys[view]] = {
            "dtype": "video" if images == "video" else "image",
            "shape": [int(height), int(width), 3],
            "names": ["height", "width", "channels"],
        }
        if images == "video":
            features[feature_keys[view]]["info"] = {
                "video.fps": fps,
                "video.codec": encoder,
                "video.pix_fmt": "yuv420p",
                "video.height": int(height),
                "video.width": int(width),
                "video.channels": 3,
            }
    for name, dtype in (
        ("timestamp", "float32"),
        ("frame_index", "int64"),
        ("episode_index", "int64"),
        ("index", "int64"),
        ("task_index", "int64"),
    ):
        features[name] = {"dtype": dtype, "shape": [1], "names": None}
    tasks = sorted({e.instruction for e in episodes})
    root.mkdir(parents=True)
    video_keys = feature_keys if images == "video" else {}
    parquet_keys = feature_keys if images != "video" else {}
    meta_rows: list[dict[str, Any]] = []
    if version == "v3.0":
        videos = {
            view: VideoFile(
                root / "videos" / key / "chunk-000" / "file-000.mp4",
                codec=encoder,
                fps=fps,
                width=template.frames[view][0].shape[1],
                height=template.frames[view][0].shape[0],
            )
            for view, key in video_keys.items()
        }
        start = 0
        for number, episode in enumerate(episodes):
            row: dict[str, Any] = {
                "episode_index": number,
                "tasks": [episode.instruction],
                "length": episode.rows,
                "data/chunk_index": 0,
                "data/file_index": 0,
                "dataset_from_index": start,
                "dataset_to_index": start + episode.rows,
                "meta/episodes/chunk_index": 0,
                "meta/episodes/file_index": 0,
            }
            for view, video in videos.items():
                begin, end = video.append(episode.frames[view])
                key = video_keys[view]
                row.update(
                    {
                        f"videos/{key}/chunk_index": 0,
                        f"videos/{key}/file_index": 0,
                        f"videos/{key}/from_timestamp": begin,
                        f"videos/{key}/to_timestamp": end,
                    }
                )
            meta_rows.append(row)
            start += episode.rows
        for video in videos.values():
            video.close()
        _write_parquet(
            _table(episodes, 0, 0, {v: parquet_keys[v] for v in parquet_keys}, fps),
            root / "data" / "chunk-000" / "file-000.parquet",
        )
        _write_parquet(
            pa.Table.from_pylist(meta_rows),
            root / "meta" / "episodes" / "chunk-000" / "file-000.parquet",
        )
        _write_parquet(
            pa.table(
                {
                    "task_index": pa.array(range(len(tasks)), type=pa.int64()),
                    "task": pa.array(tasks),
                }
            ),
            root / "meta" / "tasks.parquet",
        )
        data_path = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
        video_path = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    else:
        start = 0
        for number, episode in enumerate(episodes):
            for view, key in video_keys.items():
                video = VideoFile(
                    root / "videos" / "chunk-000" / key / f"episode_{number:06d}.mp4",
                    codec=encoder,
                    fps=fps,
                    width=episode.frames[view][0].shape[1],
                    height=episode.frames[view][0].shape[0],
                )
                video.append(episode.frames[view])
                video.close()
            _write_parquet(
                _table([episode], number, start, parquet_keys, fps),
                root / "data" / "chunk-000" / f"episode_{number:06d}.parquet",
            )
            meta_rows.append(
                {"episode_index": number, "tasks": [episode.instruction], "length": episode.rows}
            )
            start += episode.rows
        (root / "meta").mkdir(parents=True, exist_ok=True)
        (root / "meta" / "episodes.jsonl").write_text(
            "".join(json.dumps(r, sort_keys=True) + "\n" for r in meta_rows), encoding="utf-8"
        )
        (root / "meta" / "tasks.jsonl").write_text(
            "".join(json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(tasks)),
            encoding="utf-8",
        )
        data_path = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
        video_path = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
    info = {
        "codebase_version": version,
        "robot_type": None,
        "total_episodes": len(episodes),
        "total_frames": sum(e.rows for e in episodes),
        "total_tasks": len(tasks),
        "chunks_size": 1000,
        "fps": fps,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": data_path,
        "video_path": video_path if video_keys else None,
        "features": features,
    }
    (root / "meta" / "info.json").write_text(json.dumps(info, indent=4) + "\n", encoding="utf-8")
    for name, text in (sidecars or {}).items():
        (root / name).write_text(text, encoding="utf-8")


def write_hdf5(
    path: Path,
    episodes: Sequence[EpisodeArrays],
    *,
    fps: float,
    image_keys: Mapping[str, str] | None = None,
    sidecars: Mapping[str, str] | None = None,
) -> None:
    """Write ``episodes`` as a robomimic-style HDF5 file (``data/demo_N``).

    Numeric features go to ``data/demo_N/<name>`` (``obs/...`` names into ``obs``); frames of
    view V to ``obs/<V>_rgb`` unless ``image_keys`` says otherwise. ``sidecars`` maps a file
    name beside ``path`` to its text.
    """
    import h5py

    if path.exists():
        msg = "the output exists; convert writes a new HDF5 file"
        raise UsageError(msg, file=path.name)
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w", track_order=True) as handle:
        data = handle.create_group("data")
        data.attrs["env_args"] = json.dumps(
            {"env_name": "actfovea", "type": 1, "env_kwargs": {"control_freq": fps}}
        )
        data.attrs["total"] = sum(e.rows for e in episodes)
        for number, episode in enumerate(episodes):
            demo = data.create_group(f"demo_{number}")
            demo.attrs["num_samples"] = episode.rows
            if episode.instruction:
                demo.attrs["instruction"] = episode.instruction
            for name, values in sorted(episode.columns.items()):
                shape = episode.shapes.get(name)
                array = values.reshape(episode.rows, *shape) if shape else values
                dataset = demo.create_dataset(name, data=array)
                names = episode.names.get(name)
                if names:
                    dataset.attrs["names"] = list(names)
            for view, frames in sorted(episode.frames.items()):
                key = (image_keys or {}).get(view, f"obs/{view}_rgb")
                demo.create_dataset(key, data=np.stack(frames).astype(np.uint8))
    for name, text in (sidecars or {}).items():
        (path.parent / name).write_text(text, encoding="utf-8")


def yaml_text(document: Mapping[str, Any]) -> str:
    """A sidecar's YAML (sorted keys)."""
    stream = io.StringIO()
    yaml.safe_dump(dict(document), stream, sort_keys=True, default_flow_style=None)
    return stream.getvalue()
