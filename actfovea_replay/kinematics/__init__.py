"""Robot kinematics from URDF: link poses (and Jacobians) for batches of joint positions.

Pick a backend by name with :func:`make_kinematics`:

* ``"mujoco"`` (default, always installed): :class:`MujocoKinematics`, poses and Jacobians.
* ``"torch"`` (the ``[torch]`` extra): :class:`~actfovea_replay.kinematics.torch_backend.
  TorchKinematics` through pytorch-kinematics, poses only. Imported only when asked for.

Every backend satisfies :class:`Kinematics`: ``q`` is an (N, n_joints) float64 array whose
columns are ``joint_names`` (the URDF's actuated joints unless the caller picked a subset), and
poses are (N, 4, 4) float64 transforms of a link frame in the URDF root link frame [m, rad].
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from actfovea_replay.errors import UsageError
from actfovea_replay.kinematics.mujoco_backend import MujocoKinematics
from actfovea_replay.kinematics.urdf import (
    JointSpec,
    Mimic,
    RobotDescription,
    UrdfError,
    load_urdf,
    strip_geometry,
)

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import ArrayLike, NDArray

__all__ = [
    "BACKENDS",
    "JointSpec",
    "Kinematics",
    "Mimic",
    "MujocoKinematics",
    "RobotDescription",
    "UrdfError",
    "load_urdf",
    "make_kinematics",
    "strip_geometry",
]


@runtime_checkable
class Kinematics(Protocol):
    """What every kinematics backend offers."""

    @property
    def description(self) -> RobotDescription:
        """The parsed URDF."""
        ...

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the columns of ``q``, in order."""
        ...

    @property
    def link_names(self) -> tuple[str, ...]:
        """Every link that can be queried."""
        ...

    def link_pose(self, q: ArrayLike, link: str) -> NDArray[np.float64]:
        """(4, 4) pose of ``link`` in the root link frame for ``q`` of shape (n_joints,)."""
        ...

    def link_poses(self, q: ArrayLike, link: str) -> NDArray[np.float64]:
        """(N, 4, 4) poses of ``link`` in the root link frame for ``q`` of shape (N, n_joints)."""
        ...

    def forward_kinematics(
        self, q: ArrayLike, links: Sequence[str] | None = None
    ) -> dict[str, NDArray[np.float64]]:
        """link -> (N, 4, 4) poses for ``q`` of shape (N, n_joints); ``None`` = every link."""
        ...


def _make_mujoco(
    urdf: str | RobotDescription, source: str, joint_names: Sequence[str] | None
) -> Kinematics:
    return MujocoKinematics(urdf, source=source, joint_names=joint_names)


def _make_torch(
    urdf: str | RobotDescription, source: str, joint_names: Sequence[str] | None
) -> Kinematics:
    from actfovea_replay.kinematics.torch_backend import TorchKinematics

    return TorchKinematics(urdf, source=source, joint_names=joint_names)


BACKENDS: dict[str, Callable[[str | RobotDescription, str, Sequence[str] | None], Kinematics]] = {
    "mujoco": _make_mujoco,
    "torch": _make_torch,
}
"""Backend name -> factory ``(urdf, source, joint_names) -> Kinematics``."""


def make_kinematics(
    urdf_xml: str | RobotDescription,
    *,
    backend: str = "mujoco",
    source: str = "<urdf>",
    joint_names: Sequence[str] | None = None,
) -> Kinematics:
    """Build the kinematics backend called ``backend`` for a URDF.

    Args:
        urdf_xml: the URDF text (or an already loaded :class:`RobotDescription`).
        backend: ``"mujoco"`` or ``"torch"`` (see :data:`BACKENDS`).
        source: where the URDF came from, for error messages.
        joint_names: the columns of ``q`` (``None`` = every actuated joint, URDF order).

    Raises:
        UsageError: ``backend`` is not a known backend name.
        UrdfError: the URDF is unusable.
        OptionalDependencyError: the backend's extra is not installed.
    """
    factory = BACKENDS.get(backend)
    if factory is None:
        msg = f"unknown kinematics backend '{backend}'; choose one of {', '.join(BACKENDS)}"
        raise UsageError(msg)
    return factory(urdf_xml, source, joint_names)
