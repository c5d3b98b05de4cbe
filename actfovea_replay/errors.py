"""One error tree and one exit-code table for every command.

Library code raises these; the CLI prints ``ERROR: <message>`` on one line and exits with the
error's ``exit_code``. The table is documented in README.md ("Exit codes").
"""

from __future__ import annotations

import unicodedata
from enum import IntEnum

#: Unicode categories never printed raw: control, format, separator and unassigned characters
#: (a newline or an ANSI escape in a log's name would break the one-line-per-log output).
_UNPRINTABLE_CATEGORIES = frozenset({"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"})


def printable(text: str) -> str:
    """``text`` with every control or format character escaped (``\\n``, ``\\x1b``, ``\\u202e``),
    so a name from a file or a log prints on one line and cannot drive the terminal."""
    if text.isprintable():
        return text
    return "".join(
        char.encode("unicode_escape").decode("ascii")
        if unicodedata.category(char) in _UNPRINTABLE_CATEGORIES
        else char
        for char in text
    )


class ExitCode(IntEnum):
    """Process exit codes shared by every ``actfovea`` command.

    When several apply, the first in the order USAGE, ERROR, CHECK_FAILED, DEGRADED wins
    (see :func:`combine_exit_codes`).
    """

    OK = 0
    ERROR = 1  # nothing usable could be read, or a log in a batch failed
    USAGE = 2  # bad flags, or a topic map naming a topic the log lacks
    DEGRADED = 3  # finished, but messages were dropped or unreadable (counted in the output)
    CHECK_FAILED = 4  # a --fail-on or regression check tripped


_PRECEDENCE = (ExitCode.USAGE, ExitCode.ERROR, ExitCode.CHECK_FAILED, ExitCode.DEGRADED)


def combine_exit_codes(codes: list[ExitCode] | tuple[ExitCode, ...]) -> ExitCode:
    """The exit code of a run in which each of ``codes`` applied (order 2, 1, 4, 3)."""
    for code in _PRECEDENCE:
        if code in codes:
            return code
    return ExitCode.OK


class ActFoveaError(Exception):
    """Root of every error this project raises on purpose."""

    exit_code: ExitCode = ExitCode.ERROR

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        topic: str | None = None,
        stamp_ns: int | None = None,
    ) -> None:
        self.message = message
        self.file = file
        self.topic = topic
        self.stamp_ns = stamp_ns
        super().__init__(self.one_line())

    def one_line(self) -> str:
        """``file: topic @ t=...ns: message``, naming only the parts that apply."""
        where = []
        if self.file is not None:
            where.append(printable(self.file))
        if self.topic is not None:
            where.append(f"topic {printable(self.topic)}")
        if self.stamp_ns is not None:
            where.append(f"log time {self.stamp_ns} ns")
        text = printable(" ".join(self.message.split()))
        return f"{', '.join(where)}: {text}" if where else text


class UsageError(ActFoveaError):
    """Raised for bad arguments or a topic map that names topics the log lacks."""

    exit_code = ExitCode.USAGE


class InputError(ActFoveaError):
    """Raised when an input log (or a file given with it) cannot be used at all."""

    exit_code = ExitCode.ERROR


class LogFormatError(InputError):
    """Raised when a path is missing, is not a log this tool reads, or is unreadable."""


class MissingRoleError(InputError):
    """Raised when a log lacks a topic role the command needs (with a mapping hint)."""


class UnsupportedMessageError(InputError):
    """Raised when a topic the command needs carries a message type or encoding we cannot decode."""


class ConfigError(UsageError):
    """Raised when a config, topic map or policy file fails validation."""


class OptionalDependencyError(ActFoveaError):
    """Raised when an optional extra is needed but not installed."""

    exit_code = ExitCode.ERROR
