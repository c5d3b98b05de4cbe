"""Forward kinematics of a URDF robot through pytorch-kinematics (the ``[torch]`` extra).

Same interface as :class:`~actfovea_replay.kinematics.mujoco_backend.MujocoKinematics` for
poses (``link_pose``, ``link_poses``, ``forward_kinematics``); no Jacobians. pytorch-kinematics
and torch are imported when an instance is built, never at package import time, and a missing
extra raises :class:`~actfovea_replay.errors.OptionalDependencyError` naming
``pip install 'actfovea-replay[torch]'``.

The chain is built from the geometry-stripped URDF without ``<mimic>`` tags, so every moving
joint is a chain parameter; this module fills mimic joints from their masters
(``q = multiplier * q_master + offset``) and leaves undriven joints at 0, like the MuJoCo
backend. Computation is float64 on ``device`` (CPU by default). Note that some
pytorch-kinematics releases build joint offsets in float32 before the cast to float64, so
agreement with the MuJoCo backend is about 1e-6 m / rad, not machine precision.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from actfovea_replay._optional import require_package
from actfovea_replay.kinematics.urdf import (
    RobotDescription,
    UrdfError,
    load_urdf,
    strip_geometry,
)

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

__all__ = ["TorchKinematics"]

_PURPOSE = "the 'torch' kinematics backend"


class TorchKinematics:
    """Batched forward kinematics of one URDF robot, computed by pytorch-kinematics.

    Args:
        urdf: the URDF text, or an already loaded :class:`RobotDescription`.
        source: where the URDF text came from (for error messages; ignored for a description).
        joint_names: which actuated joints the columns of ``q`` are, in that order. ``None``
            means all of ``description.joint_names``. Others stay at 0.
        device: torch device for the computation (``"cpu"``, ``"cuda"``, ...).

    Raises:
        OptionalDependencyError: pytorch-kinematics (or torch) is not installed.
        UrdfError: the URDF is invalid or a requested joint is not an actuated joint.
    """

    def __init__(
        self,
        urdf: str | RobotDescription,
        *,
        source: str = "<urdf>",
        joint_names: Sequence[str] | None = None,
        device: str = "cpu",
    ) -> None:
        pk = require_package("pytorch_kinematics", extra="torch", purpose=_PURPOSE)
        self._torch: Any = require_package("torch", extra="torch", purpose=_PURPOSE)
        desc = urdf if isinstance(urdf, RobotDescription) else load_urdf(urdf, source=source)
        self._description = desc
        self._joint_names = desc.resolve_joint_names(joint_names)
        self._device = device
        stripped = strip_geometry(desc.xml, source=desc.source)
        try:
            chain = pk.build_chain_from_urdf(stripped)
        except Exception as err:  # third-party parser: any failure means an unusable URDF
            msg = f"pytorch-kinematics could not build a chain: {type(err).__name__}: {err}"
            raise UrdfError(msg, file=desc.source) from err
        self._chain: Any = chain.to(dtype=self._torch.float64, device=device)
        self._frames = self._map_frames()
        self._build_parameter_map()

    def _map_frames(self) -> dict[str, str]:
        """URDF link name -> chain frame name (older releases suffix ``_frame``)."""
        frames = set(self._chain.get_frame_names(exclude_fixed=False))
        mapping: dict[str, str] = {}
        for link in self._description.links:
            for candidate in (link, f"{link}_frame"):
                if candidate in frames:
                    mapping[link] = candidate
                    break
            else:
                msg = f"link '{link}' has no frame in the pytorch-kinematics chain"
                raise UrdfError(msg, file=self._description.source)
        return mapping

    def _build_parameter_map(self) -> None:
        """How to fill each chain parameter: from a column of q, from a mimic, or a constant."""
        desc = self._description
        params = [str(name) for name in self._chain.get_joint_parameter_names()]
        column = {name: i for i, name in enumerate(self._joint_names)}
        source_col = np.full(len(params), -1, dtype=np.intp)
        gain = np.zeros(len(params), dtype=np.float64)
        offset = np.zeros(len(params), dtype=np.float64)
        for k, name in enumerate(params):
            mimic = desc.mimic_joints.get(name)
            if name in column:
                source_col[k], gain[k] = column[name], 1.0
            elif mimic is not None:
                offset[k] = mimic.offset
                if mimic.joint in column:
                    source_col[k], gain[k] = column[mimic.joint], mimic.multiplier
        self._param_col = source_col
        self._param_gain = gain
        self._param_offset = offset

    @property
    def description(self) -> RobotDescription:
        """The parsed URDF."""
        return self._description

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the columns of ``q``, in order."""
        return self._joint_names

    @property
    def link_names(self) -> tuple[str, ...]:
        """Every URDF link (all of them can be queried)."""
        return self._description.links

    @property
    def chain(self) -> Any:
        """The underlying ``pytorch_kinematics.Chain`` (float64)."""
        return self._chain

    def _check_q(self, q: ArrayLike, *, batched: bool) -> NDArray[np.float64]:
        arr = np.asarray(q, dtype=np.float64)
        n = len(self._joint_names)
        if arr.ndim != (2 if batched else 1) or arr.shape[-1] != n:
            shape = "(N, n_joints)" if batched else "(n_joints,)"
            msg = (
                f"q must have shape {shape} with n_joints={n} ({', '.join(self._joint_names)}), "
                f"got shape {arr.shape}"
            )
            raise ValueError(msg)
        return arr

    def _parameters(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N, n_params) chain parameters for (N, n_joints) ``q``."""
        values = np.tile(self._param_offset, (q.shape[0], 1))
        driven = self._param_col >= 0
        values[:, driven] += q[:, self._param_col[driven]] * self._param_gain[driven]
        return values

    def forward_kinematics(
        self, q: ArrayLike, links: Sequence[str] | None = None
    ) -> dict[str, NDArray[np.float64]]:
        """Poses of several links.

        Args:
            q: (N, n_joints) joint positions [rad or m], columns as :attr:`joint_names`.
            links: link names; ``None`` means every link of the URDF.

        Returns:
            link name -> (N, 4, 4) float64 poses in the root link frame [m].
        """
        if isinstance(links, str):
            msg = f"links must be a sequence of link names, not the string {links!r}"
            raise TypeError(msg)
        names = tuple(self._description.links if links is None else links)
        for name in names:
            self._description.check_link(name)
        arr = self._check_q(q, batched=True)
        if arr.shape[0] == 0:
            return {name: np.zeros((0, 4, 4), dtype=np.float64) for name in names}
        torch = self._torch
        th = torch.as_tensor(self._parameters(arr), dtype=torch.float64, device=self._device)
        frames = [self._frames[name] for name in names]
        indices = self._chain.get_frame_indices(*frames)
        with torch.no_grad():
            result = self._chain.forward_kinematics(th, frame_indices=indices)
        return {
            name: np.asarray(
                result[frame].get_matrix().detach().cpu().numpy(), dtype=np.float64
            ).reshape(arr.shape[0], 4, 4)
            for name, frame in zip(names, frames, strict=True)
        }

    def link_poses(self, q: ArrayLike, link: str) -> NDArray[np.float64]:
        """(N, 4, 4) float64 poses of ``link`` in the root link frame for (N, n_joints) ``q``."""
        return self.forward_kinematics(q, [link])[link]

    def link_pose(self, q: ArrayLike, link: str) -> NDArray[np.float64]:
        """(4, 4) pose of ``link`` at one configuration ``q`` of shape (n_joints,)."""
        poses = self.link_poses(self._check_q(q, batched=False)[None, :], link)
        return poses.reshape(4, 4)
