"""Log -> episode: the adapter that ties a reader, the role map and the episode model together.

:class:`EpisodeSource` opens a log, resolves roles, policy metadata and calibration, and streams
:class:`~actfovea_replay.model.Step` values (:meth:`EpisodeSource.steps`) without holding the log
in memory; :func:`load_episode` collects them into an :class:`~actfovea_replay.model.Episode`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Self

import numpy as np

from actfovea_replay.assets import robot_urdf_path
from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.errors import (
    ConfigError,
    InputError,
    MissingRoleError,
    UnsupportedMessageError,
)
from actfovea_replay.ingest.convert import (
    ClockSource,
    Converter,
    DropMessage,
    UnsupportedType,
    converter_for,
    normalize_type_name,
)
from actfovea_replay.ingest.meshes import MeshSearch, SearchRoot, mesh_geometry
from actfovea_replay.ingest.problems import Problem, ProblemKind
from actfovea_replay.ingest.readers import LogReader, UnsupportedEncoding, open_log
from actfovea_replay.ingest.readers.base import Decoder, RawMessage
from actfovea_replay.ingest.repeats import RepeatedCalibration
from actfovea_replay.ingest.sidecars import POLICY_METADATA_NAME, find_sidecar
from actfovea_replay.ingest.topics import (
    DEFAULT_TOPICS,
    CameraTopics,
    RoleAssignment,
    TopicMap,
    assign_roles,
)
from actfovea_replay.kinematics.urdf import RobotDescription, UrdfError, load_urdf
from actfovea_replay.model.calibration import (
    Calibration,
    CameraCalibration,
    CameraIntrinsics,
    StaticTransformTree,
    resolve_camera_extrinsics,
)
from actfovea_replay.model.episode import (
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
    ImageMessage,
    JointStateMessage,
    Message,
    TextMessage,
    TransformMessage,
    frozen_array,
    image_size_problem,
)
from actfovea_replay.model.policy import PolicyMetadata, PolicyMetadataError
from actfovea_replay.model.robot_geometry import MeshGeometry
from actfovea_replay.model.roles import PER_CAMERA_ROLES, Role, RoleKey
from actfovea_replay.schemas import validate
from actfovea_replay.textfiles import TextFileError, parse_yaml, read_text

STATIC_ROLES = (Role.ROBOT_DESCRIPTION, Role.TF_STATIC, Role.CAMERA_INFO)
#: Roles a log may lack without a warning, and whose unreadable topic is ignored, not fatal.
OPTIONAL_ROLES = frozenset({Role.EE_POSE})
#: Roles the audit needs besides the executed action (missing ones are warned about).
NEEDED_ROLES = (
    Role.ROBOT_DESCRIPTION,
    Role.TF_STATIC,
    Role.JOINT_STATES,
    Role.ACTION_CHUNK,
    Role.CAMERA_IMAGE,
    Role.CAMERA_INFO,
)


#: Roles without which the monitor has nothing to compare (the audit and the replay refuse).
MONITOR_ROLES = (Role.JOINT_STATES, Role.CAMERA_IMAGE)
#: For a log whose state is an end-effector pose without joints (a LeRobot LIBERO dataset):
#: the pose is the kinematic reference.
POSE_MONITOR_ROLES = (Role.EE_POSE, Role.CAMERA_IMAGE)


def _hinted_map(hints: Mapping[str, RoleKey], reader: LogReader) -> TopicMap:
    """The topic map of a reader that knows its roles (a dataset): every single role named
    (``None`` when absent, so nothing is detected), every camera with its info topic."""
    by_role: dict[Role, str | None] = dict.fromkeys(DEFAULT_TOPICS)
    cameras: dict[str, CameraTopics] = {}
    infos: dict[str, str] = {}
    images: dict[str, str] = {}
    for topic, key in sorted(hints.items()):
        if key.role is Role.CAMERA_IMAGE and key.view is not None:
            images[key.view] = topic
        elif key.role is Role.CAMERA_INFO and key.view is not None:
            infos[key.view] = topic
        elif key.role in by_role:
            by_role[key.role] = topic
    for view, image in images.items():
        cameras[view] = CameraTopics(image=image, info=infos.get(view))
    return TopicMap(roles=by_role, cameras=cameras, source=reader.roles_source or "the reader's")


def _missing_role(role: Role, needed_by: str) -> str:
    """``no <role> topic (default ...), <needed_by>: map it with --topics FILE containing ...``."""
    default = DEFAULT_TOPICS.get(role, "/camera/<view>/image_raw[/compressed]")
    key = (
        "cameras: {<view>: {image: ..., info: ...}}"
        if role in PER_CAMERA_ROLES
        else f"{role.value}: /your/topic"
    )
    return (
        f"no {role.value} topic (default {default}){needed_by}: "
        f"map it with --topics FILE containing '{key}'"
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class LoadOptions:
    """Where roles, policy metadata and the URDF come from when the log alone does not say."""

    topics_file: Path | None = None
    policy_file: Path | None = None
    urdf_file: Path | None = None
    config: ActFoveaConfig = field(default_factory=ActFoveaConfig)
    # Where package:// meshes are looked for (--package-path, else ROS_PACKAGE_PATH, ...).
    package_roots: tuple[SearchRoot, ...] = ()
    # A bundled robot (--robot panda): its URDF when neither --urdf nor the log gives one.
    robot: str | None = None
    # The roles of a dataset's features (--preset libero): before its sidecar and detection.
    preset: str | None = None

    def input_files(self) -> list[Path]:
        """The files named here (topic map, policy metadata, URDF): inputs no output replaces."""
        named = (self.topics_file, self.policy_file, self.urdf_file)
        return [path for path in named if path is not None]


@dataclass(slots=True)
class TopicStats:
    """Per-topic figures gathered while streaming: counts, rates and the three clocks."""

    count: int = 0
    first_log_ns: int | None = None
    last_log_ns: int | None = None
    min_period_ns: int | None = None
    max_period_ns: int | None = None
    publish_seen: int = 0
    publish_distinct: int = 0
    header_seen: int = 0
    header_lags_ns: list[int] = field(default_factory=list)
    header_non_monotonic: int = 0
    last_header_ns: int | None = None
    dropped: int = 0
    usable: int = 0
    """Messages handed on to the steps: converted, of the first message's width, and (joint
    states) valid, (images) not empty."""
    width: int | None = None
    """The width of the topic's first message (action values, chunk columns, joints)."""

    def observe(self, message: Message) -> None:
        """Account for one converted message (a transform tuple counts once)."""
        stamps = message[0].stamps if isinstance(message, tuple) else message.stamps
        log_ns = stamps.log_ns
        if self.last_log_ns is not None:
            period = log_ns - self.last_log_ns
            if period > 0:
                self.min_period_ns = (
                    period if self.min_period_ns is None else min(self.min_period_ns, period)
                )
                self.max_period_ns = (
                    period if self.max_period_ns is None else max(self.max_period_ns, period)
                )
        self.first_log_ns = log_ns if self.first_log_ns is None else self.first_log_ns
        self.last_log_ns = log_ns
        self.count += 1
        if stamps.publish_ns is not None:
            self.publish_seen += 1
            self.publish_distinct += int(stamps.publish_ns != log_ns)
        if stamps.header_ns is not None and stamps.header_ns > 0:
            self.header_seen += 1
            self.header_lags_ns.append(log_ns - stamps.header_ns)
            if self.last_header_ns is not None and stamps.header_ns < self.last_header_ns:
                self.header_non_monotonic += 1
            self.last_header_ns = stamps.header_ns

    def clock_report(self, *, format_has_publish: bool) -> ClockReport:
        """Which clocks this topic really carries."""
        if not format_has_publish or self.publish_seen == 0:
            publish = PublishClock.ABSENT
        elif self.publish_distinct == 0:
            publish = PublishClock.EQUALS_LOG
        else:
            publish = PublishClock.DISTINCT
        lags = np.asarray(self.header_lags_ns, dtype=np.int64)
        return ClockReport(
            publish=publish,
            header=self.header_seen > 0,
            header_lag_median_ns=int(np.median(lags)) if lags.size else None,
            header_lag_max_ns=int(lags.max()) if lags.size else None,
            header_non_monotonic=self.header_non_monotonic,
        )


class EpisodeSource:
    """An opened log with its roles resolved; stream its steps with :meth:`steps`."""

    def __init__(self, path: Path, options: LoadOptions | None = None) -> None:
        self.options = options or LoadOptions()
        self.path = path
        self.reader: LogReader = open_log(
            path,
            preset=self.options.preset,
            max_image_pixels=self.options.config.ingest.max_image_pixels,
        )
        self.name = self.reader.display_name
        try:
            self._open()
        except BaseException:
            self.reader.close()
            raise

    def _open(self) -> None:
        config = self.options.config
        self.channels = self.reader.channels()
        topic_map = self._topic_map()
        self.roles: RoleAssignment = assign_roles(
            self.channels,
            topic_map,
            prefer_raw_images=config.ingest.prefer_raw_images,
            log_name=self.name,
        )
        self.warnings: list[Problem] = []
        self._converters: dict[str, tuple[RoleKey, Converter, Decoder]] = {}
        self._repeats: dict[str, RepeatedCalibration] = {}
        self._check_roles()
        self.views = self.roles.views
        self.policy = self._policy()
        self.stats: dict[str, TopicStats] = {t: TopicStats() for t in self.roles.topic_roles}
        self._static: dict[str, list[Message]] = {}
        self._read_static()
        self.robot: RobotDescription | None = None
        self.calibration = self._calibration()

    # -- roles -------------------------------------------------------------------------------

    def _topic_map(self) -> TopicMap | None:
        if self.options.topics_file is not None:
            return TopicMap.load(self.options.topics_file)
        hints = self.reader.role_hints
        if hints is not None:
            return _hinted_map(hints, self.reader)
        sidecar = find_sidecar(self.path, "topics")
        return TopicMap.load(sidecar) if sidecar is not None else None

    def _check_roles(self) -> None:
        for note in self.roles.notes:
            self.warnings.append(
                Problem(kind=ProblemKind.IGNORED_DUPLICATE, file=self.name, detail=note)
            )
        if self.roles.topic_of(Role.ACTION) is None and self.reader.scan_problems:
            damage = self.reader.scan_problems[0]
            msg = f"nothing usable could be read: {damage.detail}"
            raise InputError(msg, file=self.name)
        if self.roles.topic_of(Role.ACTION) is None:
            float_topics = sorted(
                t for t, c in self.channels.items() if "MultiArray" in c.type_name
            )
            hint = f" (candidates: {float_topics})" if float_topics else ""
            msg = (
                "the log has no executed-action topic (role 'action', default /policy/action, "
                f"std_msgs/msg/Float32MultiArray){hint}; map it with --topics FILE "
                "containing 'action: /your/topic' (docs/log-format.md)"
            )
            raise MissingRoleError(msg, file=self.name)
        for topic, key in sorted(self.roles.topic_roles.items()):
            channel = self.channels[topic]
            try:
                converter = converter_for(key.role, channel.type_name)
                decoder = self.reader.decoder(topic)
            except (UnsupportedType, UnsupportedEncoding) as err:
                if key.role in OPTIONAL_ROLES:
                    self._drop_role(topic, f"{err}; the optional {key.role.value} is ignored")
                    continue
                raise UnsupportedMessageError(str(err), file=self.name, topic=topic) from err
            self._converters[topic] = (key, converter, decoder)
            if key.role is Role.CAMERA_INFO and RepeatedCalibration.understands(
                channel.encoding, normalize_type_name(channel.type_name)
            ):
                self._repeats[topic] = RepeatedCalibration(channel.encoding)
        self._warn_missing_roles()
        for topic, channel in sorted(self.channels.items()):
            if topic not in self.roles.topic_roles:
                self.warnings.append(
                    Problem(
                        kind=ProblemKind.UNUSED_TOPIC,
                        file=self.name,
                        topic=topic,
                        detail=f"no role for {channel.type_name or 'an untyped channel'}; ignored",
                    )
                )

    def _drop_role(self, topic: str, detail: str) -> None:
        roles = {t: k for t, k in self.roles.topic_roles.items() if t != topic}
        self.roles = dataclasses.replace(self.roles, topic_roles=roles)
        self.warnings.append(
            Problem(kind=ProblemKind.MISSING_ROLE, file=self.name, topic=topic, detail=detail)
        )

    def _warn_missing_roles(self) -> None:
        """Name each role the method needs that the log lacks, and how to map it."""
        present = {key.role for key in self.roles.topic_roles.values()}
        if self.reader.role_hints is not None and self.options.topics_file is None:
            self._warn_missing_dataset_roles(present)
            return
        for role in NEEDED_ROLES:
            if role in present:
                continue
            self.warnings.append(
                Problem(
                    kind=ProblemKind.MISSING_ROLE,
                    file=self.name,
                    detail=_missing_role(role, "; later commands need it"),
                )
            )

    def _warn_missing_dataset_roles(self, present: set[Role]) -> None:
        """The same, for a dataset: what its sidecars or options would add."""
        hints = {
            Role.ROBOT_DESCRIPTION: "no URDF: give --robot NAME (panda, ur5e), --urdf FILE or "
            "'robot:' in the roles sidecar; there is no forward kinematics",
            Role.CAMERA_INFO: "no camera calibration: give <dataset>.calibration.yaml "
            "(docs/log-format.md); the cameras give image-plane evidence only",
            Role.ACTION_CHUNK: "no action chunks (a feature named by 'action_chunk:' in the "
            "roles sidecar): the executed actions stand for the plan",
        }
        if self.options.urdf_file is not None or self.options.robot is not None:
            hints.pop(Role.ROBOT_DESCRIPTION)
        for role, detail in hints.items():
            if role not in present:
                self.warnings.append(
                    Problem(kind=ProblemKind.MISSING_ROLE, file=self.name, detail=detail)
                )

    def monitor_roles(self) -> tuple[Role, ...]:
        """The roles the monitor needs from this log: joint states and a camera, or, for a
        dataset whose state is an end-effector pose without joints, that pose and a camera
        (a ROS log keeps its contract: joint states)."""
        present = {key.role for key in self.roles.topic_roles.values()}
        dataset = self.reader.role_hints is not None
        if dataset and Role.JOINT_STATES not in present and Role.EE_POSE in present:
            return POSE_MONITOR_ROLES
        return MONITOR_ROLES

    def require_roles(self, roles: tuple[Role, ...], command: str) -> None:
        """Raise :class:`MissingRoleError` for the first of ``roles`` the log lacks: ``command``
        cannot run without it (an audit without joint states would judge the images against
        no kinematics at all)."""
        present = {key.role for key in self.roles.topic_roles.values()}
        for role in roles:
            if role not in present:
                msg = _missing_role(role, f", which {command} needs")
                raise MissingRoleError(msg, file=self.name)

    @property
    def action_topic(self) -> str | None:
        """The executed-action topic."""
        return self.roles.topic_of(Role.ACTION)

    def role_topics(self, *roles: Role) -> list[str]:
        """Topics playing any of ``roles``."""
        return sorted(t for t, k in self.roles.topic_roles.items() if k.role in roles)

    # -- policy metadata ---------------------------------------------------------------------

    def _policy(self) -> PolicyMetadata:
        """Search order: --policy-config FILE, a sidecar beside the log, the log's own record."""
        candidates: list[tuple[Path, str]] = []
        if self.options.policy_file is not None:
            candidates.append((self.options.policy_file, "file"))
        sidecar = find_sidecar(self.reader.sidecar_base, "policy")
        if sidecar is not None:
            candidates.append((sidecar, "sidecar"))
        for path, kind in candidates:
            try:
                document = parse_yaml(read_text(path)) or {}
            except TextFileError as err:
                msg = f"cannot read policy metadata: {err}"
                raise ConfigError(msg, file=path.name) from err
            validate(document, "policy", file=path.name)
            return self._parse_policy(document, source=f"{kind} {path.name}", file=path.name)
        record = self.reader.metadata().get(POLICY_METADATA_NAME)
        if record is not None:
            try:
                return PolicyMetadata.from_mapping(
                    record,
                    source=self.reader.policy_label or f"log metadata {POLICY_METADATA_NAME}",
                )
            except PolicyMetadataError as err:
                # A broken record inside the log is bad input (1), not a bad flag (2).
                raise InputError(f"{POLICY_METADATA_NAME} record: {err}", file=self.name) from err
        return PolicyMetadata(source="none")

    @staticmethod
    def _parse_policy(document: Mapping[str, object], *, source: str, file: str) -> PolicyMetadata:
        try:
            return PolicyMetadata.from_mapping(document, source=source)
        except PolicyMetadataError as err:
            raise ConfigError(str(err), file=file) from err

    # -- static topics and calibration -------------------------------------------------------

    def _read_static(self) -> None:
        """One early pass over the static topics; stops once each has been seen in full."""
        wanted = self.role_topics(*STATIC_ROLES)
        if not wanted:
            return
        remaining = {
            t: 1
            if self.roles.topic_roles[t].role is Role.CAMERA_INFO
            else self.channels[t].message_count
            for t in wanted
        }
        problems_before = len(self.reader.problems)
        for raw in self.reader.messages(wanted):
            converted = self._convert(raw.topic, raw.data, raw.log_ns, raw.publish_ns, count=False)
            if converted is not None:
                self._static.setdefault(raw.topic, []).append(converted)
                remaining[raw.topic] -= 1
            elif self.roles.topic_roles[raw.topic].role is not Role.CAMERA_INFO:
                remaining[raw.topic] -= 1  # camera info: wait for the first valid message
            if all(value <= 0 for value in remaining.values()):
                break
        # The main pass reads these topics again and reports their problems then.
        del self.reader.problems[problems_before:]

    def _text_of(self, role: Role) -> str | None:
        topic = self.roles.topic_of(role)
        messages = self._static.get(topic or "", [])
        return messages[-1].text if messages and isinstance(messages[-1], TextMessage) else None

    def _calibration(self) -> Calibration:
        config = self.options.config
        urdf_xml: str | None
        if self.options.urdf_file is not None:
            try:
                urdf_xml = read_text(self.options.urdf_file)
            except TextFileError as err:
                msg = f"cannot read URDF: {err}"
                raise InputError(msg, file=self.options.urdf_file.name) from err
            urdf_source = f"file {self.options.urdf_file.name}"
        elif self.options.robot is not None:
            urdf_xml = read_text(robot_urdf_path(self.options.robot))
            urdf_source = f"robot {self.options.robot} (bundled)"
        else:
            urdf_xml = self._text_of(Role.ROBOT_DESCRIPTION)
            topic = self.roles.topic_of(Role.ROBOT_DESCRIPTION)
            label = self.reader.urdf_label or f"topic {topic}"
            urdf_source = label if urdf_xml is not None else "missing"
        robot_links: frozenset[str] = frozenset()
        root: str | None = None
        meshes = MeshGeometry()
        if urdf_xml is not None:
            try:
                self.robot = load_urdf(urdf_xml, source=urdf_source)
            except UrdfError as err:
                raise InputError(
                    f"{err.message} (URDF from {urdf_source})", file=self.name
                ) from err
            except RecursionError as err:  # a backstop: load_urdf bounds the nesting itself
                msg = f"URDF nested too deeply to parse (URDF from {urdf_source})"
                raise InputError(msg, file=self.name) from err
            robot_links = frozenset(self.robot.links)
            root = self.robot.root_link
            meshes = self._meshes(urdf_xml)
        transforms: list[TransformMessage] = []
        topic = self.roles.topic_of(Role.TF_STATIC)
        for message in self._static.get(topic or "", []):
            if isinstance(message, tuple):
                transforms.extend(message)
        tree = StaticTransformTree(transforms)
        world = config.ingest.world_frame
        world_from_base = tree.lookup(world, root) if root is not None else None
        cameras: dict[str, CameraCalibration] = {}
        for view in self.views:
            info_topic = self.roles.topic_of(Role.CAMERA_INFO, view)
            infos = [
                m
                for m in self._static.get(info_topic or "", [])
                if isinstance(m, CameraInfoMessage)
            ]
            intrinsics = CameraIntrinsics.from_camera_info(infos[0]) if infos else None
            optical = infos[0].frame_id if infos and infos[0].frame_id else f"{view}_optical_frame"
            extrinsics = resolve_camera_extrinsics(
                tree, optical_frame=optical, world_frame=world, robot_links=robot_links
            )
            cameras[view] = CameraCalibration(
                view=view, optical_frame=optical, intrinsics=intrinsics, extrinsics=extrinsics
            )
        return Calibration(
            cameras=cameras,
            world_frame=world,
            base_frame=root,
            world_from_base=None if world_from_base is None else frozen_array(world_from_base),
            urdf_xml=urdf_xml,
            urdf_source=urdf_source,
            meshes=meshes,
        )

    def _meshes(self, urdf_xml: str) -> MeshGeometry:
        """The capsules of the URDF's meshes that can be loaded. A skipped mesh is a warning
        when it was found but is unusable, or when a search path was given (the user asked
        for meshes); otherwise the report's account of the meshes says enough, as a logged
        URDF's package:// files are rarely on the machine that reads the log."""
        urdf_file = self.options.urdf_file
        search = MeshSearch(
            roots=self.options.package_roots,
            urdf_dir=None if urdf_file is None else urdf_file.parent,
        )
        geometry = mesh_geometry(urdf_xml, search)
        for skipped in geometry.skipped:
            if search.roots or skipped.found:
                detail = f"mesh {skipped.filename} of link {skipped.link} skipped: {skipped.reason}"
                self.warnings.append(
                    Problem(kind=ProblemKind.MESH_SKIPPED, file=self.name, detail=detail)
                )
        return geometry

    # -- streaming ---------------------------------------------------------------------------

    def _convert(
        self, topic: str, data: bytes, log_ns: int, publish_ns: int | None, *, count: bool
    ) -> Message | None:
        _, converter, decoder = self._converters[topic]
        repeats = self._repeats.get(topic)
        if repeats is not None:
            repeated = repeats.repeat(data, log_ns, publish_ns)
            if repeated is not None:
                return repeated
        clock = ClockSource(log_ns=log_ns, publish_ns=publish_ns)
        try:
            decoded = decoder(data)
        except Exception as err:
            if count:
                self._problem(ProblemKind.UNDECODABLE, topic, log_ns, f"cannot decode: {err}")
            return None
        try:
            message = converter(decoded, clock)
        except (DropMessage, UnsupportedType, TypeError, ValueError) as err:
            if count:
                self._problem(ProblemKind.DROPPED, topic, log_ns, f"message dropped: {err}")
            return None
        if repeats is not None and isinstance(message, CameraInfoMessage):
            repeats.remember(data, message)
        return message

    def _problem(
        self, kind: ProblemKind, topic: str, log_ns: int, detail: str, *, lost: int = 1
    ) -> None:
        self.reader.problems.append(
            Problem(
                kind=kind,
                file=self.name,
                topic=topic,
                log_ns=log_ns,
                detail=detail,
                lost_messages=lost,
            )
        )
        if topic in self.stats:
            self.stats[topic].dropped += lost

    @property
    def problems(self) -> list[Problem]:
        """Degradations and warnings so far (complete once :meth:`steps` is exhausted)."""
        return [*self.warnings, *self.reader.problems]

    def steps(self, *, keep_images: bool = True) -> Iterator[Step]:
        """Stream the control steps in log-time order (paper Eq. 1 chunks attached)."""
        builder = EpisodeBuilder(self.views, keep_images=keep_images)
        topics = sorted(self.roles.topic_roles)
        reported_non_monotonic: set[str] = set()
        for raw in _actions_last_among_ties(self.reader.messages(topics), self.action_topic):
            message = self._convert(raw.topic, raw.data, raw.log_ns, raw.publish_ns, count=True)
            if message is None or not self._width_matches(raw.topic, raw.log_ns, message):
                continue
            if isinstance(message, ImageMessage):
                message = self._bounded_image(raw.topic, raw.log_ns, message)
                if message is None:
                    continue
            stats = self.stats[raw.topic]
            before = stats.header_non_monotonic
            stats.observe(message)
            if stats.header_non_monotonic > before and raw.topic not in reported_non_monotonic:
                reported_non_monotonic.add(raw.topic)
                self.reader.problems.append(
                    Problem(
                        kind=ProblemKind.NON_MONOTONIC,
                        file=self.name,
                        topic=raw.topic,
                        log_ns=raw.log_ns,
                        detail="header stamp went backwards (first occurrence; all are counted)",
                    )
                )
            key = self.roles.topic_roles[raw.topic]
            if isinstance(message, JointStateMessage) and message.invalid_reason is not None:
                self._problem(
                    ProblemKind.INVALID_JOINT_STATE,
                    raw.topic,
                    raw.log_ns,
                    f"joint state unusable ({message.invalid_reason}); steps using it are invalid",
                    lost=0,  # kept and marked, not dropped
                )
            elif not (isinstance(message, ImageMessage) and not message.data):
                stats.usable += 1
            step = builder.push(key, message)
            if step is not None:
                yield step

    def _bounded_image(self, topic: str, log_ns: int, message: ImageMessage) -> ImageMessage | None:
        """``message`` carrying the configured pixel limit, or ``None`` (a problem) when its
        header declares more pixels, or a compressed frame declares no size at all."""
        limit = self.options.config.ingest.max_image_pixels
        if not message.data:
            return message
        refused = image_size_problem(message, limit)
        if refused is not None:
            self._problem(ProblemKind.DROPPED, topic, log_ns, f"image dropped: {refused}")
            return None
        if message.max_pixels != limit:
            message = dataclasses.replace(message, max_pixels=limit)
        return message

    def _width_matches(self, topic: str, log_ns: int, message: Message) -> bool:
        """Whether ``message`` has its topic's width (the first message's); a change is a
        problem and the message is dropped: a 57-value action among 7-value ones is not an
        action of the same policy, and nothing downstream could compare it."""
        width = message_width(message)
        if width is None:
            return True
        stats = self.stats[topic]
        if stats.width is None:
            stats.width = width
            return True
        if width == stats.width:
            return True
        self._problem(
            ProblemKind.WIDTH_CHANGED,
            topic,
            log_ns,
            f"message dropped: {width} values where the topic's first message had {stats.width}",
        )
        return False

    def require_evidence(self, roles: tuple[Role, ...], command: str) -> None:
        """After :meth:`steps`: the minimum-evidence rule of each of ``roles``.

        A role whose topics carried no usable message at all is no evidence, however many
        messages were logged: when every topic of a role is empty (or all its messages were
        dropped or invalid) ``command`` cannot judge the log and :class:`InputError` (exit 1)
        is raised; when only some cameras are empty, each is a degrading problem (exit 3).
        """
        for role in roles:
            topics = self.role_topics(role)
            empty = [t for t in topics if self.stats[t].usable == 0]
            if not empty:
                continue
            if len(empty) == len(topics):
                topic = empty[0]
                logged = self.channels[topic].message_count
                msg = (
                    f"no usable {role.value} message ({logged} logged; all missing, dropped or "
                    f"invalid), which {command} needs: it would judge the log on no evidence"
                )
                raise InputError(msg, file=self.name, topic=topic)
            for topic in empty:
                self.reader.problems.append(
                    Problem(
                        kind=ProblemKind.NO_EVIDENCE,
                        file=self.name,
                        topic=topic,
                        detail=f"no usable {role.value} message on this topic: its camera "
                        "gave no evidence",
                    )
                )

    def clock_reports(self) -> dict[RoleKey, ClockReport]:
        """Per role, which clocks its topic carries (complete once :meth:`steps` is exhausted)."""
        return {
            self.roles.topic_roles[topic]: stats.clock_report(
                format_has_publish=self.reader.has_publish_time
            )
            for topic, stats in sorted(self.stats.items())
        }

    def close(self) -> None:
        """Close the log."""
        self.reader.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


def message_width(message: Message) -> int | None:
    """The width that must not change along a topic: an action's values, a chunk's columns,
    a joint state's positions (``None`` for other messages)."""
    if isinstance(message, ActionMessage):
        return int(message.action.size)
    if isinstance(message, ActionChunkMessage):
        return int(message.actions.shape[1]) if message.actions.ndim == 2 else None
    if isinstance(message, JointStateMessage):
        return int(message.positions.size)
    return None


def _actions_last_among_ties(
    messages: Iterator[RawMessage], action_topic: str | None
) -> Iterator[RawMessage]:
    """Messages in log-time order, with actions after everything else of the same log time.

    A step holds the latest message of each role with log time <= its action's, so a frame
    logged at the very nanosecond of the action belongs to it whatever the file order.
    """
    held: list[RawMessage] = []
    for raw in messages:
        if held and raw.log_ns != held[0].log_ns:
            yield from sorted(held, key=lambda m: m.topic == action_topic)
            held.clear()
        held.append(raw)
    yield from sorted(held, key=lambda m: m.topic == action_topic)


def no_steps_error(source: EpisodeSource) -> InputError:
    """The error for a log whose action topic yielded no usable step."""
    damage = [p for p in source.problems if p.kind.degrades]
    reason = f" ({damage[0].detail})" if damage else ""
    msg = f"no control step could be read: the action topic has no usable message{reason}"
    return InputError(msg, file=source.name, topic=source.roles.topic_of(Role.ACTION))


def load_episode(
    path: Path, options: LoadOptions | None = None, *, keep_images: bool = False
) -> tuple[Episode, list[Problem]]:
    """Read a whole log into an :class:`Episode` (image payloads only if ``keep_images``).

    Raises :class:`InputError` when no step at all could be read.
    """
    with EpisodeSource(path, options) as source:
        steps = tuple(source.steps(keep_images=keep_images))
        problems = source.problems
        if not steps:
            raise no_steps_error(source)
        episode = Episode(
            name=source.name,
            steps=steps,
            views=source.views,
            calibration=source.calibration,
            policy=source.policy,
            clocks=source.clock_reports(),
        )
        return episode, problems
