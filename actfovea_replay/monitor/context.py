"""What the monitor knows about a log before its first step: cameras, robot, policy (pure).

Built once per log from the episode model's calibration and policy metadata; never reads files
(the capsules of the URDF's meshes arrive in the calibration, fitted by ``ingest/meshes.py``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.kinematics import Kinematics, UrdfError, make_kinematics
from actfovea_replay.model.calibration import Calibration
from actfovea_replay.model.messages import FloatArray, frozen_array
from actfovea_replay.model.policy import PolicyMetadata
from actfovea_replay.model.robot_geometry import Capsule


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class CameraModel:
    """A calibrated camera: pinhole K, distortion, and its pose (fixed or on a robot link).

    ``parent_from_optical`` is T_parent_optical; ``parent_frame`` is the world frame for a fixed
    camera and a URDF link for an arm-mounted one (whose pose then follows forward kinematics).
    """

    view: str
    width: int
    height: int
    k: FloatArray
    distortion: FloatArray
    parent_frame: str
    on_robot_link: bool
    parent_from_optical: FloatArray


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class MonitorContext:
    """Everything static the monitor needs; cameras without calibration map to ``None``.

    ``kinematics`` is ``None`` when the log has no usable URDF; ``world_from_base`` is the robot
    base in the world frame (identity when /tf_static does not say).
    """

    views: tuple[str, ...]
    cameras: Mapping[str, CameraModel | None]
    kinematics: Kinematics | None
    tcp_link: str | None
    world_from_base: FloatArray
    policy: PolicyMetadata
    control_period_ns: int | None
    notes: tuple[str, ...] = ()
    # The URDF text, for the robot's silhouette (primitive geometry); None when not logged.
    urdf_xml: str | None = None
    # Capsules fitted to the URDF's meshes (link frames), read outside the monitor.
    mesh_capsules: tuple[Capsule, ...] = ()


def _camera_model(calibration: Calibration, view: str) -> CameraModel | None:
    camera = calibration.cameras.get(view)
    if camera is None or camera.intrinsics is None or camera.extrinsics is None:
        return None
    intrinsics = camera.intrinsics
    distortion = np.asarray(intrinsics.distortion, dtype=np.float64)
    if intrinsics.distortion_model not in ("plumb_bob", "rational_polynomial", ""):
        distortion = np.zeros(0)  # unknown model: project as pinhole rather than misapply it
    return CameraModel(
        view=view,
        width=intrinsics.width,
        height=intrinsics.height,
        k=intrinsics.k,
        distortion=frozen_array(distortion),
        parent_frame=camera.extrinsics.parent_frame,
        on_robot_link=camera.extrinsics.on_robot_link,
        parent_from_optical=camera.extrinsics.parent_from_optical,
    )


def build_context(
    *,
    views: tuple[str, ...],
    calibration: Calibration,
    policy: PolicyMetadata,
    config: ActFoveaConfig,
) -> MonitorContext:
    """The monitor context of a log (kinematics built from its URDF where it has one).

    The tcp (gripper pinch center) is the policy's ``ee_link``, else the first of
    ``kinematics.tcp_link_candidates`` the URDF has, else the URDF's own end-effector guess.
    """
    notes: list[str] = []
    kinematics: Kinematics | None = None
    tcp_link: str | None = None
    if calibration.urdf_xml is not None:
        try:
            kinematics = make_kinematics(
                calibration.urdf_xml,
                backend=config.kinematics.backend,
                source=calibration.urdf_source,
            )
        except UrdfError as err:
            notes.append(f"no kinematics: {err.message}")
    else:
        notes.append("no URDF: contact centers come from /ee_pose or image-plane tracking")
    if kinematics is not None:
        links = set(kinematics.link_names)
        candidates = [policy.ee_link, *config.kinematics.tcp_link_candidates]
        tcp_link = next((c for c in candidates if c is not None and c in links), None)
        if tcp_link is None:
            tcp_link = kinematics.description.ee_link
    cameras = {view: _camera_model(calibration, view) for view in views}
    for view, model in cameras.items():
        if model is None:
            notes.append(f"camera {view}: no intrinsics or extrinsics; projection unavailable")
    world_from_base = (
        np.eye(4) if calibration.world_from_base is None else calibration.world_from_base
    )
    period = None if policy.control_hz is None else round(1e9 / policy.control_hz)
    return MonitorContext(
        views=views,
        cameras=cameras,
        kinematics=kinematics,
        tcp_link=tcp_link,
        world_from_base=frozen_array(world_from_base),
        policy=policy,
        control_period_ns=period,
        notes=tuple(notes),
        urdf_xml=calibration.urdf_xml,
        mesh_capsules=calibration.meshes.capsules,
    )


def missing_joints(context: MonitorContext, names: Sequence[str]) -> tuple[str, ...]:
    """The URDF's moving joints (mimic joints aside) that a joint state naming ``names``
    lacks: forward kinematics needs every one of them, so one missing means no kinematics."""
    kinematics = context.kinematics
    if kinematics is None:
        return ()
    present = set(names)
    absent = (kinematics.description.joint(n) for n in kinematics.joint_names if n not in present)
    return tuple(spec.name for spec in absent if spec.mimic is None and spec.is_moving)
