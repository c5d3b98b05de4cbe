"""``actfovea simulate``: closed-loop episodes in the MuJoCo tabletop, recorded as robot logs.

One episode = env + policy + (optional) disturbance, run at the control rate and written in the
log contract (docs/log-format.md): robot_description, tf_static, camera_info and images of both
cameras (what the policy saw, i.e. after any observation disturbance), joint_states, ee_pose,
action_chunk (header stamp = the conditioning image's stamp) and the executed action, plus the
``actfovea.policy``, ``actfovea.ground_truth``, ``actfovea.renderer`` and
``actfovea.simulation`` metadata records and the ``<log>.truth.json`` sidecar.

Clocks (integer ns): control tick k is captured at ``t_k = T0_NS + sim time``; images are
published ``CAMERA_PUBLISH_LATENCY_NS`` and logged ``CAMERA_LOG_LATENCY_NS`` after capture; joint
states and the ee pose are logged ``PROPRIO_LOG_LATENCY_NS`` after it; a chunk is logged
``INFERENCE_LATENCY_NS`` after the images it was conditioned on and the executed action right
after. Nothing reads the wall clock: the same options give byte-identical logs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from actfovea_replay import __version__
from actfovea_replay.disturb import (
    GROUND_TRUTH_RECORD,
    DisturbanceConfig,
    Disturber,
    FreezeConfig,
    GroundTruth,
    vary_payload,
    write_truth_sidecar,
)
from actfovea_replay.ingest.readers.base import LogFormat
from actfovea_replay.ingest.sidecars import POLICY_METADATA_NAME
from actfovea_replay.ingest.writers import LogWriter, open_writer
from actfovea_replay.model.calibration import matrix_to_quaternion_xyzw
from actfovea_replay.model.messages import (
    ActionChunkMessage,
    ActionMessage,
    CameraInfoMessage,
    FloatArray,
    ImageMessage,
    JointStateMessage,
    PoseMessage,
    Stamps,
    TextMessage,
    TransformMessage,
    UInt8Array,
    frozen_array,
)
from actfovea_replay.model.observation import Observation, Policy
from actfovea_replay.model.policy import LIBERO_GRIPPER_INDEX, PolicyMetadata
from actfovea_replay.policy.pause import PausingPolicy
from actfovea_replay.sim.loop import Tick

NS_PER_S = 1_000_000_000
#: Log time of the first control tick: a fixed, realistic epoch time (2025-10-09T08:53:20Z).
T0_NS = 1_760_000_000 * NS_PER_S
#: Camera frames are published this long after capture [ns].
CAMERA_PUBLISH_LATENCY_NS = 2_000_000
#: ... and recorded this long after capture [ns] (transport + recorder).
CAMERA_LOG_LATENCY_NS = 8_000_000
#: Joint states and ee poses are recorded this long after sampling [ns].
PROPRIO_LOG_LATENCY_NS = 1_000_000
#: A chunk is logged this long after the images it was conditioned on were captured [ns].
INFERENCE_LATENCY_NS = 9_000_000
#: The executed action is logged this long after capture of its control tick [ns].
ACTION_LOG_LATENCY_NS = 10_000_000
#: JPEG quality of recorded camera frames (high enough that artefacts stay below sensor noise).
JPEG_QUALITY = 90
GRIPPER_INDEX = LIBERO_GRIPPER_INDEX

RENDERER_RECORD = "actfovea.renderer"
SIMULATION_RECORD = "actfovea.simulation"


def image_topic(view: str, *, compressed: bool) -> str:
    """The contract's image topic of ``view``."""
    return f"/camera/{view}/image_raw" + ("/compressed" if compressed else "")


@dataclass(frozen=True, slots=True, kw_only=True)
class SimulateOptions:
    """One closed-loop episode: task, robot, seed, disturbance, policy chunking, recording."""

    task: str = "pick_place"
    robot: str = "panda"
    seed: int = 0
    image_size: int = 128
    disturbance: DisturbanceConfig | None = None
    horizon: int = 10
    replan_steps: int = 5
    compressed: bool = True
    max_steps: int | None = None
    log_format: LogFormat = LogFormat.MCAP
    #: (start step, steps): the policy holds still for a while (a legitimate static period).
    pause: tuple[int, int] | None = None
    jpeg_quality: int = JPEG_QUALITY


@dataclass(frozen=True, slots=True, kw_only=True)
class EpisodeOutcome:
    """What one simulated episode did."""

    log: str
    success: bool
    steps: int
    instruction: str
    ground_truth: GroundTruth
    renderer: dict[str, str] = field(default_factory=dict)


def _transform(parent: str, child: str, pose: FloatArray, stamp_ns: int) -> TransformMessage:
    return TransformMessage(
        stamps=Stamps(log_ns=stamp_ns, header_ns=stamp_ns),
        parent_frame=parent,
        child_frame=child,
        translation=frozen_array(pose[:3, 3]),
        rotation_xyzw=frozen_array(matrix_to_quaternion_xyzw(pose[:3, :3])),
    )


class _Recorder:
    """Writes one episode in the log contract; knows topics, frames and clocks, not the sim."""

    def __init__(
        self, writer: LogWriter, *, views: tuple[str, ...], jpeg_quality: int | None
    ) -> None:
        self.writer = writer
        self.views = views
        self.quality = jpeg_quality
        compressed = self.compressed = jpeg_quality is not None
        image_type = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
        topics = {
            "/robot_description": "std_msgs/msg/String",
            "/tf_static": "tf2_msgs/msg/TFMessage",
            "/joint_states": "sensor_msgs/msg/JointState",
            "/ee_pose": "geometry_msgs/msg/PoseStamped",
            "/policy/action_chunk": "trajectory_msgs/msg/JointTrajectory",
            "/policy/action": "std_msgs/msg/Float32MultiArray",
        }
        for view in views:
            topics[image_topic(view, compressed=compressed)] = image_type
            topics[f"/camera/{view}/camera_info"] = "sensor_msgs/msg/CameraInfo"
        for topic, type_name in topics.items():
            writer.add_topic(topic, type_name)

    def static(self, *, urdf: str, transforms: tuple[TransformMessage, ...], t_ns: int) -> None:
        self.writer.write(
            "/robot_description", TextMessage(stamps=Stamps(log_ns=t_ns), text=urdf), log_ns=t_ns
        )
        self.writer.write("/tf_static", transforms, log_ns=t_ns)

    def camera(
        self,
        view: str,
        rgb: UInt8Array,
        *,
        header_ns: int,
        capture_ns: int,
        k: FloatArray,
        repeat: int | None,
    ) -> int:
        """Write one frame and its camera_info; returns its log time."""
        log_ns = capture_ns + CAMERA_LOG_LATENCY_NS
        publish_ns = capture_ns + CAMERA_PUBLISH_LATENCY_NS
        stamps = Stamps(log_ns=log_ns, publish_ns=publish_ns, header_ns=header_ns)
        frame = f"{view}_optical_frame"
        message = ImageMessage.from_rgb(
            rgb, stamps=stamps, frame_id=frame, jpeg_quality=self.quality
        )
        if repeat is not None and message.encoding.is_compressed:
            message = ImageMessage(
                stamps=stamps,
                frame_id=frame,
                encoding=message.encoding,
                data=vary_payload(message.data, message.encoding, repeat),
            )
        topic = image_topic(view, compressed=self.compressed)
        self.writer.write(topic, message, log_ns=log_ns, publish_ns=publish_ns)
        height, width, _ = rgb.shape
        info = CameraInfoMessage(
            stamps=Stamps(log_ns=log_ns, publish_ns=publish_ns, header_ns=header_ns),
            frame_id=frame,
            width=width,
            height=height,
            k=frozen_array(k),
            distortion_model="plumb_bob",
            distortion=frozen_array(np.zeros(5)),
        )
        self.writer.write(f"/camera/{view}/camera_info", info, log_ns=log_ns, publish_ns=publish_ns)
        return log_ns

    def proprioception(
        self,
        observation: Observation,
        *,
        velocities: FloatArray,
        base_frame: str,
        capture_ns: int,
    ) -> None:
        log_ns = capture_ns + PROPRIO_LOG_LATENCY_NS
        stamps = Stamps(log_ns=log_ns, publish_ns=log_ns, header_ns=capture_ns)
        joints = JointStateMessage(
            stamps=stamps,
            names=observation.joint_names,
            positions=frozen_array(observation.joint_positions),
            velocities=frozen_array(velocities),
        )
        self.writer.write("/joint_states", joints, log_ns=log_ns, publish_ns=log_ns)
        pose = observation.tcp_pose_base
        ee = PoseMessage(
            stamps=stamps,
            frame_id=base_frame,
            position=frozen_array(pose[:3, 3]),
            orientation_xyzw=frozen_array(matrix_to_quaternion_xyzw(pose[:3, :3])),
        )
        self.writer.write("/ee_pose", ee, log_ns=log_ns, publish_ns=log_ns)

    def chunk(
        self, chunk: FloatArray, *, conditioning_ns: int, capture_ns: int, period_ns: int
    ) -> None:
        log_ns = capture_ns + INFERENCE_LATENCY_NS
        message = ActionChunkMessage(
            stamps=Stamps(log_ns=log_ns, publish_ns=log_ns, header_ns=conditioning_ns),
            actions=frozen_array(np.asarray(chunk, dtype=np.float32)),
            conditioning_stamp_ns=conditioning_ns,
            time_from_start_ns=tuple(k * period_ns for k in range(chunk.shape[0])),
        )
        self.writer.write("/policy/action_chunk", message, log_ns=log_ns, publish_ns=log_ns)

    def action(self, action: FloatArray, *, capture_ns: int) -> None:
        log_ns = capture_ns + ACTION_LOG_LATENCY_NS
        message = ActionMessage(
            stamps=Stamps(log_ns=log_ns, publish_ns=log_ns), action=frozen_array(action)
        )
        self.writer.write("/policy/action", message, log_ns=log_ns, publish_ns=log_ns)


def simulate_episode(
    output: Path,
    options: SimulateOptions,
    *,
    on_step: Callable[[int], None] | None = None,
) -> EpisodeOutcome:
    """Run one closed-loop episode and record it at ``output`` (written atomically)."""
    from actfovea_replay.sim import SimConfig, TabletopEnv

    env = TabletopEnv(
        SimConfig(
            robot=options.robot,
            task=options.task,  # type: ignore[arg-type]
            seed=options.seed,
            image_size=options.image_size,
            max_steps=options.max_steps,
        )
    )
    try:
        with open_writer(output, options.log_format) as writer:
            run = _EpisodeRun(env, writer, options)
            outcome = run.run(output, on_step=on_step)
        write_truth_sidecar(output, outcome.ground_truth)
        return outcome
    finally:
        env.close()


def make_policy(options: SimulateOptions) -> Policy:
    """The vision-servo stub with the robot's nominal wrist camera, paused if asked."""
    from actfovea_replay.policy.stub import VisionServoPolicy, WristCamera

    policy: Policy = VisionServoPolicy(
        horizon=options.horizon,
        replan_steps=options.replan_steps,
        camera=WristCamera.from_sim(options.robot, options.image_size),
    )
    if options.pause is not None:
        policy = PausingPolicy(policy, start_step=options.pause[0], steps=options.pause[1])
    return policy


class _EpisodeRun:
    """Records one run of the shared closed loop (:func:`run_closed_loop`) in the contract."""

    def __init__(self, env: Any, writer: LogWriter, options: SimulateOptions) -> None:
        self.env = env
        self.writer = writer
        self.options = options
        self.period_ns = round(NS_PER_S / env.config.control_hz)
        self.base_frame = load_base_frame(env.urdf_xml)
        self.recorder = _Recorder(
            writer,
            views=env.views,
            jpeg_quality=options.jpeg_quality if options.compressed else None,
        )
        disturbance = options.disturbance
        self.reencode = isinstance(disturbance, FreezeConfig) and disturbance.reencode
        self.repeats = dict.fromkeys(env.views, 0)
        self.previous_q: FloatArray | None = None
        self.on_step: Callable[[int], None] | None = None

    def run(self, output: Path, *, on_step: Callable[[int], None] | None) -> EpisodeOutcome:
        from actfovea_replay.sim import renderer_info
        from actfovea_replay.sim.loop import run_closed_loop

        self.on_step = on_step
        outcome = run_closed_loop(
            self.env,
            make_policy(self.options),
            Disturber(self.options.disturbance),
            replan_steps=self.options.replan_steps,
            t0_ns=T0_NS,
            frame_log_latency_ns=CAMERA_LOG_LATENCY_NS,
            on_start=lambda _: self._record_static(),
            on_tick=self._record_tick,
        )
        renderer = renderer_info()
        self._record_metadata(
            outcome.ground_truth, renderer, success=outcome.success, steps=outcome.steps
        )
        return EpisodeOutcome(
            log=output.name,
            success=outcome.success,
            steps=outcome.steps,
            instruction=self.env.instruction,
            ground_truth=outcome.ground_truth,
            renderer=renderer,
        )

    def _record_static(self) -> None:
        env = self.env
        t_start = T0_NS + env.time_ns
        transforms = [_transform("world", self.base_frame, env.world_from_base, t_start)]
        for view in env.views:
            parent, pose = env.camera_extrinsics(view)
            transforms.append(_transform(parent, f"{view}_optical_frame", pose, t_start))
        self.recorder.static(urdf=env.urdf_xml, transforms=tuple(transforms), t_ns=t_start)

    def _record_tick(self, tick: Tick) -> None:
        for view in self.env.views:
            repeat = None
            if self.reencode and tick.changed[view]:
                self.repeats[view] += 1
                repeat = self.repeats[view]
            self.recorder.camera(
                view,
                tick.shown.images[view],
                header_ns=tick.shown.image_stamps_ns[view],
                capture_ns=tick.capture_ns,
                k=self.env.camera_intrinsics(view),
                repeat=repeat,
            )
        q = np.asarray(tick.raw.joint_positions, dtype=np.float64)
        previous = q if self.previous_q is None else self.previous_q
        self.previous_q = q
        self.recorder.proprioception(
            tick.raw,
            velocities=(q - previous) * (NS_PER_S / self.period_ns),
            base_frame=self.base_frame,
            capture_ns=tick.capture_ns,
        )
        if tick.chunk is not None:
            self.recorder.chunk(
                tick.chunk,
                conditioning_ns=tick.shown.image_stamps_ns[self.env.views[0]],
                capture_ns=tick.capture_ns,
                period_ns=self.period_ns,
            )
        self.recorder.action(tick.action, capture_ns=tick.capture_ns)
        if self.on_step is not None:
            self.on_step(tick.step + 1)

    def _record_metadata(
        self, truth: GroundTruth, renderer: dict[str, str], *, success: bool, steps: int
    ) -> None:
        options = self.options
        self.writer.set_metadata(POLICY_METADATA_NAME, _policy(self.env, options).to_record())
        self.writer.set_metadata(GROUND_TRUTH_RECORD, truth.to_record())
        self.writer.set_metadata(RENDERER_RECORD, renderer)
        self.writer.set_metadata(
            SIMULATION_RECORD,
            {
                "task": options.task,
                "robot": options.robot,
                "seed": str(options.seed),
                "image_size": str(options.image_size),
                "success": str(success).lower(),
                "steps": str(steps),
                "generator": f"actfovea-replay {__version__}",
                "pause": "none"
                if options.pause is None
                else f"{options.pause[0]}:{options.pause[1]}",
            },
        )


def _policy(env: object, options: SimulateOptions) -> PolicyMetadata:
    from actfovea_replay.sim import TabletopEnv
    from actfovea_replay.sim.guarded import sim_policy_metadata

    assert isinstance(env, TabletopEnv)
    return sim_policy_metadata(env, horizon=options.horizon, replan_steps=options.replan_steps)


def load_base_frame(urdf_xml: str) -> str:
    """The URDF's root link: the frame joint states and ee poses are expressed in."""
    from actfovea_replay.kinematics.urdf import load_urdf

    return load_urdf(urdf_xml, source="simulated robot").root_link
