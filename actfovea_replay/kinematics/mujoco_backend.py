"""Forward kinematics and Jacobians of a URDF robot through MuJoCo.

The URDF is stripped of geometry (:func:`~actfovea_replay.kinematics.urdf.strip_geometry`) and
compiled by MuJoCo's URDF importer with a ``<mujoco><compiler .../></mujoco>`` extension that
turns off static-body fusing (``fusestatic="false"``), so every URDF link, including links hung
on fixed joints such as ``tcp``, stays a MuJoCo body with the URDF link's name. Only
``mj_kinematics`` (and ``mj_comPos`` for Jacobians) is run, never the full ``mj_forward``.

Joint positions map to ``qpos`` by name (``model.joint(name).qposadr``), never by order.
Actuated joints that the caller does not drive stay at 0; mimic joints follow their master
(``q = multiplier * q_master + offset``, with ``q_master = 0`` when the master is not driven).

Poses are (4, 4) float64 homogeneous transforms of the link frame in the URDF root link frame
[m]. An instance owns one ``MjData`` and is not thread-safe: use one instance per thread.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Final
from xml.etree import ElementTree

import mujoco
import numpy as np

from actfovea_replay.kinematics.urdf import (
    RobotDescription,
    UrdfError,
    load_urdf,
    strip_geometry,
)

if TYPE_CHECKING:
    from numpy.typing import ArrayLike, NDArray

__all__ = ["MUJOCO_COMPILER_OPTIONS", "MujocoKinematics", "mujoco_urdf_xml"]

MUJOCO_COMPILER_OPTIONS: Final[dict[str, str]] = {
    "fusestatic": "false",  # keep bodies of fixed-joint links (tcp, flange, ...)
    "discardvisual": "true",
    "balanceinertia": "true",  # tolerate URDF inertias violating the triangle inequality
    "boundmass": "1e-6",  # tolerate massless links (kinematics does not use dynamics)
    "boundinertia": "1e-9",
    "strippath": "false",
}
"""Attributes of the ``<compiler>`` element put into the URDF's ``<mujoco>`` extension."""


def mujoco_urdf_xml(
    urdf_xml: str, *, source: str = "<urdf>", replace_inertials: bool = False
) -> str:
    """The URDF text that :class:`MujocoKinematics` hands to MuJoCo.

    Geometry-stripped (see ``strip_geometry``), with any existing ``<mujoco>`` extension
    replaced by one carrying :data:`MUJOCO_COMPILER_OPTIONS`.
    """
    stripped = strip_geometry(urdf_xml, source=source, replace_inertials=replace_inertials)
    root = ElementTree.fromstring(stripped)
    for element in root.findall("mujoco"):
        root.remove(element)
    extension = ElementTree.Element("mujoco")
    ElementTree.SubElement(extension, "compiler", dict(MUJOCO_COMPILER_OPTIONS))
    root.insert(0, extension)
    return ElementTree.tostring(root, encoding="unicode")


def _compile(description: RobotDescription) -> Any:
    """Compile the MuJoCo model, retrying once with placeholder inertias if MuJoCo rejects
    the URDF's own (kinematics does not depend on them)."""
    first_error: ValueError | None = None
    for replace in (False, True):
        xml = mujoco_urdf_xml(description.xml, source=description.source, replace_inertials=replace)
        try:
            return mujoco.MjModel.from_xml_string(xml)
        except ValueError as err:  # MuJoCo reports compile errors as ValueError
            first_error = first_error or err
    msg = f"MuJoCo could not compile URDF robot '{description.name}': {first_error}"
    raise UrdfError(msg, file=description.source)


class MujocoKinematics:
    """Batched forward kinematics and Jacobians of one URDF robot, computed by MuJoCo.

    Args:
        urdf: the URDF text, or an already loaded :class:`RobotDescription`.
        source: where the URDF text came from (for error messages; ignored for a description).
        joint_names: which actuated joints the columns of ``q`` are, in that order. ``None``
            means all of ``description.joint_names`` (URDF order). Others stay at 0.

    Raises:
        UrdfError: the URDF is invalid, MuJoCo rejects it, a requested joint is not an
            actuated joint, or the compiled model lost a link or joint.
    """

    def __init__(
        self,
        urdf: str | RobotDescription,
        *,
        source: str = "<urdf>",
        joint_names: Sequence[str] | None = None,
    ) -> None:
        desc = urdf if isinstance(urdf, RobotDescription) else load_urdf(urdf, source=source)
        self._description = desc
        self._joint_names = desc.resolve_joint_names(joint_names)
        self._model = _compile(desc)
        self._data = mujoco.MjData(self._model)
        self._body_ids = self._map_bodies()
        self._map_joints()
        self._root_inv = self._root_inverse()

    # ------------------------------------------------------------------ construction helpers

    def _map_bodies(self) -> dict[str, int]:
        model, desc = self._model, self._description
        ids: dict[str, int] = {}
        for link in desc.links:
            body_id = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link))
            if body_id < 0:
                msg = f"link '{link}' has no body in the compiled MuJoCo model"
                raise UrdfError(msg, file=desc.source)
            ids[link] = body_id
        return ids

    def _joint_address(self, name: str) -> tuple[int, int]:
        """(qpos address, dof address) of URDF joint ``name``, checking its MuJoCo type."""
        model, desc = self._model, self._description
        try:
            joint = model.joint(name)
        except KeyError as err:
            msg = f"joint '{name}' has no joint in the compiled MuJoCo model"
            raise UrdfError(msg, file=desc.source) from err
        # mujoco >= 3.12 stores joint types as np.int32: compare as plain ints.
        jtype = int(joint.type[0])
        expected = (
            mujoco.mjtJoint.mjJNT_SLIDE
            if desc.joint(name).type == "prismatic"
            else mujoco.mjtJoint.mjJNT_HINGE
        )
        if jtype != int(expected):
            msg = f"joint '{name}' compiled to MuJoCo joint type {jtype}, expected {int(expected)}"
            raise UrdfError(msg, file=desc.source)
        return int(joint.qposadr[0]), int(joint.dofadr[0])

    def _map_joints(self) -> None:
        model, desc = self._model, self._description
        moving = [j for j in desc.joints if j.is_moving]
        if int(model.nq) != len(moving) or int(model.nv) != len(moving):
            msg = (
                f"compiled MuJoCo model has nq={int(model.nq)}, nv={int(model.nv)} but the URDF "
                f"has {len(moving)} moving joints"
            )
            raise UrdfError(msg, file=desc.source)
        addresses = {j.name: self._joint_address(j.name) for j in moving}
        self._qadr = np.array([addresses[n][0] for n in self._joint_names], dtype=np.intp)
        self._dofadr = np.array([addresses[n][1] for n in self._joint_names], dtype=np.intp)

        self._qpos_default = np.zeros(int(model.nq), dtype=np.float64)
        column = {name: i for i, name in enumerate(self._joint_names)}
        mimic_qadr: list[int] = []
        mimic_dofadr: list[int] = []
        mimic_col: list[int] = []
        mimic_gain: list[float] = []
        mimic_offset: list[float] = []
        for name, mimic in desc.mimic_joints.items():
            qadr, dofadr = addresses[name]
            if mimic.joint in column:
                mimic_qadr.append(qadr)
                mimic_dofadr.append(dofadr)
                mimic_col.append(column[mimic.joint])
                mimic_gain.append(mimic.multiplier)
                mimic_offset.append(mimic.offset)
            else:  # master not driven: it stays at 0, so the mimic joint sits at its offset
                self._qpos_default[qadr] = mimic.offset
        self._mimic_qadr = np.array(mimic_qadr, dtype=np.intp)
        self._mimic_dofadr = np.array(mimic_dofadr, dtype=np.intp)
        self._mimic_col = np.array(mimic_col, dtype=np.intp)
        self._mimic_gain = np.array(mimic_gain, dtype=np.float64)
        self._mimic_offset = np.array(mimic_offset, dtype=np.float64)

    def _root_inverse(self) -> NDArray[np.float64] | None:
        """Inverse pose of the root link body in MuJoCo's world, or None if it is identity."""
        self._data.qpos[:] = self._qpos_default
        mujoco.mj_kinematics(self._model, self._data)
        root = self._body_ids[self._description.root_link]
        pose = np.eye(4)
        pose[:3, :3] = np.asarray(self._data.xmat[root], dtype=np.float64).reshape(3, 3)
        pose[:3, 3] = np.asarray(self._data.xpos[root], dtype=np.float64)
        if np.array_equal(pose, np.eye(4)):
            return None
        inverse = np.eye(4)
        inverse[:3, :3] = pose[:3, :3].T
        inverse[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
        return inverse

    # ------------------------------------------------------------------ properties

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
    def model(self) -> Any:
        """The compiled ``mujoco.MjModel`` (read it, do not modify it)."""
        return self._model

    # ------------------------------------------------------------------ computation

    def _check_q(self, q: ArrayLike, *, batched: bool) -> NDArray[np.float64]:
        arr = np.asarray(q, dtype=np.float64)
        n = len(self._joint_names)
        expected = (-1, n) if batched else (n,)
        if arr.ndim != len(expected) or arr.shape[-1] != n:
            shape = "(N, n_joints)" if batched else "(n_joints,)"
            msg = (
                f"q must have shape {shape} with n_joints={n} ({', '.join(self._joint_names)}), "
                f"got shape {arr.shape}"
            )
            raise ValueError(msg)
        return arr

    def qpos(self, q: ArrayLike) -> NDArray[np.float64]:
        """MuJoCo ``qpos`` rows for joint positions ``q``.

        Args:
            q: (N, n_joints) joint positions [rad or m], columns as :attr:`joint_names`.

        Returns:
            (N, nq) float64, undriven joints at 0 and mimic joints following their masters.
        """
        arr = self._check_q(q, batched=True)
        out = np.tile(self._qpos_default, (arr.shape[0], 1))
        out[:, self._qadr] = arr
        if self._mimic_qadr.size:
            out[:, self._mimic_qadr] = (
                arr[:, self._mimic_col] * self._mimic_gain + self._mimic_offset
            )
        return out

    def _link_ids(self, links: Sequence[str]) -> NDArray[np.intp]:
        if isinstance(links, str):
            msg = f"links must be a sequence of link names, not the string {links!r}"
            raise TypeError(msg)
        return np.array(
            [self._body_ids[self._description.check_link(link)] for link in links],
            dtype=np.intp,
        )

    def _poses(self, q: ArrayLike, body_ids: NDArray[np.intp]) -> NDArray[np.float64]:
        """(N, L, 4, 4) poses of bodies ``body_ids`` in the root link frame."""
        qpos = self.qpos(q)
        n_cfg, n_links = qpos.shape[0], body_ids.shape[0]
        out = np.zeros((n_cfg, n_links, 4, 4), dtype=np.float64)
        out[:, :, 3, 3] = 1.0
        model, data = self._model, self._data
        for i in range(n_cfg):
            data.qpos[:] = qpos[i]
            mujoco.mj_kinematics(model, data)
            out[i, :, :3, :3] = data.xmat[body_ids].reshape(n_links, 3, 3)
            out[i, :, :3, 3] = data.xpos[body_ids]
        if self._root_inv is not None:
            out = self._root_inv @ out
        return out

    def link_poses(self, q: ArrayLike, link: str) -> NDArray[np.float64]:
        """Poses of ``link`` for a batch of configurations.

        Args:
            q: (N, n_joints) joint positions [rad or m], columns as :attr:`joint_names`.
                Non-finite rows give non-finite poses.
            link: a URDF link name.

        Returns:
            (N, 4, 4) float64 link poses in the root link frame [m].
        """
        return self._poses(q, self._link_ids([link]))[:, 0]

    def link_pose(self, q: ArrayLike, link: str) -> NDArray[np.float64]:
        """Pose of ``link`` at one configuration ``q`` of shape (n_joints,): a (4, 4) array."""
        poses = self.link_poses(self._check_q(q, batched=False)[None, :], link)
        return poses.reshape(4, 4)

    def forward_kinematics(
        self, q: ArrayLike, links: Sequence[str] | None = None
    ) -> dict[str, NDArray[np.float64]]:
        """Poses of several links from one kinematics pass per configuration.

        Args:
            q: (N, n_joints) joint positions [rad or m].
            links: link names; ``None`` means every link of the URDF.

        Returns:
            link name -> (N, 4, 4) float64 poses in the root link frame [m].
        """
        if isinstance(links, str):
            msg = f"links must be a sequence of link names, not the string {links!r}"
            raise TypeError(msg)
        names = tuple(self._description.links if links is None else links)
        poses = self._poses(q, self._link_ids(names))
        return {name: poses[:, i] for i, name in enumerate(names)}

    def jacobians(self, q: ArrayLike, link: str) -> NDArray[np.float64]:
        """Geometric Jacobians of ``link``'s origin for a batch of configurations.

        Args:
            q: (N, n_joints) joint positions [rad or m].
            link: a URDF link name.

        Returns:
            (N, 6, n_joints) float64: rows 0-2 map joint velocities to the linear velocity of
            the link origin [m/s], rows 3-5 to the link's angular velocity [rad/s], both
            expressed in the root link frame. A mimic joint's motion is credited to its master.
        """
        qpos = self.qpos(q)
        body_id = int(self._link_ids([link])[0])
        model, data = self._model, self._data
        nv = int(model.nv)
        jacp = np.zeros((3, nv), dtype=np.float64)
        jacr = np.zeros((3, nv), dtype=np.float64)
        out = np.zeros((qpos.shape[0], 6, len(self._joint_names)), dtype=np.float64)
        for i in range(qpos.shape[0]):
            data.qpos[:] = qpos[i]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_jacBody(model, data, jacp, jacr, body_id)
            full = np.vstack((jacp, jacr))
            out[i] = full[:, self._dofadr]
            if self._mimic_dofadr.size:
                # d q_mimic / d q_master = multiplier; several mimics may share one master.
                np.add.at(
                    out[i].T, self._mimic_col, (full[:, self._mimic_dofadr] * self._mimic_gain).T
                )
        if self._root_inv is not None:
            rot_t = self._root_inv[:3, :3]
            out[:, :3] = rot_t @ out[:, :3]
            out[:, 3:] = rot_t @ out[:, 3:]
        return out

    def jacobian(self, q: ArrayLike, link: str) -> NDArray[np.float64]:
        """Geometric Jacobian (6, n_joints) of ``link`` at one configuration (see
        :meth:`jacobians`)."""
        jac = self.jacobians(self._check_q(q, batched=False)[None, :], link)
        return jac.reshape(6, len(self._joint_names))
