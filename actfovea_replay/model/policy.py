"""Policy metadata: how to read the logged actions (control rate, action space, scales)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from enum import StrEnum

#: The gripper dimension of LIBERO's 7-D action [dx, dy, dz, drx, dry, drz, gripper]
#: (-1 open, +1 closed); a log's ``gripper_index`` metadata overrides it for other policies.
LIBERO_GRIPPER_INDEX = 6
#: LIBERO's control rate [Hz]: what a dataset that gives none is assumed to run at.
LIBERO_CONTROL_HZ = 20.0
#: An action moves the robot when the Euclidean norm of its motion dims exceeds this (action
#: units: 0.5 mm or 5 mrad per step at LIBERO's scale). Below it, a policy's settling
#: corrections (a hand levelling itself by a hundredth of a degree) count as rest when the
#: reports count the actions executed after a stop.
REST_ACTION_NORM = 0.01


class ActionSpace(StrEnum):
    """What an executed action's motion dimensions mean."""

    EE_DELTA = "ee_delta"  # LIBERO: [dx, dy, dz, drx, dry, drz, gripper], scaled per step
    JOINT_DELTA = "joint_delta"  # per-joint increments
    JOINT_POSITION = "joint_position"  # absolute joint targets


class PolicyMetadataError(ValueError):
    """Raised when a policy metadata value cannot be parsed; the message names the key."""


POLICY_KEYS = (
    "control_hz",
    "action_space",
    "position_scale_m",
    "rotation_scale_rad",
    "gripper_index",
    "ee_link",
    "chunk_horizon",
    "replan_steps",
    "instruction",
)

#: The range of each numeric key (inclusive; also in ``schemas/policy.schema.json``): wide enough
#: for any real robot policy, narrow enough that a corrupt value cannot pass for a real one.
POLICY_RANGES: dict[str, tuple[float, float]] = {
    "control_hz": (1e-3, 10_000.0),
    "position_scale_m": (1e-9, 10.0),
    "rotation_scale_rad": (1e-9, 2 * math.pi),
    "gripper_index": (-1024, 1023),
    "chunk_horizon": (1, 100_000),
    "replan_steps": (1, 100_000),
}


@dataclass(frozen=True, slots=True, kw_only=True)
class PolicyMetadata:
    """The ``actfovea.policy`` record (docs/log-format.md); ``None`` marks a key the log lacks.

    ``position_scale_m`` and ``rotation_scale_rad`` map a unit ``ee_delta`` action to metres and
    radians per step (LIBERO: 0.05 m and 0.5 rad). ``source`` says where the values came from.
    """

    control_hz: float | None = None
    action_space: ActionSpace | None = None
    position_scale_m: float | None = None
    rotation_scale_rad: float | None = None
    gripper_index: int | None = None
    ee_link: str | None = None
    chunk_horizon: int | None = None
    replan_steps: int | None = None
    instruction: str | None = None
    source: str = "none"

    @classmethod
    def from_mapping(cls, values: Mapping[str, object], *, source: str) -> PolicyMetadata:
        """Parse string (or already typed) values as an MCAP metadata record carries them.

        Unknown keys are rejected, so a typo is not silently ignored.
        """
        unknown = sorted(set(values) - set(POLICY_KEYS))
        if unknown:
            msg = (
                f"unknown policy metadata key(s) {unknown}; "
                f"expected a subset of {list(POLICY_KEYS)}"
            )
            raise PolicyMetadataError(msg)

        def text(key: str) -> str | None:
            value = values.get(key)
            if value is None or (isinstance(value, str) and value.strip() == ""):
                return None
            return str(value).strip()

        def number(key: str, kind: type[int] | type[float]) -> float | int | None:
            raw = text(key)
            if raw is None:
                return None
            try:
                value = kind(float(raw)) if kind is float else int(raw)
            except (ValueError, OverflowError) as err:
                msg = f"policy metadata {key}={raw!r} is not a valid {kind.__name__}"
                raise PolicyMetadataError(msg) from err
            low, high = POLICY_RANGES[key]
            # NaN fails both comparisons, and 1e400 reads as inf: neither passes for "absent".
            if math.isfinite(value) and value <= 0 < low:
                msg = f"policy metadata {key}={value!r} must be positive"
                raise PolicyMetadataError(msg)
            if not (math.isfinite(value) and low <= value <= high):
                msg = (
                    f"policy metadata {key}={raw!r} must be a finite number in [{low:g}, {high:g}]"
                )
                raise PolicyMetadataError(msg)
            return value

        action_space_text = text("action_space")
        try:
            action_space = ActionSpace(action_space_text) if action_space_text else None
        except ValueError as err:
            allowed = [a.value for a in ActionSpace]
            msg = f"policy metadata action_space={action_space_text!r} is not one of {allowed}"
            raise PolicyMetadataError(msg) from err
        control_hz = number("control_hz", float)
        return cls(
            control_hz=None if control_hz is None else float(control_hz),
            action_space=action_space,
            position_scale_m=_opt_float(number("position_scale_m", float)),
            rotation_scale_rad=_opt_float(number("rotation_scale_rad", float)),
            gripper_index=_opt_int(number("gripper_index", int)),
            ee_link=text("ee_link"),
            chunk_horizon=_opt_int(number("chunk_horizon", int)),
            replan_steps=_opt_int(number("replan_steps", int)),
            instruction=text("instruction"),
            source=source,
        )

    def to_record(self) -> dict[str, str]:
        """The string-valued record written as MCAP metadata (keys with values only)."""
        record: dict[str, str] = {}
        for key, value in asdict(self).items():
            if key == "source" or value is None:
                continue
            record[key] = value.value if isinstance(value, StrEnum) else str(value)
        return record


def _opt_float(value: float | int | None) -> float | None:
    return None if value is None else float(value)


def _opt_int(value: float | int | None) -> int | None:
    return None if value is None else int(value)
