"""``actfovea convert``: readable logs written as a dataset (LeRobot v3.0 with MP4, or HDF5).

Each LOG becomes one episode: per step its frames (the latest of each camera), the joint
state (``observation.state``, named), the logged end-effector pose when there is one
(``observation.ee_pose``: position and quaternion x, y, z, w), the executed action and the
chunk in force (``actfovea.action_chunk`` [horizon, action] with ``actfovea.chunk_step``, the
step it arrived at). ``timestamp`` is the step's log time from the first step. Beside the data:
a roles sidecar naming those features, the log's policy metadata, its URDF (``robot.urdf``)
and, unless ``calibration`` is off, its cameras' intrinsics and extrinsics
(``calibration.yaml``), as real datasets lack them.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from actfovea_replay.errors import ActFoveaError, UsageError
from actfovea_replay.ingest.datasets.calibration_file import (
    CalibrationFile,
    CameraEntry,
    calibration_document,
)
from actfovea_replay.ingest.load import EpisodeSource, LoadOptions
from actfovea_replay.ingest.writers.datasets import (
    CHUNK_FEATURE,
    CHUNK_STEP_FEATURE,
    EpisodeArrays,
    write_hdf5,
    write_lerobot,
    yaml_text,
)
from actfovea_replay.model.calibration import Calibration, matrix_to_quaternion_xyzw
from actfovea_replay.model.episode import Step
from actfovea_replay.model.messages import FloatArray, UInt8Array

FORMATS = ("lerobot", "hdf5")


@dataclass(slots=True, kw_only=True)
class ConvertResult:
    """What was written, and what could not be carried over."""

    output: Path
    episodes: int
    steps: int
    notes: list[str] = field(default_factory=list)


@dataclass(slots=True)
class _Collector:
    views: tuple[str, ...]
    first_ns: int | None = None
    times: list[float] = field(default_factory=list)
    joint_names: tuple[str, ...] | None = None
    joints: list[FloatArray] = field(default_factory=list)
    ee: list[FloatArray] = field(default_factory=list)
    has_ee: bool = False
    actions: list[FloatArray] = field(default_factory=list)
    chunk_shape: tuple[int, int] | None = None
    chunks: list[FloatArray] = field(default_factory=list)
    chunk_steps: list[int] = field(default_factory=list)
    frames: dict[str, list[UInt8Array]] = field(default_factory=dict)
    skipped: int = 0
    chunk_dropped: int = 0

    def add(self, step: Step) -> None:
        images = {view: step.images.get(view) for view in self.views}
        if any(image is None for image in images.values()) and not self.times:
            self.skipped += 1  # before every camera's first frame: not a row of a dataset
            return
        row = len(self.times)
        if self.first_ns is None:
            self.first_ns = step.t_ns
        self.times.append((step.t_ns - self.first_ns) / 1e9)
        for view, image in images.items():
            frames = self.frames.setdefault(view, [])
            frames.append(image.rgb() if image is not None else frames[-1])
        joint = step.joint_state
        if self.joint_names is None and joint is not None:
            self.joint_names = joint.names
        values = np.full(len(self.joint_names or ()), np.nan)
        if joint is not None and self.joint_names is not None:
            index = {name: i for i, name in enumerate(joint.names)}
            for column, name in enumerate(self.joint_names):
                position = index.get(name)
                if position is not None and position < joint.positions.size:
                    values[column] = joint.positions[position]
        self.joints.append(values)
        pose = step.ee_pose
        if pose is not None:
            self.has_ee = True
            self.ee.append(np.concatenate([pose.position, pose.orientation_xyzw]))
        else:
            self.ee.append(np.full(7, np.nan))
        self.actions.append(np.asarray(step.action.action, dtype=np.float64))
        chunk = step.chunk
        previous = self.chunk_steps[-1] if self.chunk_steps else -1
        if chunk is None:
            self.chunk_steps.append(previous)
            self.chunks.append(self.chunks[-1] if self.chunks else np.zeros(0))
            return
        actions = np.asarray(chunk.message.actions, dtype=np.float64)
        shape = (int(actions.shape[0]), int(actions.shape[1]))
        if self.chunk_shape is None:
            self.chunk_shape = shape
        arrived = max(chunk.query_step - self.skipped, 0)
        if shape != self.chunk_shape:
            self.chunk_dropped += int(arrived == row)
            self.chunk_steps.append(previous)
            self.chunks.append(self.chunks[-1] if self.chunks else np.zeros(0))
            return
        self.chunk_steps.append(min(arrived, row))
        self.chunks.append(actions.reshape(-1))

    def arrays(self, instruction: str) -> EpisodeArrays:
        if not self.times:
            msg = "no step with a frame of every camera"
            raise ActFoveaError(msg)
        columns: dict[str, FloatArray] = {}
        names: dict[str, tuple[str, ...]] = {}
        shapes: dict[str, tuple[int, ...]] = {}
        if self.joint_names:
            columns["observation.state"] = np.stack(self.joints)
            names["observation.state"] = self.joint_names
        if self.has_ee:
            columns["observation.ee_pose"] = np.stack(self.ee)
            names["observation.ee_pose"] = ("x", "y", "z", "qx", "qy", "qz", "qw")
        widths = {a.size for a in self.actions}
        if len(widths) != 1:
            msg = "actions of different widths"
            raise ActFoveaError(msg)
        columns["action"] = np.stack(self.actions)
        if self.chunk_shape is not None:
            size = self.chunk_shape[0] * self.chunk_shape[1]
            filled = [c if c.size == size else np.zeros(size) for c in self.chunks]
            columns[CHUNK_FEATURE] = np.stack(filled)
            shapes[CHUNK_FEATURE] = self.chunk_shape
            columns[CHUNK_STEP_FEATURE] = np.asarray(self.chunk_steps, dtype=np.float64)[:, None]
        return EpisodeArrays(
            times_s=np.asarray(self.times),
            columns=columns,
            names=names,
            shapes=shapes,
            frames=self.frames,
            instruction=instruction,
        )


def _calibration_file(calibration: Calibration) -> CalibrationFile:
    cameras: dict[str, CameraEntry] = {}
    for view, camera in calibration.cameras.items():
        intrinsics = camera.intrinsics
        if intrinsics is None:
            continue
        extrinsics = camera.extrinsics
        parent = translation = rotation = None
        if extrinsics is not None:
            matrix = np.asarray(extrinsics.parent_from_optical)
            parent = extrinsics.parent_frame
            translation = tuple(float(v) for v in matrix[:3, 3])
            rotation = tuple(float(v) for v in matrix_to_quaternion_xyzw(matrix[:3, :3]))
        cameras[view] = CameraEntry(
            view=view,
            width=intrinsics.width,
            height=intrinsics.height,
            k=tuple(float(v) for v in np.asarray(intrinsics.k).reshape(-1)),
            distortion_model=intrinsics.distortion_model,
            d=tuple(float(v) for v in np.asarray(intrinsics.distortion).reshape(-1)),
            parent=parent,
            translation=translation,
            rotation_xyzw=rotation,
        )
    base = calibration.world_from_base
    if base is None or calibration.base_frame is None:
        return CalibrationFile(source="convert", cameras=cameras)
    matrix = np.asarray(base)
    return CalibrationFile(
        source="convert",
        cameras=cameras,
        base_frame=calibration.base_frame,
        base_translation=tuple(float(v) for v in matrix[:3, 3]),
        base_rotation_xyzw=tuple(float(v) for v in matrix_to_quaternion_xyzw(matrix[:3, :3])),
    )


def _roles_document(
    episode: EpisodeArrays, to: str, policy: dict[str, Any], urdf: str | None
) -> dict[str, Any]:
    hdf5 = to == "hdf5"
    cameras = {
        view: (f"obs/{view}_rgb" if hdf5 else f"observation.images.{view}")
        for view in episode.frames
    }
    rename = _hdf5_names if hdf5 else (lambda name: name)
    document: dict[str, Any] = {"cameras": cameras, "action": rename("action")}
    if "observation.state" in episode.columns:
        document["joint_state"] = rename("observation.state")
    if "observation.ee_pose" in episode.columns:
        name = rename("observation.ee_pose")
        document["ee_pose"] = {
            "position": f"{name}[0:3]",
            "rotation": f"{name}[3:7]",
            "rotation_format": "quaternion_xyzw",
        }
    if CHUNK_FEATURE in episode.columns:
        document["action_chunk"] = {"feature": CHUNK_FEATURE, "step": CHUNK_STEP_FEATURE}
    if urdf is not None:
        document["urdf"] = urdf
    if policy:
        document["policy"] = policy
    return document


def _hdf5_names(name: str) -> str:
    return {
        "observation.state": "obs/joint_states",
        "observation.ee_pose": "obs/ee_pose",
        "action": "actions",
    }.get(name, name)


def convert_logs(  # noqa: PLR0915 - read every log, then write once
    paths: Sequence[Path],
    output: Path,
    options: LoadOptions | None = None,
    *,
    to: str = "lerobot",
    calibration: bool = True,
    codec: str = "h264",
    version: str = "v3.0",
    images: str = "video",
) -> ConvertResult:
    """Write every log of ``paths`` (one episode each, in order) as one dataset at ``output``.

    Raises :class:`UsageError` for an existing output or options that do not fit, and the
    readers' errors for a log that cannot be read; nothing is written then.
    """
    if to not in FORMATS:
        msg = f"--to {to}: expected one of {', '.join(FORMATS)}"
        raise UsageError(msg)
    if output.exists():
        msg = "the output exists; convert writes a new dataset"
        raise UsageError(msg, file=output.name)
    options = options or LoadOptions()
    episodes: list[EpisodeArrays] = []
    notes: list[str] = []
    fps: float | None = None
    policy: dict[str, Any] = {}
    urdf_xml: str | None = None
    calibrations: list[CalibrationFile] = []
    views: tuple[str, ...] | None = None
    for path in paths:
        with EpisodeSource(path, options) as source:
            if views is None:
                views = source.views
            elif source.views != views:
                msg = f"cameras {list(source.views)} differ from the first log's {list(views)}"
                raise UsageError(msg, file=source.name)
            collector = _Collector(views=source.views)
            for step in source.steps(keep_images=True):
                collector.add(step)
            record = source.policy.to_record()
            instruction = record.pop("instruction", "")
            hz = source.policy.control_hz
            if hz is None and len(collector.times) > 1:
                hz = 1.0 / float(np.median(np.diff(collector.times)))
            fps = fps or hz or 20.0
            for key in ("control_hz", "chunk_horizon"):
                record.pop(key, None)
            policy = policy or {k: _typed(v) for k, v in record.items()}
            urdf_xml = urdf_xml or source.calibration.urdf_xml
            if calibration:
                calibrations.append(_calibration_file(source.calibration))
            if urdf_xml is not None and source.calibration.urdf_xml not in (None, urdf_xml):
                msg = "its URDF differs from the first log's: a dataset has one robot"
                raise UsageError(msg, file=source.name)
            if collector.skipped:
                notes.append(
                    f"{source.name}: {collector.skipped} leading step(s) before every camera's "
                    "first frame left out"
                )
            if collector.chunk_dropped:
                notes.append(
                    f"{source.name}: {collector.chunk_dropped} chunk(s) of another shape left out"
                )
            episodes.append(collector.arrays(instruction))
    if not episodes or fps is None:
        msg = "no log to convert"
        raise UsageError(msg)
    urdf_name = None
    sidecars: dict[str, str] = {}
    stem = output.name if to == "lerobot" else output.stem
    prefix = "" if to == "lerobot" else f"{stem}."
    if urdf_xml is not None:
        urdf_name = "robot.urdf" if to == "lerobot" else f"{stem}.urdf"
        sidecars[urdf_name] = urdf_xml
    roles = _roles_document(episodes[0], to, policy, urdf_name)
    sidecars[f"{prefix}roles.yaml"] = yaml_text(roles)
    calib = _shared_calibration(calibrations, "ep" if to == "lerobot" else "demo_")
    if calib is not None and calib.cameras:
        sidecars[f"{prefix}calibration.yaml"] = yaml_text(calibration_document(calib))
    if to == "lerobot":
        write_lerobot(
            output,
            episodes,
            fps=fps,
            codec=codec,
            version=version,
            images=images,
            sidecars=sidecars,
        )
    else:
        for episode in episodes:
            episode.columns = {_hdf5_names(k): v for k, v in episode.columns.items()}
            episode.names = {_hdf5_names(k): v for k, v in episode.names.items()}
            episode.shapes = {_hdf5_names(k): v for k, v in episode.shapes.items()}
        write_hdf5(output, episodes, fps=fps, sidecars=sidecars)
    return ConvertResult(
        output=output, episodes=len(episodes), steps=sum(e.rows for e in episodes), notes=notes
    )


def _shared_calibration(
    calibrations: list[CalibrationFile], member_prefix: str
) -> CalibrationFile | None:
    """One calibration for all episodes, or the first with one per episode when a camera
    moved between them (the simulator's per-episode camera jitter)."""
    if not calibrations:
        return None
    first = calibrations[0]
    if all(c == first for c in calibrations):
        return first
    episodes = {f"{member_prefix}{i}": c for i, c in enumerate(calibrations)}
    return dataclasses.replace(first, episodes=episodes)


def _typed(value: str) -> Any:
    for kind in (int, float):
        try:
            return kind(value)
        except ValueError:
            continue
    return value
