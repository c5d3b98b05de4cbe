"""The closed loop with a safeguard in it: the simulator, a policy, and ActFovea between them.

Each control tick: render -> disturb the observation -> assemble the episode-model
:class:`~actfovea_replay.model.episode.Step` a log would hold for this tick (images with their
stamps, joint state, tcp pose, the chunk in force) -> ``safeguard.step`` -> execute its action.
The policy is queried only when the safeguard asks, and every chunk it returns is drifted by the
chunk disturbance first (the paper applies drift "before ActFovea verifies it"). The safeguard
sees only what a log would hold (never simulator state), and is told each action it executed so
its monitor's action-proprioception agreement runs as it would online.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from actfovea_replay.disturb import Disturber
from actfovea_replay.disturb.online import ChunkDisturber
from actfovea_replay.model.calibration import (
    Calibration,
    CameraCalibration,
    CameraExtrinsics,
    CameraIntrinsics,
    ExtrinsicsSource,
    matrix_to_quaternion_xyzw,
)
from actfovea_replay.model.episode import ChunkInForce, Step
from actfovea_replay.model.messages import (
    ActionChunkMessage,
    ActionMessage,
    FloatArray,
    ImageMessage,
    JointStateMessage,
    PoseMessage,
    Stamps,
    frozen_array,
)
from actfovea_replay.model.observation import Observation, Policy
from actfovea_replay.model.policy import LIBERO_GRIPPER_INDEX, ActionSpace, PolicyMetadata
from actfovea_replay.sim.env import TabletopEnv
from actfovea_replay.sim.loop import LoopOutcome, disturb_observation


def sim_calibration(env: TabletopEnv, base_frame: str) -> Calibration:
    """What a log of this episode records on /tf_static, /camera_info and /robot_description."""
    size = env.config.image_size
    cameras = {}
    for view in env.views:
        parent, pose = env.camera_extrinsics(view)
        optical = f"{view}_optical_frame"
        cameras[view] = CameraCalibration(
            view=view,
            optical_frame=optical,
            intrinsics=CameraIntrinsics(
                width=size,
                height=size,
                k=frozen_array(env.camera_intrinsics(view)),
                distortion_model="plumb_bob",
                distortion=frozen_array(np.zeros(5)),
            ),
            extrinsics=CameraExtrinsics(
                optical_frame=optical,
                parent_frame=parent,
                on_robot_link=parent != "world",
                parent_from_optical=frozen_array(pose),
                source=ExtrinsicsSource.TF_STATIC,
            ),
        )
    return Calibration(
        cameras=cameras,
        world_frame="world",
        base_frame=base_frame,
        world_from_base=frozen_array(env.world_from_base),
        urdf_xml=env.urdf_xml,
        urdf_source="simulated robot",
    )


def sim_policy_metadata(env: TabletopEnv, *, horizon: int, replan_steps: int) -> PolicyMetadata:
    """The policy metadata a log of this episode records."""
    return PolicyMetadata(
        control_hz=env.config.control_hz,
        action_space=ActionSpace.EE_DELTA,
        position_scale_m=env.config.position_scale_m,
        rotation_scale_rad=env.config.rotation_scale_rad,
        gripper_index=LIBERO_GRIPPER_INDEX,
        ee_link=env.robot.tcp_link,
        chunk_horizon=horizon,
        replan_steps=replan_steps,
        instruction=env.instruction,
    )


class DriftedPolicy:
    """A policy whose every chunk passes the chunk disturbance (drift) before anyone sees it.

    Deep-copied with the safeguard's candidate forks, so the disturbance's record of drifted
    query steps follows the candidate that was kept.
    """

    def __init__(self, policy: Policy, chunk_disturber: ChunkDisturber) -> None:
        self.policy = policy
        self.chunk_disturber = chunk_disturber

    @property
    def horizon(self) -> int:
        """The wrapped policy's horizon."""
        return self.policy.horizon

    def reset(self) -> None:
        """Reset the wrapped policy."""
        self.policy.reset()

    def infer(self, observation: Observation) -> FloatArray:
        """The wrapped policy's chunk, drifted at ``observation.step``."""
        chunk = np.asarray(self.policy.infer(observation), dtype=np.float64)
        gripper_open = bool(chunk[0, LIBERO_GRIPPER_INDEX] < 0)
        drifted = self.chunk_disturber.process(observation.step, chunk, gripper_open=gripper_open)
        return np.asarray(drifted, dtype=np.float32).astype(np.float64)

    def __deepcopy__(self, memo: dict[int, object]) -> DriftedPolicy:
        return DriftedPolicy(copy.deepcopy(self.policy, memo), copy.deepcopy(self.chunk_disturber))


@dataclass(slots=True)
class StepAssembler:
    """Builds the :class:`Step` a log would hold for each tick of a live loop."""

    base_frame: str
    period_ns: int

    def step(
        self,
        index: int,
        shown: Observation,
        *,
        chunk: FloatArray | None,
        query_step: int,
    ) -> Step:
        """Step ``index`` from the shown observation; ``chunk`` is the chunk in force. The action
        is a placeholder (zeros): online it is decided after this step is seen."""
        stamps = Stamps(log_ns=shown.t_ns, header_ns=shown.t_ns)
        images = {
            view: ImageMessage.from_rgb(
                np.ascontiguousarray(rgb),
                stamps=Stamps(log_ns=shown.t_ns, header_ns=shown.image_stamps_ns.get(view)),
                frame_id=f"{view}_optical_frame",
                jpeg_quality=None,
            )
            for view, rgb in shown.images.items()
        }
        pose = np.asarray(shown.tcp_pose_base, dtype=np.float64)
        in_force = None
        if chunk is not None:
            in_force = ChunkInForce(
                query_step=query_step,
                message=ActionChunkMessage(stamps=stamps, actions=frozen_array(chunk)),
            )
        return Step(
            index=index,
            t_ns=shown.t_ns,
            action=ActionMessage(stamps=stamps, action=frozen_array(np.zeros(7))),
            chunk=in_force,
            joint_state=JointStateMessage(
                stamps=stamps,
                names=shown.joint_names,
                positions=frozen_array(shown.joint_positions),
            ),
            ee_pose=PoseMessage(
                stamps=stamps,
                frame_id=self.base_frame,
                position=frozen_array(pose[:3, 3]),
                orientation_xyzw=frozen_array(matrix_to_quaternion_xyzw(pose[:3, :3])),
            ),
            images=images,
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class GuardedOutcome:
    """The loop's outcome and the actions executed."""

    outcome: LoopOutcome
    actions: tuple[FloatArray, ...]


def run_guarded_loop(
    env: TabletopEnv,
    act: Callable[[Step], tuple[FloatArray, FloatArray | None, int]],
    disturber: Disturber,
    *,
    base_frame: str,
) -> GuardedOutcome:
    """Run one episode from the env's current (reset) state until success or the step limit.

    ``act(step)`` returns (the action to execute, the chunk now in force or None, its query
    step). The outcome's ground truth is the observation disturbance's; a drift's travels with
    the policy the safeguard kept (:class:`DriftedPolicy`).
    """
    period = env.config.control_period_ns
    assembler = StepAssembler(base_frame=base_frame, period_ns=period)
    observation = env.observe()
    chunk: FloatArray | None = None
    query_step = 0
    index = 0
    success = False
    actions: list[FloatArray] = []
    while True:
        capture_ns = env.time_ns
        shown, _ = disturb_observation(disturber, index, observation, capture_ns, capture_ns)
        step = assembler.step(index, shown, chunk=chunk, query_step=query_step)
        action, chunk, query_step = act(step)
        actions.append(action)
        result = env.step(action)
        index += 1
        observation, success = result.observation, result.success
        if result.done:
            break
    return GuardedOutcome(
        outcome=LoopOutcome(success=success, steps=index, ground_truth=disturber.ground_truth()),
        actions=tuple(actions),
    )
