"""LIBERO-style end-effector delta control: 7-D actions -> tcp pose targets -> joint targets.

Each control step (20 Hz by default) the action ``a`` (clipped to [-1, 1]) moves a tcp pose
target kept in the robot base frame:

* position: ``p_target += a[:3] * position_scale_m``;
* orientation: ``R_target = exp(a[3:6] * rotation_scale_rad) @ R_target`` (axis-angle in the
  base frame, applied on the left as robosuite's OSC does);
* the target is clipped to the workspace box and kept within ``MAX_TARGET_LEAD_M`` /
  ``MAX_TARGET_LEAD_RAD`` of the measured tcp (so it cannot wind up while blocked);
* gripper: finger target ``open + (closed - open) * (a[6] + 1) / 2`` (-1 open, +1 closed).

Damped-least-squares IK (on a scratch ``MjData`` of the simulation model, so the kinematics are
exactly the simulated ones) turns the target into arm joint angles, which the joint position
actuators (PD + gravity compensation on the real dynamics) track; the joint target is ramped
linearly over the control period's physics substeps.
"""

from __future__ import annotations

import math
from typing import Any

import mujoco
import numpy as np
import numpy.typing as npt

from actfovea_replay.sim import config as cfgc
from actfovea_replay.sim.scene import rotvec_to_matrix

__all__ = ["DlsIk", "clamp_rotation_lead", "matrix_to_rotvec"]

FloatArray = npt.NDArray[np.float64]


def matrix_to_rotvec(matrix: FloatArray) -> FloatArray:
    """Axis-angle vector [rad] of a (3, 3) rotation matrix (angle in [0, pi])."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(matrix, dtype=np.float64).ravel())
    if quat[0] < 0:
        quat = -quat
    sin_half = float(np.linalg.norm(quat[1:]))
    if sin_half < 1e-12:
        return np.zeros(3)
    angle = 2.0 * math.atan2(sin_half, float(quat[0]))
    out: FloatArray = quat[1:] / sin_half * angle
    return out


def clamp_rotation_lead(target: FloatArray, measured: FloatArray, max_angle: float) -> FloatArray:
    """``target`` pulled back to within ``max_angle`` [rad] of ``measured`` (both (3, 3))."""
    delta = matrix_to_rotvec(target @ measured.T)
    angle = float(np.linalg.norm(delta))
    if angle <= max_angle:
        return target
    out: FloatArray = rotvec_to_matrix(delta * (max_angle / angle)) @ measured
    return out


class DlsIk:
    """Damped-least-squares IK of one body of a MuJoCo model over a subset of hinge joints.

    Args:
        model: the simulation ``MjModel`` (only read).
        joint_names: the joints IK may move (1-DoF hinge/slide joints).
        body: the body whose frame is placed (the tcp).
        home: (n,) rest angles the null space is pulled toward [rad].
        nullspace_gain: strength of that pull per iteration (0 disables it).
    """

    def __init__(
        self,
        model: Any,
        joint_names: tuple[str, ...],
        body: str,
        home: FloatArray,
        nullspace_gain: float,
    ) -> None:
        self._model = model
        self._data = mujoco.MjData(model)
        self._qadr = np.array([int(model.joint(n).qposadr[0]) for n in joint_names], np.intp)
        self._dofadr = np.array([int(model.joint(n).dofadr[0]) for n in joint_names], np.intp)
        self._lower = np.array([float(model.joint(n).range[0]) for n in joint_names])
        self._upper = np.array([float(model.joint(n).range[1]) for n in joint_names])
        self._body = int(model.body(body).id)
        self._home = np.asarray(home, dtype=np.float64)
        self._gain = float(nullspace_gain)
        self._jacp = np.zeros((3, int(model.nv)))
        self._jacr = np.zeros((3, int(model.nv)))

    def pose(self, qpos: FloatArray) -> tuple[FloatArray, FloatArray]:
        """World (position (3,), rotation (3, 3)) of the body for a full ``qpos``."""
        self._data.qpos[:] = qpos
        mujoco.mj_kinematics(self._model, self._data)
        return (
            np.array(self._data.xpos[self._body]),
            np.array(self._data.xmat[self._body]).reshape(3, 3),
        )

    def solve(
        self, qpos: FloatArray, q_seed: FloatArray, pos: FloatArray, rot: FloatArray
    ) -> FloatArray:
        """Joint angles (n,) [rad] placing the body at world ``pos`` [m] / ``rot`` (3, 3).

        ``qpos`` supplies the other joints; iteration starts at ``q_seed`` and stops after
        :data:`~actfovea_replay.sim.config.IK_ITERATIONS` or at
        :data:`~actfovea_replay.sim.config.IK_TOLERANCE`; the result is within joint limits.
        """
        data, model = self._data, self._model
        data.qpos[:] = qpos
        q = np.clip(np.asarray(q_seed, dtype=np.float64).copy(), self._lower, self._upper)
        lam2 = cfgc.IK_DAMPING**2
        n = q.size
        for _ in range(cfgc.IK_ITERATIONS):
            data.qpos[self._qadr] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            x = np.asarray(data.xpos[self._body])
            r = np.asarray(data.xmat[self._body]).reshape(3, 3)
            err = np.concatenate([pos - x, matrix_to_rotvec(rot @ r.T)])
            if float(np.linalg.norm(err)) < cfgc.IK_TOLERANCE:
                break
            mujoco.mj_jacBody(model, data, self._jacp, self._jacr, self._body)
            jac = np.vstack([self._jacp[:, self._dofadr], self._jacr[:, self._dofadr]])
            jjt = jac @ jac.T + lam2 * np.eye(6)
            dq = jac.T @ np.linalg.solve(jjt, err)
            if self._gain > 0:
                pinv = jac.T @ np.linalg.inv(jjt)
                dq += (np.eye(n) - pinv @ jac) @ (self._gain * (self._home - q))
            step = float(np.max(np.abs(dq)))
            if step > cfgc.IK_MAX_JOINT_STEP_RAD:
                dq *= cfgc.IK_MAX_JOINT_STEP_RAD / step
            q = np.clip(q + dq, self._lower, self._upper)
        return q
