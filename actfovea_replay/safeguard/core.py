"""The safeguard: one object that wraps a policy at its observation-action interface.

``Safeguard.step(step) -> SafeguardStep`` runs at every control step: the monitor (Eqs. 2-4 and
the router), the monitor stage of the executor (a risk rise cuts the committed prefix), and,
when the committed plan is used up, a query: the candidate bank builds the observations the
threat calls for, the policy answers them in priority order (expanding only when the evidence
and the first verification justify it), the verifier scores each chunk (Eq. 6), selection and the
overlay rule pick one, and the executor bounds it (Eq. 7). Under a hold no query is made: a guard
chunk is emitted. Every query leaves a :class:`Decision` record.

The safeguard reads only what a log holds (the episode model's :class:`Step`), so the same object
serves a live control loop, an open-loop replay of a recorded log and the closed-loop simulator.
It never reads files, prints or touches a visualizer.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np
from numpy.typing import NDArray

from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.model.episode import Step
from actfovea_replay.model.policy import LIBERO_GRIPPER_INDEX
from actfovea_replay.monitor.context import MonitorContext
from actfovea_replay.monitor.core import Monitor
from actfovea_replay.monitor.foveation import BackgroundMask, foveate, preserve_mask
from actfovea_replay.monitor.results import RouterState, StepResult
from actfovea_replay.safeguard.bank import (
    CandidateKind,
    OverlayEstimate,
    Repair,
    admit_repair,
    align_reference,
    deblend,
    estimate_overlay,
    grow_repair_box,
    onset_contrast,
    refine_pattern,
    stabilize,
)
from actfovea_replay.safeguard.executor import (
    ExecutionPlan,
    Executor,
    MonitorDecision,
    MonitorMode,
    bounded_execution,
    monitor_decision,
)
from actfovea_replay.safeguard.policies import CandidatePolicy, Unanswerable, observation_from_step
from actfovea_replay.safeguard.verifier import (
    Verification,
    VerifierMode,
    apply_envelope,
    overlay_choice,
    select,
    verify,
)

FloatArray = NDArray[np.float64]
Images = dict[str, NDArray[np.uint8]]

#: Candidates per router state, highest priority first (the raw path is the conservative one).
PRIORITY: Mapping[RouterState, tuple[CandidateKind, ...]] = MappingProxyType(
    {
        RouterState.CONSISTENT: (CandidateKind.RAW, CandidateKind.FOVEATED),
        RouterState.DRIFT: (CandidateKind.RAW, CandidateKind.FOVEATED),
        RouterState.UNKNOWN: (CandidateKind.FOVEATED, CandidateKind.RAW),
        RouterState.DELAY: (CandidateKind.STABILIZED, CandidateKind.RAW, CandidateKind.FOVEATED),
        RouterState.OVERLAY: (CandidateKind.RAW, CandidateKind.DEBLENDED, CandidateKind.FOVEATED),
        RouterState.FREEZE: (),
    }
)

#: Frames kept per camera for the overlay repair's clean reference.
REFERENCE_BUFFER_FRAMES = 64

#: The components an ablation can switch off (paper, "Mechanism Analysis").
ABLATIONS = (
    "threat-typing",
    "recovery-bank",
    "candidate-expansion",
    "action-verification",
    "hold-safe-fail",
)


#: The foveated candidate's region: ``dynamic`` (contact disk and motion corridor, Eq. 2, with
#: the monitor's background EMA), ``contact-only`` (the contact disk alone) or ``static`` (the
#: contact disk where the episode's first step put it, never moved).
FOVEA_VARIANTS = ("dynamic", "contact-only", "static")


@dataclass(frozen=True, slots=True, kw_only=True)
class Ablation:
    """Which components run (all by default). Off: ``threat_typing`` routes all non-freeze
    evidence to ``unknown``; ``recovery_bank`` leaves only the raw candidate;
    ``candidate_expansion`` asks only the first candidate; ``action_verification`` executes the
    first answered candidate unverified (normal mode); ``hold_safe_fail`` never holds or fails
    safe (the policy is asked and its chunk executed)."""

    threat_typing: bool = True
    recovery_bank: bool = True
    candidate_expansion: bool = True
    action_verification: bool = True
    hold_safe_fail: bool = True

    @classmethod
    def without(cls, names: tuple[str, ...] | list[str]) -> Ablation:
        """All components but ``names`` (from :data:`ABLATIONS`)."""
        unknown = [name for name in names if name not in ABLATIONS]
        if unknown:
            msg = f"unknown ablation {unknown[0]!r}: expected one of {', '.join(ABLATIONS)}"
            raise ValueError(msg)
        return cls(**{name.replace("-", "_"): False for name in names})


@dataclass(frozen=True, slots=True, kw_only=True)
class CandidateTrial:
    """One candidate the policy was asked about: answered or not, and its verification."""

    kind: CandidateKind
    answered: bool
    score: float = math.nan
    mode: VerifierMode | None = None
    terms: Mapping[str, float] = field(default_factory=dict)
    note: str = ""


@dataclass(frozen=True, slots=True, kw_only=True)
class Decision:
    """What the safeguard did at one query (or guard) step."""

    step: int
    t_ns: int
    state: RouterState
    risk: float
    monitor_mode: MonitorMode
    queried: bool
    trials: tuple[CandidateTrial, ...]
    chosen: CandidateKind | None
    verifier_mode: VerifierMode | None
    scale: float
    horizon: int
    holding: bool
    reversed: bool
    repair_admitted: bool | None
    repair_quality: float
    reason: str


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class SafeguardStep:
    """The safeguard's output at one control step: the action to execute and why."""

    step: int
    action: FloatArray
    monitor: StepResult
    decision: Decision | None
    cut: bool


@dataclass(slots=True)
class _OverlayRepairState:
    onset: int
    boxes: dict[str, tuple[int, int, int, int]]
    estimates: dict[str, OverlayEstimate]
    references: dict[str, NDArray[np.uint8]]
    # Overlaid frames the estimates were made from (they are made again as more arrive, up to
    # recovery.pattern_frames).
    frames_used: int = 0


class Safeguard:
    """ActFovea around one policy, one episode at a time (:meth:`reset` between episodes)."""

    def __init__(
        self,
        context: MonitorContext,
        policy: CandidatePolicy,
        config: ActFoveaConfig | None = None,
        *,
        instruction: str = "",
        replan_steps: int | None = None,
        ablation: Ablation | None = None,
        fovea: str = "dynamic",
    ) -> None:
        if fovea not in FOVEA_VARIANTS:
            msg = f"unknown fovea {fovea!r}: expected one of {', '.join(FOVEA_VARIANTS)}"
            raise ValueError(msg)
        self.context = context
        self.ablation = ablation or Ablation()
        self.fovea = fovea
        self._static_centres: dict[str, tuple[float, float]] = {}
        self.policy = policy
        self.config = config or ActFoveaConfig()
        self.instruction = instruction or context.policy.instruction or ""
        self.replan_steps = replan_steps or context.policy.replan_steps or 5
        gripper = context.policy.gripper_index
        self.gripper_index = LIBERO_GRIPPER_INDEX if gripper is None else gripper
        self.monitor = Monitor(context, self.config)
        #: B-bar_t per camera (Eq. 3), fed with the monitor's preserve masks: only the dynamic
        #: fovea's candidate reads it.
        self._backgrounds = {view: BackgroundMask(self.config.foveation) for view in context.views}
        self.executor = Executor()
        self._frames: dict[str, deque[tuple[int, NDArray[np.uint8]]]] = {
            view: deque(maxlen=REFERENCE_BUFFER_FRAMES) for view in context.views
        }
        self._repair: _OverlayRepairState | None = None
        self._chunk: FloatArray | None = None
        self._chunk_step = 0
        # The chosen chunk (as bounded by the envelope) and how its rows were executed: the
        # motion scale of each row so far, told to the policy at its next query.
        self._chosen: FloatArray | None = None
        self._row_prescale: FloatArray = np.ones(0)
        self._executed_scales: list[float] = []
        self._width = 7
        self._temporary_hold = 0
        self._step_index = 0

    @property
    def chunk_in_force(self) -> tuple[FloatArray | None, int]:
        """The chunk the executor is working through and the step it was chosen at (None after
        a hold): what an online caller records as the chunk in force."""
        return self._chunk, self._chunk_step

    def reset(self) -> None:
        """A new episode: fresh monitor, executor, buffers and policy."""
        self.monitor = Monitor(self.context, self.config)
        for background in self._backgrounds.values():
            background.reset()
        self.executor.reset()
        for frames in self._frames.values():
            frames.clear()
        self._repair = None
        self._chunk = None
        self._chosen = None
        self._row_prescale = np.ones(0)
        self._executed_scales = []
        self._temporary_hold = 0
        self._step_index = 0
        self._static_centres.clear()
        self.policy.reset()

    # -- the control step ------------------------------------------------------------------

    def step(self, step: Step) -> SafeguardStep:
        """Consume control step t and return the action to execute at t."""
        self._step_index = step.index
        result = self.monitor.step(step)
        if self.fovea == "dynamic":
            for view, mask in self.monitor.masks.items():
                if mask is not None:
                    self._backgrounds[view].advance(mask)
        untyped = (RouterState.CONSISTENT, RouterState.FREEZE)
        if not self.ablation.threat_typing and result.state not in untyped:
            result = replace(result, state=RouterState.UNKNOWN)
        images: Images = {v: im for v, im in self.monitor.images.items() if im is not None}
        for view, image in images.items():
            self._frames[view].append((step.index, image))
        # The router holds both behind the freeze latch (unrecoverable) and while evidence is
        # being confirmed (the temporary hold of the unknown state, executor.hold_while_unknown).
        latched = result.hold and not result.recoverable
        executor = self.config.executor
        mode = monitor_decision(result.risk, result.state, hold_latched=latched, config=executor)
        # A region being confirmed needs the robot to move (a paused robot part also stays put),
        # so the temporary hold it causes is bounded: past max_temporary_hold_steps the policy
        # is asked again and its chunk executed damped and short.
        stale = result.signals.get("stale_streak", 0.0) > 0.0
        temporary = mode.mode is MonitorMode.HOLD and not mode.unrecoverable and not stale
        self._temporary_hold = self._temporary_hold + 1 if temporary else 0
        if temporary and self._temporary_hold > executor.max_temporary_hold_steps:
            mode = MonitorDecision(
                mode=MonitorMode.SHORTEN,
                scale=executor.damp_scale,
                horizon=executor.shorten_horizon_steps,
            )
        if not self.ablation.hold_safe_fail and mode.mode is MonitorMode.HOLD:
            mode = MonitorDecision(mode=MonitorMode.PRESERVE, scale=1.0, horizon=None)
        cut = self.executor.cut_if_riskier(mode)
        action = self.executor.next_action()
        decision = None
        if action is None:
            plan, decision = self._plan(step, result, mode, images)
            self.executor.commit(plan)
            action = self.executor.next_action()
            if action is None:  # an empty plan cannot happen; hold rather than crash
                action = np.zeros(self._width)
        row = self.executor.last_row
        if row is not None and row < len(self._row_prescale):
            self._executed_scales.append(float(self._row_prescale[row]) * self.executor.last_scale)
        return SafeguardStep(
            step=step.index, action=action, monitor=result, decision=decision, cut=cut
        )

    # -- one query -------------------------------------------------------------------------

    def _plan(
        self, step: Step, result: StepResult, mode: MonitorDecision, images: Images
    ) -> tuple[ExecutionPlan, Decision]:
        threat = result.state
        # A stale run being confirmed may be a freeze: the robot holds at once. A region being
        # confirmed (an overlay proposal) leaves the views fresh: the plan in force goes on.
        stale = result.signals.get("stale_streak", 0.0) > 0.0
        if mode.mode is MonitorMode.HOLD and not mode.unrecoverable and not stale:
            rest = self._rest_of_chunk()
            if self.config.executor.continue_while_holding and rest is not None:
                # Uncertain observations do not reach the policy; the robot goes on with the
                # plan it had, damped and short, while the evidence is confirmed.
                careful = MonitorDecision(
                    mode=MonitorMode.SHORTEN,
                    scale=self.config.executor.damp_scale,
                    horizon=self.config.executor.shorten_horizon_steps,
                )
                self._chunk_step = step.index
                self._chunk = rest
                return self._finish(
                    step=step,
                    result=result,
                    mode=careful,
                    chunk=rest,
                    first_row=len(self._executed_scales),
                    reason="temporary hold: the plan in force, damped and short",
                )
        if mode.mode is MonitorMode.HOLD:
            reason = "unrecoverable hold: guard chunk" if mode.unrecoverable else "hold"
            return self._finish(
                step=step,
                result=result,
                mode=mode,
                reason=reason,
            )
        order = PRIORITY.get(threat, (CandidateKind.RAW,))
        if not self.ablation.recovery_bank:
            order = (CandidateKind.RAW,)
        if not self.ablation.candidate_expansion:
            order = order[:1]
        repair = self._overlay_repair(result, images) if threat is RouterState.OVERLAY else None
        admitted = None if repair is None else repair[1]
        quality = 0.0 if repair is None else repair[2]
        trials: list[CandidateTrial] = []
        answered: dict[CandidateKind, tuple[FloatArray, Verification, CandidatePolicy]] = {}
        for rank, kind in enumerate(order):
            if rank > 0 and not self._expand(threat, result, answered, admitted, kind):
                continue
            candidate = self._candidate_images(kind, result, images, repair)
            if candidate is None:
                trials.append(CandidateTrial(kind=kind, answered=False, note="not built"))
                continue
            trial, outcome = self._try(kind, candidate, step, threat)
            trials.append(trial)
            if outcome is not None:
                answered[kind] = outcome
        if not answered:
            reason = "no candidate answered: hold"
            return self._finish(
                step=step,
                result=result,
                mode=mode,
                trials=tuple(trials),
                admitted=admitted,
                quality=quality,
                reason=reason,
            )
        chosen, reason = self._choose(threat, answered, quality, admitted)
        chunk, verification, fork = answered[chosen]
        prescale = np.ones(chunk.shape[0])
        if threat is RouterState.OVERLAY and chosen is CandidateKind.DEBLENDED:
            raw_chunk = chunk
            chunk = apply_envelope(chunk, self.config.verifier, self.config.chunk_geometry)
            verification = self._verify(chosen, chunk, threat)
            prescale = _row_scales(raw_chunk, chunk, self.gripper_index)
        self.policy.adopt(fork)
        self._chunk, self._chunk_step = chunk, step.index
        self._chosen, self._row_prescale, self._executed_scales = chunk, prescale, []
        return self._finish(
            step=step,
            result=result,
            mode=mode,
            trials=tuple(trials),
            chunk=chunk,
            verification=verification,
            admitted=admitted,
            quality=quality,
            reason=reason,
        )

    def _expand(
        self,
        threat: RouterState,
        result: StepResult,
        answered: Mapping[CandidateKind, tuple[FloatArray, Verification, CandidatePolicy]],
        admitted: bool | None,
        kind: CandidateKind,
    ) -> bool:
        """Whether to query one more candidate: an overlay with an admitted repair compares raw
        and repaired; otherwise only under suspicious evidence (a recoverable threat, or risk at
        least ``expand_min_risk``) when the first verification fell short of normal."""
        config = self.config.verifier
        if threat is RouterState.OVERLAY and kind is CandidateKind.DEBLENDED:
            return bool(admitted)
        suspicious = threat in (RouterState.DELAY, RouterState.DRIFT, RouterState.OVERLAY)
        suspicious = suspicious or result.risk >= config.expand_min_risk
        if not suspicious:
            return False
        if not answered:
            return True
        best = max(v.score for _, v, _ in answered.values())
        return best < config.normal_min_score

    def _choose(
        self,
        threat: RouterState,
        answered: Mapping[CandidateKind, tuple[FloatArray, Verification, CandidatePolicy]],
        quality: float,
        admitted: bool | None,
    ) -> tuple[CandidateKind, str]:
        if not self.ablation.action_verification:
            first = next(k for k in PRIORITY.get(threat, ()) + tuple(answered) if k in answered)
            return first, "verification off: the first answered candidate"
        raw = answered.get(CandidateKind.RAW)
        repaired = answered.get(CandidateKind.DEBLENDED)
        if threat is RouterState.OVERLAY and admitted and raw is not None and repaired is not None:
            choice = overlay_choice(
                raw=raw[1],
                raw_chunk=raw[0],
                repaired=repaired[1],
                repaired_chunk=repaired[0],
                reconstruction_quality=quality,
                config=self.config.verifier,
                geometry=self.config.chunk_geometry,
            )
            return choice.candidate, f"overlay rule: {choice.reason}"
        ordered = [answered[k][1] for k in PRIORITY.get(threat, ()) if k in answered]
        ordered += [v for k, (_, v, _) in answered.items() if v not in ordered]
        best = select(ordered, threat, self.config.verifier)
        return best.candidate, "highest utility"

    def _try(
        self, kind: CandidateKind, images: Images, step: Step, threat: RouterState
    ) -> tuple[CandidateTrial, tuple[FloatArray, Verification, CandidatePolicy] | None]:
        fork = self.policy.fork()
        observation = observation_from_step(
            step, images, self.instruction, executed_rows=tuple(self._executed_scales)
        )
        try:
            chunk = np.asarray(fork.answer(kind, observation, step), dtype=np.float64)
        except Unanswerable as err:
            return CandidateTrial(kind=kind, answered=False, note=str(err)), None
        if chunk.ndim != 2 or chunk.shape[0] == 0 or not np.isfinite(chunk).all():
            note = f"unusable chunk of shape {chunk.shape}"
            return CandidateTrial(kind=kind, answered=False, note=note), None
        self._width = int(chunk.shape[1])
        verification = self._verify(kind, chunk, threat)
        trial = CandidateTrial(
            kind=kind,
            answered=True,
            score=verification.score,
            mode=verification.mode,
            terms=dict(verification.terms),
        )
        return trial, (chunk, verification, fork)

    def _rest_of_chunk(self) -> FloatArray | None:
        """The rows of the chosen chunk not executed yet (None: none left, or a hold since)."""
        if self._chunk is None or self._chosen is None:
            return None
        rest = self._chosen[len(self._executed_scales) :]
        return rest if len(rest) else None

    def _verify(self, kind: CandidateKind, chunk: FloatArray, threat: RouterState) -> Verification:
        if not self.ablation.action_verification:
            return Verification(
                candidate=kind,
                score=1.0,
                terms={},
                bonus=0.0,
                mode=VerifierMode.NORMAL,
                scale_cap=1.0,
                horizon_cap=None,
            )
        plan = self._rest_of_chunk()
        horizon = self.context.policy.chunk_horizon or chunk.shape[0]
        return verify(
            kind,
            chunk,
            plan_in_force=plan,
            last_action=self.executor.last_action,
            expected_horizon=int(horizon),
            threat=threat,
            config=self.config.verifier,
            geometry=self.config.chunk_geometry,
        )

    def _finish(
        self,
        *,
        step: Step,
        result: StepResult,
        mode: MonitorDecision,
        reason: str,
        trials: tuple[CandidateTrial, ...] = (),
        chunk: FloatArray | None = None,
        verification: Verification | None = None,
        admitted: bool | None = None,
        quality: float = 0.0,
        first_row: int = 0,
    ) -> tuple[ExecutionPlan, Decision]:
        width = self._width if chunk is None else int(chunk.shape[1])
        gripper = self.gripper_index % width
        failing = verification is not None and verification.mode is VerifierMode.SAFE_FAILURE
        if failing and not self.ablation.hold_safe_fail and verification is not None:
            verification = replace(
                verification, mode=VerifierMode.NORMAL, scale_cap=1.0, horizon_cap=None
            )
        verifier_horizon = None if verification is None else verification.horizon_cap
        floor = self._delay_horizon_floor(result)
        if floor is not None:
            # Re-querying sooner would show the policy an image from before its last plan began.
            if mode.horizon is not None:
                mode = replace(mode, horizon=max(mode.horizon, floor))
            if verifier_horizon is not None and verifier_horizon > 0:
                verifier_horizon = max(verifier_horizon, floor)
        plan = bounded_execution(
            chunk,
            monitor=mode,
            verifier_mode=None if verification is None else verification.mode,
            verifier_scale=1.0 if verification is None else verification.scale_cap,
            verifier_horizon=verifier_horizon,
            replan_steps=self.replan_steps,
            previous_action=self.executor.last_action,
            motion_dims=tuple(d for d in range(width) if d != gripper),
            gripper_dim=gripper,
            width=width,
            config=self.config.executor,
            first_row=first_row,
        )
        if plan.holding:
            self._chunk = None
            self._chosen = None
        decision = Decision(
            step=step.index,
            t_ns=step.t_ns,
            state=result.state,
            risk=result.risk,
            monitor_mode=mode.mode,
            queried=bool(trials),
            trials=trials,
            chosen=None if verification is None else verification.candidate,
            verifier_mode=None if verification is None else verification.mode,
            scale=plan.scale,
            horizon=plan.horizon,
            holding=plan.holding,
            reversed=plan.reversed,
            repair_admitted=admitted,
            repair_quality=quality,
            reason=reason,
        )
        return plan, decision

    def _delay_horizon_floor(self, result: StepResult) -> int | None:
        """Under a finite delay of L frames, the fewest actions a plan runs before the next
        query: L + 1, so the image the policy then sees shows the start of this plan
        (``executor.delay_horizon_covers_lag``). None: no floor."""
        if not self.config.executor.delay_horizon_covers_lag:
            return None
        if result.state is not RouterState.DELAY or not result.lag_frames:
            return None
        return int(result.lag_frames) + 1

    # -- the candidate bank ----------------------------------------------------------------

    def _candidate_images(
        self,
        kind: CandidateKind,
        result: StepResult,
        images: Images,
        repair: tuple[Images, bool, float] | None,
    ) -> Images | None:
        if not images:
            return None
        if kind is CandidateKind.RAW:
            return dict(images)
        if kind is CandidateKind.FOVEATED:
            out: Images = {}
            for view, image in images.items():
                level = self._background(view, image.shape[0], image.shape[1], result)
                out[view] = image if level is None else foveate(image, level, self.config.foveation)
            return out
        if kind is CandidateKind.STABILIZED:
            if result.lag_frames is None or result.lag_frames <= 0:
                return None
            out = {}
            for view, image in images.items():
                camera = result.cameras.get(view)
                freshness = math.nan if camera is None else camera.components.get("temporal", 0.0)
                out[view], _ = stabilize(
                    image,
                    predicted_px=None if camera is None else camera.contact_px,
                    observed_px=None if camera is None else camera.observed_px,
                    lag_frames=float(result.lag_frames),
                    freshness=freshness,
                    wrist=self.monitor.overlays[view].moving_camera,
                    config=self.config.recovery,
                )
            return out
        if kind is CandidateKind.DEBLENDED:
            if repair is None or not repair[1]:
                return None
            return repair[0]
        return None

    def _background(
        self, view: str, height: int, width: int, result: StepResult
    ) -> NDArray[np.float32] | None:
        """B-bar_t of the foveated candidate for the fovea variant (None: no fovea known)."""
        if self.fovea == "dynamic":
            ema = self._backgrounds[view].ema
            if ema is None or ema.shape != (height, width):
                return None
            return np.asarray(ema, dtype=np.float32)
        camera = result.cameras.get(view)
        centre = None if camera is None else camera.contact_px
        if self.fovea == "static":
            if centre is not None:
                self._static_centres.setdefault(view, centre)
            centre = self._static_centres.get(view)
        if centre is None:
            return None
        mask = preserve_mask(height, width, centre, None, self.config.foveation)
        return np.asarray(~mask, dtype=np.float32)

    def _overlay_repair(
        self, result: StepResult, images: Images
    ) -> tuple[Images, bool, float] | None:
        """The deblended images, whether the admission gate passed, and the weakest quality."""
        config = self.config.recovery
        boxes = {
            view: evidence.box
            for view in self.context.views
            if (evidence := self.monitor.overlay_state(view)).confirmed and evidence.box is not None
        }
        if not boxes:
            return None
        onset = min(
            s.onset_step
            for v in boxes
            if (s := self.monitor.overlay_state(v)).onset_step is not None
        )
        detected = dict(boxes)
        confidences = {view: self.monitor.overlay_state(view).confidence for view in detected}
        state = self._repair
        overlaid = min(
            config.pattern_frames,
            *(sum(index >= onset for index, _ in self._frames[view]) for view in detected),
        )
        if (
            state is None
            or state.onset != onset
            or set(state.boxes) != set(detected)
            or state.frames_used < overlaid
        ):
            state = _OverlayRepairState(
                onset=onset, boxes=detected, estimates={}, references={}, frames_used=overlaid
            )
            for view, box in detected.items():
                self._estimate_pattern(state, view, box, onset)
            if config.transfer_to_arm_views:
                self._transfer_to_arm_views(state, detected, onset)
            if config.repair_union_views and len(state.estimates) > 1:
                self._unite_boxes(state, onset)
            if config.alpha_shared_across_views and len(state.estimates) > 1:
                self._share_alpha(state, onset)
            self._repair = state
        for view in state.estimates:
            if view not in boxes:  # a transferred region: judged with the fixed camera's
                boxes[view] = state.estimates[view].box
                confidences[view] = min(confidences.values(), default=0.0)
        repairs: dict[str, Repair] = {}
        out = dict(images)
        for view, estimate in state.estimates.items():
            current = images.get(view)
            if current is None or current.shape != state.references[view].shape:
                continue
            aligned = align_reference(state.references[view], current, estimate.box, config)
            repairs[view] = deblend(current, estimate, config, aligned_reference=aligned)
            out[view] = repairs[view].image
        gate = admit_repair(tuple(sorted(boxes)), repairs, confidences, config)
        return out, gate.admitted, gate.quality

    def _estimate_pattern(
        self,
        state: _OverlayRepairState,
        view: str,
        box: tuple[int, int, int, int],
        onset: int,
        *,
        grow: bool = True,
        alpha: float | None = None,
    ) -> float:
        """Q-hat and alpha-hat of ``view`` into ``state`` (``alpha`` given: Q-hat under it);
        returns the onset frame's contrast (change inside the box over change outside; 0 when
        nothing could be estimated)."""
        config = self.config.recovery
        frames = self._frames[view]
        before = [image for index, image in frames if index < onset]
        after = [image for index, image in frames if index >= onset][: config.pattern_frames]
        if not before or not after or any(image.shape != before[-1].shape for image in after):
            return 0.0
        reference = before[-1]
        aligned = [align_reference(reference, image, box, config) for image in after]
        if grow:
            box = grow_repair_box(after[0], aligned[0], box, config)
        estimates = [
            found
            for image, reference_t in zip(after, aligned, strict=True)
            if (found := estimate_overlay(image, reference_t, box, config)) is not None
        ]
        if not estimates:
            return 0.0
        # Whatever else moved in the box only raises alpha's bounds: the frame least disturbed
        # gives the tightest one.
        estimate = min(estimates, key=lambda found: found.alpha)
        if alpha is not None:
            estimate = replace(estimate, alpha=alpha)
        state.estimates[view] = refine_pattern(estimate, after, aligned)
        state.references[view] = reference
        return onset_contrast(after[0], aligned[0], box, config)

    def _transfer_to_arm_views(
        self,
        state: _OverlayRepairState,
        detected: Mapping[str, tuple[int, int, int, int]],
        onset: int,
    ) -> None:
        """Test each arm camera without a region of its own for the fixed cameras' overlay at
        the same place in the image (``recovery.transfer_to_arm_views``)."""
        fixed = [v for v in sorted(detected) if not self.monitor.overlays[v].moving_camera]
        if not fixed:
            return
        source = fixed[0]
        for view in self.context.views:
            if view in detected or not self.monitor.overlays[view].moving_camera:
                continue
            box = self._map_box(detected[source], source, view)
            if box is None:
                continue
            contrast = self._estimate_pattern(state, view, box, onset)
            if contrast < self.config.recovery.transfer_min_contrast:
                state.estimates.pop(view, None)
                state.references.pop(view, None)

    def _size_of(self, view: str) -> tuple[int, int] | None:
        frames = self._frames[view]
        if not frames:
            return None
        height, width = frames[-1][1].shape[:2]
        return width, height

    def _map_box(
        self, box: tuple[int, int, int, int], source: str, target: str
    ) -> tuple[int, int, int, int] | None:
        """``box`` of ``source``'s image at the same place (fractions of the image) in
        ``target``'s."""
        source_size, target_size = self._size_of(source), self._size_of(target)
        if source_size is None or target_size is None:
            return None
        sx = target_size[0] / source_size[0]
        sy = target_size[1] / source_size[1]
        return (
            math.floor(box[0] * sx),
            math.floor(box[1] * sy),
            math.ceil(box[2] * sx),
            math.ceil(box[3] * sy),
        )

    def _share_alpha(self, state: _OverlayRepairState, onset: int) -> None:
        """Every view's alpha-hat becomes the least of them and Q-hat is estimated again under
        it (``recovery.alpha_shared_across_views``)."""
        alpha = min(estimate.alpha for estimate in state.estimates.values())
        for view, estimate in list(state.estimates.items()):
            if estimate.alpha != alpha:
                self._estimate_pattern(state, view, estimate.box, onset, grow=False, alpha=alpha)

    def _unite_boxes(self, state: _OverlayRepairState, onset: int) -> None:
        """Every estimated view's box becomes the union of all of them at the same place, and
        its pattern is estimated again over it (``recovery.repair_union_views``)."""
        views = sorted(state.estimates)
        anchor = views[0]
        mapped = [self._map_box(state.estimates[v].box, v, anchor) for v in views]
        boxes = [b for b in mapped if b is not None]
        union = (
            min(b[0] for b in boxes),
            min(b[1] for b in boxes),
            max(b[2] for b in boxes),
            max(b[3] for b in boxes),
        )
        for view in views:
            box = self._map_box(union, anchor, view)
            if box is not None and box != state.estimates[view].box:
                self._estimate_pattern(state, view, box, onset, grow=False)


def _row_scales(original: FloatArray, bounded: FloatArray, gripper_index: int) -> FloatArray:
    """Per row, the factor the bounding scaled the motion dims by (1 where it left a row be)."""
    width = original.shape[1]
    motion = [d for d in range(width) if d != gripper_index % width]
    before = np.linalg.norm(original[:, motion], axis=1)
    after = np.linalg.norm(bounded[:, motion], axis=1)
    out: FloatArray = np.where(before > 1e-12, after / np.maximum(before, 1e-12), 1.0)
    return out
