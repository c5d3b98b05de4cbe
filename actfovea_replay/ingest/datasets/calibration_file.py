"""``<dataset>.calibration.yaml``: camera intrinsics and extrinsics a dataset does not carry.

::

    robot_base: {frame: panda_link0, translation: [0, 0, 0], rotation_xyzw: [0, 0, 0, 1]}
    cameras:
      agentview:
        width: 128
        height: 128
        k: [fx, 0, cx, 0, fy, cy, 0, 0, 1]
        distortion_model: plumb_bob     # optional
        d: [0, 0, 0, 0, 0]              # optional
        parent: world                   # the world frame, or a robot link (a wrist camera)
        translation: [x, y, z]          # parent -> <view>_optical_frame (REP-103 optical axes)
        rotation_xyzw: [x, y, z, w]

It becomes the ``camera_info`` and ``tf_static`` messages a ROS log would carry.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from actfovea_replay.errors import ConfigError
from actfovea_replay.textfiles import TextFileError, parse_yaml, read_text

_CAMERA_KEYS = frozenset(
    {"width", "height", "k", "distortion_model", "d", "parent", "translation", "rotation_xyzw"}
)


@dataclass(frozen=True, slots=True, kw_only=True)
class CameraEntry:
    """One camera of a calibration file."""

    view: str
    width: int
    height: int
    k: tuple[float, ...]
    distortion_model: str
    d: tuple[float, ...]
    parent: str | None
    translation: tuple[float, ...] | None
    rotation_xyzw: tuple[float, ...] | None


@dataclass(frozen=True, slots=True, kw_only=True)
class CalibrationFile:
    """A parsed calibration file."""

    source: str
    cameras: Mapping[str, CameraEntry]
    base_frame: str | None = None
    base_translation: tuple[float, ...] = (0.0, 0.0, 0.0)
    base_rotation_xyzw: tuple[float, ...] = (0.0, 0.0, 0.0, 1.0)
    # Per episode (``ep3``, ``demo_3``): a calibration of its own (a camera moved between
    # episodes), replacing the shared one for that episode.
    episodes: Mapping[str, CalibrationFile] = field(default_factory=dict)

    def for_member(self, member: str) -> CalibrationFile:
        """The calibration of episode ``member``."""
        return self.episodes.get(member, self)


def _floats(value: object, count: int, where: str) -> tuple[float, ...]:
    if (
        not isinstance(value, list)
        or len(value) != count
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        or not all(math.isfinite(float(v)) for v in value)
    ):
        msg = f"{where}: expected {count} finite numbers"
        raise ConfigError(msg)
    return tuple(float(v) for v in value)


def parse_calibration(document: object, *, source: str, nested: bool = False) -> CalibrationFile:
    """A calibration document, checked (:class:`ConfigError` names the key)."""
    allowed = {"cameras", "robot_base"} | (set() if nested else {"episodes"})
    if not isinstance(document, Mapping) or set(document) - allowed:
        msg = f"{source}: a calibration file holds 'cameras', 'robot_base' and 'episodes'"
        raise ConfigError(msg)
    episodes: dict[str, CalibrationFile] = {}
    raw_episodes = document.get("episodes") or {}
    if not isinstance(raw_episodes, Mapping):
        msg = f"{source}: episodes maps an episode (ep3, demo_3) to its calibration"
        raise ConfigError(msg)
    for member, inner in raw_episodes.items():
        episodes[str(member)] = parse_calibration(
            inner, source=f"{source}: episodes.{member}", nested=True
        )
    cameras: dict[str, CameraEntry] = {}
    raw_cameras = document.get("cameras") or {}
    if not isinstance(raw_cameras, Mapping):
        msg = f"{source}: cameras maps a view name to its calibration"
        raise ConfigError(msg)
    for view, spec in raw_cameras.items():
        where = f"{source}: cameras.{view}"
        if not isinstance(spec, Mapping) or set(spec) - _CAMERA_KEYS:
            msg = f"{where}: keys are {sorted(_CAMERA_KEYS)}"
            raise ConfigError(msg)
        width, height = spec.get("width"), spec.get("height")
        if not all(
            isinstance(v, int) and not isinstance(v, bool) and 0 < v <= 65535
            for v in (width, height)
        ):
            msg = f"{where}: width and height are integers in [1, 65535]"
            raise ConfigError(msg)
        assert isinstance(width, int) and isinstance(height, int)
        d = spec.get("d") or []
        parent = spec.get("parent")
        has_pose = parent is not None
        if has_pose and not isinstance(parent, str):
            msg = f"{where}: parent is a frame name"
            raise ConfigError(msg)
        cameras[str(view)] = CameraEntry(
            view=str(view),
            width=width,
            height=height,
            k=_floats(spec.get("k"), 9, f"{where}.k"),
            distortion_model=str(spec.get("distortion_model", "plumb_bob" if d else "")),
            d=_floats(d, len(d), f"{where}.d")
            if isinstance(d, list)
            else _floats(d, 5, f"{where}.d"),
            parent=parent if isinstance(parent, str) else None,
            translation=_floats(spec.get("translation"), 3, f"{where}.translation")
            if has_pose
            else None,
            rotation_xyzw=_floats(spec.get("rotation_xyzw"), 4, f"{where}.rotation_xyzw")
            if has_pose
            else None,
        )
    base = document.get("robot_base")
    if base is None:
        return CalibrationFile(source=source, cameras=cameras, episodes=episodes)
    if not isinstance(base, Mapping) or not isinstance(base.get("frame"), str):
        msg = f"{source}: robot_base is {{frame, translation, rotation_xyzw}}"
        raise ConfigError(msg)
    return CalibrationFile(
        source=source,
        cameras=cameras,
        base_frame=str(base["frame"]),
        base_translation=_floats(
            base.get("translation", [0, 0, 0]), 3, f"{source}: robot_base.translation"
        ),
        base_rotation_xyzw=_floats(
            base.get("rotation_xyzw", [0, 0, 0, 1]), 4, f"{source}: robot_base.rotation_xyzw"
        ),
        episodes=episodes,
    )


def load_calibration_file(path: Path) -> CalibrationFile:
    """A calibration sidecar."""
    try:
        document = parse_yaml(read_text(path))
    except TextFileError as err:
        msg = f"cannot read calibration: {err}"
        raise ConfigError(msg, file=path.name) from err
    return parse_calibration(document, source=f"sidecar {path.name}")


def calibration_document(calibration: CalibrationFile) -> dict[str, Any]:
    """The YAML document of ``calibration`` (what ``convert`` writes)."""
    cameras: dict[str, Any] = {}
    for view, entry in sorted(calibration.cameras.items()):
        spec: dict[str, Any] = {
            "width": entry.width,
            "height": entry.height,
            "k": list(entry.k),
            "distortion_model": entry.distortion_model,
            "d": list(entry.d),
        }
        if entry.parent is not None and entry.translation and entry.rotation_xyzw:
            spec.update(
                parent=entry.parent,
                translation=list(entry.translation),
                rotation_xyzw=list(entry.rotation_xyzw),
            )
        cameras[view] = spec
    document: dict[str, Any] = {"cameras": cameras}
    if calibration.base_frame is not None:
        document["robot_base"] = {
            "frame": calibration.base_frame,
            "translation": list(calibration.base_translation),
            "rotation_xyzw": list(calibration.base_rotation_xyzw),
        }
    if calibration.episodes:
        document["episodes"] = {
            member: calibration_document(inner)
            for member, inner in sorted(calibration.episodes.items())
        }
    return document
