"""The disturbance core, one control step at a time: used inside a sim loop and by ``inject``.

:class:`ObservationDisturber` handles the frame-level disturbances (overlay, delay, freeze);
:class:`ChunkDisturber` handles drift; :class:`Disturber` bundles both for a sim loop. All are
pure (numpy/OpenCV, no I/O) and deterministic from the config (its seed included).

The frame-level decisions live in :meth:`ObservationDisturber.plan`, which needs only the step,
the stream and the header stamp; :meth:`ObservationDisturber.process` adds the pixels. The offline
``inject`` command calls :meth:`plan` and moves payload bytes (so delayed and frozen frames keep
their exact source bytes), the sim calls :meth:`process`; both therefore make the same decisions.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from actfovea_replay.disturb.patterns import OverlayPainter
from actfovea_replay.disturb.spec import (
    GRIPPER_DIM,
    MOTION_DIMS,
    DelayConfig,
    DisturbanceConfig,
    DriftConfig,
    DriftPhase,
    FreezeConfig,
    OverlayConfig,
    StampMode,
    spec_text,
)
from actfovea_replay.disturb.truth import GroundTruth

UInt8Array = npt.NDArray[np.uint8]
FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True, kw_only=True)
class FramePlan:
    """What to do with the ``index``-th frame of ``stream`` (logged at control step ``step``).

    ``source_index`` is the frame of the same stream whose content is shown (``index`` itself
    unless delay or freeze substitutes an older one). ``header_ns`` is the stamp to write.
    ``overlay`` asks for the pattern to be blended in. ``repeat`` counts freeze repeats (1, 2, ...;
    0 otherwise), for :func:`~actfovea_replay.disturb.payload.vary_payload`. ``changed`` is True
    when the output frame is not the input frame.
    """

    stream: str
    index: int
    step: int
    source_index: int
    header_ns: int | None
    overlay: bool = False
    repeat: int = 0
    changed: bool = False


def _in_window(step: int, onset: int, end: int | None) -> bool:
    return step >= onset and (end is None or step < end)


class ObservationDisturber:
    """Frame-level disturbances for any number of streams (camera views), one frame at a time.

    ``config`` may be any disturbance (or ``None``); drift and ``None`` pass frames through.
    Per stream, frames are counted from 0 in call order; call once per frame, in time order.
    """

    def __init__(self, config: DisturbanceConfig | None) -> None:
        self.config = config
        self._painter = OverlayPainter(config) if isinstance(config, OverlayConfig) else None
        self._count: dict[str, int] = {}
        depth = config.frames + 1 if isinstance(config, DelayConfig) else 1
        self._history: dict[str, deque[tuple[int, int | None]]] = {}
        self._depth = depth
        self._trigger: dict[str, tuple[int, int | None]] = {}
        self._repeats: dict[str, int] = {}
        self._pixels: dict[str, dict[int, UInt8Array]] = {}
        self._changed: dict[str, list[int]] = {}
        self._changed_log_ns: dict[str, list[int]] = {}

    @property
    def active(self) -> bool:
        """True when this config changes frames at all."""
        return self.config is not None and self.config.acts_on == "observation"

    def plan(self, step: int, stream: str, header_ns: int | None) -> FramePlan:
        """Decide the next frame of ``stream``; advances the stream's state (not the record)."""
        index = self._count.get(stream, 0)
        self._count[stream] = index + 1
        history = self._history.setdefault(stream, deque(maxlen=self._depth))
        history.append((index, header_ns))
        config = self.config
        unchanged = FramePlan(
            stream=stream, index=index, step=step, source_index=index, header_ns=header_ns
        )
        if isinstance(config, OverlayConfig):
            if not _in_window(step, config.onset, config.end):
                return unchanged
            return FramePlan(
                stream=stream,
                index=index,
                step=step,
                source_index=index,
                header_ns=header_ns,
                overlay=True,
                changed=True,
            )
        if isinstance(config, DelayConfig):
            if not _in_window(step, config.onset, config.end):
                return unchanged
            source, source_header = history[0]  # frame index - k, or the oldest there is
            if source == index:
                return unchanged
            stamp = source_header if config.stamps is StampMode.HONEST else header_ns
            return FramePlan(
                stream=stream,
                index=index,
                step=step,
                source_index=source,
                header_ns=stamp,
                changed=True,
            )
        if isinstance(config, FreezeConfig):
            if step < config.onset:
                return unchanged
            if stream not in self._trigger:
                self._trigger[stream] = (index, header_ns)
                return unchanged
            trigger, trigger_header = self._trigger[stream]
            repeat = self._repeats.get(stream, 0) + 1
            self._repeats[stream] = repeat
            stamp = trigger_header if config.stamps is StampMode.HONEST else header_ns
            return FramePlan(
                stream=stream,
                index=index,
                step=step,
                source_index=trigger,
                header_ns=stamp,
                repeat=repeat,
                changed=True,
            )
        return unchanged

    def commit(self, plan: FramePlan, *, log_ns: int | None = None) -> None:
        """Record ``plan`` in the ground truth (call only for changes actually applied)."""
        if not plan.changed:
            return
        self._changed.setdefault(plan.stream, []).append(plan.index)
        if log_ns is not None:
            self._changed_log_ns.setdefault(plan.stream, []).append(log_ns)

    def process_frame(
        self, step: int, stream: str, rgb: UInt8Array, header_ns: int | None
    ) -> tuple[UInt8Array, FramePlan]:
        """Pixels and plan of the next frame; the plan is not committed."""
        plan = self.plan(step, stream, header_ns)
        store = self._pixels.setdefault(stream, {})
        trigger = self._trigger.get(stream)
        is_trigger = trigger is not None and trigger[0] == plan.index
        if isinstance(self.config, DelayConfig) or is_trigger:
            frozen = np.array(rgb, dtype=np.uint8, copy=True)
            frozen.setflags(write=False)
            store[plan.index] = frozen
            if isinstance(self.config, DelayConfig):
                for old in [i for i in store if i < plan.index - self.config.frames]:
                    del store[old]
        if plan.overlay:
            assert self._painter is not None
            return self._painter.apply(rgb), plan
        if plan.source_index != plan.index:
            return store[plan.source_index], plan
        return rgb, plan

    def process(
        self,
        step: int,
        view: str,
        rgb: UInt8Array,
        header_ns: int,
        *,
        log_ns: int | None = None,
    ) -> tuple[UInt8Array, int, bool]:
        """(frame to show, header stamp to give it, changed) for the next frame of ``view``.

        ``rgb`` is (H, W, 3) uint8 and is never modified; a returned substitute may be read-only.
        ``log_ns``, when given, is recorded in the ground truth.
        """
        out, plan = self.process_frame(step, view, rgb, header_ns)
        self.commit(plan, log_ns=log_ns)
        stamp = header_ns if plan.header_ns is None else plan.header_ns
        return out, stamp, plan.changed

    def ground_truth(self) -> GroundTruth:
        """What was changed so far (frames per stream)."""
        return ground_truth_for(
            self.config,
            frames={k: tuple(v) for k, v in self._changed.items()},
            frame_log_ns={k: tuple(v) for k, v in self._changed_log_ns.items()},
        )


def raised_cosine(x: float) -> float:
    """0 at x <= 0, 1 at x >= 1, ``(1 - cos(pi x)) / 2`` between (C1-smooth)."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return 0.5 * (1.0 - math.cos(math.pi * x))


class ChunkDisturber:
    """Smooth, phase-conditioned action-chunk drift (see :class:`DriftConfig`).

    Call :meth:`process` once per policy query, in step order. Other configs pass chunks through.
    """

    def __init__(self, config: DisturbanceConfig | None) -> None:
        self.config = config
        self._direction = config.unit_direction() if isinstance(config, DriftConfig) else None
        self._level = 0.0
        self._last_step: int | None = None
        self._changed: list[int] = []

    @property
    def active(self) -> bool:
        """True when this config changes chunks at all."""
        return isinstance(self.config, DriftConfig)

    def envelope(self, step: int, *, gripper_open: bool) -> float:
        """Advance the phase gate to ``step`` and return the envelope in [0, 1] there."""
        config = self.config
        if not isinstance(config, DriftConfig):
            return 0.0
        in_window = _in_window(step, config.onset, config.end)
        phase_ok = (
            config.phase is DriftPhase.ANY
            or (config.phase is DriftPhase.APPROACH and gripper_open)
            or (config.phase is DriftPhase.TRANSPORT and not gripper_open)
        )
        previous = step - 1 if self._last_step is None else self._last_step
        elapsed = max(step - previous, 0)
        self._last_step = max(step, previous)
        if in_window and phase_ok:
            elapsed = min(elapsed, step - config.onset + 1)
            self._level = min(1.0, self._level + elapsed / config.ramp)
        else:
            self._level = max(0.0, self._level - elapsed / config.ramp)
        if not in_window:
            return 0.0
        taper = 1.0 if config.end is None else raised_cosine((config.end - step) / config.ramp)
        return raised_cosine(self._level) * taper

    def drift(self, step: int, horizon: int, *, gripper_open: bool) -> FloatArray:
        """The (horizon, 6) offset added to the motion dims at ``step`` (advances the gate)."""
        level = self.envelope(step, gripper_open=gripper_open)
        if not isinstance(self.config, DriftConfig) or self._direction is None:
            return np.zeros((horizon, MOTION_DIMS))
        growth = (np.arange(horizon, dtype=np.float64) + 1.0) / horizon
        offset: FloatArray = (
            self.config.magnitude * level * growth[:, None] * self._direction[None, :]
        )
        return offset

    def process(self, step: int, chunk: FloatArray, *, gripper_open: bool) -> FloatArray:
        """The chunk (H, D >= 7) with the drift added to dims 0..5; a new array, gripper intact."""
        actions = np.asarray(chunk, dtype=np.float64)
        if actions.ndim != 2 or actions.shape[1] <= GRIPPER_DIM:
            msg = f"expected an (H, 7) action chunk, got shape {actions.shape}"
            raise ValueError(msg)
        out: FloatArray = np.array(actions, copy=True)
        if not self.active:
            return out
        offset = self.drift(step, int(actions.shape[0]), gripper_open=gripper_open)
        if np.any(offset != 0.0):
            out[:, :MOTION_DIMS] += offset
            self._changed.append(step)
        return out

    def ground_truth(self) -> GroundTruth:
        """What was changed so far (the steps whose chunk drifted)."""
        return ground_truth_for(self.config, chunk_steps=tuple(self._changed))


class Disturber:
    """Both disturbers for one episode of a sim loop; :meth:`ground_truth` merges their records."""

    def __init__(self, config: DisturbanceConfig | None) -> None:
        self.config = config
        self.observation = ObservationDisturber(config)
        self.chunk = ChunkDisturber(config)

    def ground_truth(self) -> GroundTruth:
        """The episode's ground truth so far."""
        frames = self.observation.ground_truth()
        return ground_truth_for(
            self.config,
            frames=frames.frames,
            frame_log_ns=frames.frame_log_ns,
            chunk_steps=self.chunk.ground_truth().chunk_steps,
        )


def ground_truth_for(
    config: DisturbanceConfig | None,
    *,
    frames: dict[str, tuple[int, ...]] | None = None,
    frame_log_ns: dict[str, tuple[int, ...]] | None = None,
    views: dict[str, str] | None = None,
    chunk_steps: tuple[int, ...] = (),
) -> GroundTruth:
    """A :class:`GroundTruth` for ``config`` with the given change records."""
    return GroundTruth(
        type="none" if config is None else config.kind,
        onset_step=0 if config is None else config.onset_step,
        end_step=None if config is None else config.end_step,
        parameters={} if config is None else config.parameters(),
        spec=spec_text(config),
        frames=dict(frames or {}),
        frame_log_ns=dict(frame_log_ns or {}),
        views=dict(views or {}),
        chunk_steps=chunk_steps,
    )
