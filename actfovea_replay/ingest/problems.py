"""Problems met while reading a log: counted, reported, and mapped to the exit-code table."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from actfovea_replay.errors import printable


class ProblemKind(StrEnum):
    """What went wrong; ``degrades`` says whether the run finishes with exit code 3."""

    TRUNCATED = "truncated"  # the file ends inside a record; later messages are lost
    CORRUPT_CHUNK = "corrupt_chunk"  # a chunk failed its CRC or could not be decompressed
    UNDECODABLE = "undecodable"  # one message's payload could not be deserialized
    DROPPED = "dropped"  # one message decoded but is unusable (e.g. image size vs encoding)
    INVALID_JOINT_STATE = "invalid_joint_state"  # NaN or mismatched names: step marked invalid
    NON_MONOTONIC = "non_monotonic"  # header stamps go backwards on a topic
    UNUSED_TOPIC = "unused_topic"  # a topic with no role: ignored (warning)
    IGNORED_DUPLICATE = "ignored_duplicate"  # a second topic for a role already taken (warning)
    MISSING_ROLE = "missing_role"  # a role later commands need is absent or unreadable (warning)
    WIDTH_CHANGED = "width_changed"  # a message's width differs from its topic's first: dropped
    NO_EVIDENCE = "no_evidence"  # a needed topic carried no usable message at all
    MESH_SKIPPED = "mesh_skipped"  # a URDF mesh left out of the silhouette (warning)

    @property
    def degrades(self) -> bool:
        """True when the problem makes the command finish with :attr:`ExitCode.DEGRADED`."""
        return self not in (
            ProblemKind.UNUSED_TOPIC,
            ProblemKind.IGNORED_DUPLICATE,
            ProblemKind.MISSING_ROLE,
            ProblemKind.MESH_SKIPPED,
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class Problem:
    """One problem, located by file, topic and log time where they apply.

    ``lost_messages`` counts messages that could not be used; ``lost_is_lower_bound`` is True when
    the true number is unknowable (a truncated file loses the index that would count the rest).
    """

    kind: ProblemKind
    file: str
    detail: str
    topic: str | None = None
    log_ns: int | None = None
    lost_messages: int = 0
    lost_is_lower_bound: bool = False

    def one_line(self) -> str:
        """``file, topic T, log time N ns: detail`` (the shape of every diagnostic we print)."""
        where = [printable(self.file)]
        if self.topic is not None:
            where.append(f"topic {printable(self.topic)}")
        if self.log_ns is not None:
            where.append(f"log time {self.log_ns} ns")
        return f"{', '.join(where)}: {printable(' '.join(self.detail.split()))}"


def lost_message_count(problems: list[Problem] | tuple[Problem, ...]) -> tuple[int, bool]:
    """(messages lost in all problems, whether that is only a lower bound)."""
    total = sum(p.lost_messages for p in problems)
    return total, any(p.lost_is_lower_bound for p in problems)
