"""The canonical episode model: frozen values, no I/O."""

from actfovea_replay.model.calibration import (
    Calibration,
    CameraCalibration,
    CameraExtrinsics,
    CameraIntrinsics,
    ExtrinsicsSource,
    StaticTransformTree,
)
from actfovea_replay.model.episode import (
    ChunkInForce,
    ClockReport,
    Episode,
    EpisodeBuilder,
    PublishClock,
    Step,
)
from actfovea_replay.model.messages import (
    ActionChunkMessage,
    ActionMessage,
    CameraInfoMessage,
    Clock,
    ImageEncoding,
    ImageMessage,
    JointStateMessage,
    Message,
    PoseMessage,
    Stamps,
    TextMessage,
    TransformMessage,
)
from actfovea_replay.model.policy import ActionSpace, PolicyMetadata
from actfovea_replay.model.roles import Role, RoleKey

__all__ = [
    "ActionChunkMessage",
    "ActionMessage",
    "ActionSpace",
    "Calibration",
    "CameraCalibration",
    "CameraExtrinsics",
    "CameraInfoMessage",
    "CameraIntrinsics",
    "ChunkInForce",
    "Clock",
    "ClockReport",
    "Episode",
    "EpisodeBuilder",
    "ExtrinsicsSource",
    "ImageEncoding",
    "ImageMessage",
    "JointStateMessage",
    "Message",
    "PolicyMetadata",
    "PoseMessage",
    "PublishClock",
    "Role",
    "RoleKey",
    "Stamps",
    "StaticTransformTree",
    "Step",
    "TextMessage",
    "TransformMessage",
]
