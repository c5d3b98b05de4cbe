"""The monitor object: one step in, one :class:`StepResult` out (online == offline).

Per step (paper, "Action-Conditioned Foveation and Consistency Monitoring"):

1. the kinematic reference gives c_t and Gamma_t per camera (:mod:`.reference`);
2. the preserve mask M_t (Eq. 2) and background B-bar_t feed the foveation (Eq. 3);
3. each camera's evidence is measured (:mod:`.evidence`, :mod:`.overlay`), the lag is searched
   (:class:`~.evidence.LagEstimator`) and the chunks are checked for drift (:mod:`.drift`);
4. the components are averaged, contracted by confidence, aggregated over cameras with health
   weights, and turned into the risk R_t of Eq. 4 (:func:`risk_from_cameras`);
5. the deterministic router (:class:`Router`) types the evidence with temporal persistence.

Findings are extracted from the per-step results (:mod:`.findings`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field, replace
from enum import Enum

import numpy as np

from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.model.episode import Step
from actfovea_replay.model.messages import ImageDecodeError
from actfovea_replay.model.policy import LIBERO_GRIPPER_INDEX
from actfovea_replay.monitor.context import MonitorContext
from actfovea_replay.monitor.drift import DriftState, DriftTracker
from actfovea_replay.monitor.evidence import (
    LagEstimate,
    LagEstimator,
    ViewObservation,
    ViewTracker,
    full_gray,
)
from actfovea_replay.monitor.findings import StepRecord, extract_findings
from actfovea_replay.monitor.foveation import BoolArray, mask_fraction, preserve_mask
from actfovea_replay.monitor.overlay import OverlayState, OverlayTracker, box_iou
from actfovea_replay.monitor.reference import KinematicReference, ReferenceState
from actfovea_replay.monitor.results import (
    COMPONENTS,
    CameraEvidence,
    Finding,
    MonitorNote,
    RouterState,
    StepResult,
)
from actfovea_replay.settings.monitor import RiskConfig, RouterConfig, TemporalConfig

NAN = float("nan")
#: The router's stamp and lag settings when it is built without them (tests, tools).
_TEMPORAL_DEFAULTS = TemporalConfig()


def proprio_agreement(measured_m: np.ndarray | None, commanded_m: np.ndarray | None) -> float:
    """Action-proprioception agreement in [0, 1]: executed action vs measured tcp motion."""
    if measured_m is None or commanded_m is None:
        return NAN
    commanded = float(np.linalg.norm(commanded_m))
    measured = float(np.linalg.norm(measured_m))
    scale = max(commanded, measured)
    if scale < 1e-3:  # both at rest: agreement, but uninformative
        return NAN
    return float(max(0.0, 1.0 - float(np.linalg.norm(measured_m - commanded_m)) / (2 * scale)))


@dataclass(frozen=True, slots=True, kw_only=True)
class RiskParts:
    """Eq. 4's terms at one step."""

    risk: float
    raw: float
    ema: float
    p_cam: float
    p_lag: float
    p_cal: float


def camera_consistency(components: Mapping[str, float], config: RiskConfig) -> tuple[float, float]:
    """(weighted mean of the available components, confidence = available weight fraction)."""
    weights = {
        "geometric": config.weight_geometric,
        "corridor": config.weight_corridor,
        "dynamic": config.weight_dynamic,
        "temporal": config.weight_temporal,
        "relevance": config.weight_relevance,
        "proprio": config.weight_proprio,
    }
    total = sum(weights.values())
    used = [(weights[name], value) for name, value in components.items() if math.isfinite(value)]
    if not used or total <= 0:
        return 0.5, 0.0
    weight = sum(w for w, _ in used)
    if weight <= 0:
        return 0.5, 0.0
    mean = sum(w * v for w, v in used) / weight
    return float(mean), float(weight / total)


def risk_from_cameras(
    cameras: Mapping[str, CameraEvidence],
    previous_ema: float | None,
    *,
    lag_frames: float | None,
    calibration_bad: bool,
    config: RiskConfig,
) -> RiskParts:
    """R_t = clip(beta r-bar_t + (1 - beta) r_t + p_cam + p_lag + p_cal, 0, 1) (Eq. 4).

    Each camera's consistency is contracted toward 0.5 by its confidence, then cameras are
    averaged with their health weights; r_t is one minus that average.
    """
    weighted = 0.0
    weights = 0.0
    missing = 0
    for evidence in cameras.values():
        if not evidence.available:
            missing += 1
            continue
        contracted = 0.5 + evidence.confidence * (evidence.consistency - 0.5)
        weighted += evidence.health_weight * contracted
        weights += evidence.health_weight
    consistency = weighted / weights if weights > 0 else 0.5
    raw = float(np.clip(1.0 - consistency, 0.0, 1.0))
    ema = raw if previous_ema is None else previous_ema + config.ema_rate * (raw - previous_ema)
    p_cam = config.camera_penalty * (missing / len(cameras)) if cameras else config.camera_penalty
    p_lag = 0.0
    if lag_frames is not None and lag_frames > 0:
        p_lag = config.lag_penalty * min(lag_frames / config.lag_penalty_frames, 1.0)
    p_cal = config.calibration_penalty if calibration_bad else 0.0
    risk = float(np.clip(config.beta * ema + (1 - config.beta) * raw + p_cam + p_lag + p_cal, 0, 1))
    return RiskParts(risk=risk, raw=raw, ema=ema, p_cam=p_cam, p_lag=p_lag, p_cal=p_cal)


@dataclass(slots=True)
class _ViewStreak:
    """Stale/fresh bookkeeping of one camera for the router."""

    stale: int = 0
    # Uninformative frames (robot at rest) inside the current stale run: a run with gaps is
    # not the contiguous catch-up of a finite delay.
    gaps: int = 0
    # Live frames of a still scene inside the current stale run (they end it).
    live_at_rest: int = 0
    stamp_stale: int = 0
    onset: int | None = None
    # First repeat since the image last changed (before `onset` when the robot was at rest).
    run_start: int | None = None
    fresh: int = 0
    # Last step of the camera's last stale run (to corroborate another camera's run).
    last_stale_step: int | None = None
    stamp_lag_run: int = 0
    stamp_lag_onset: int | None = None
    # The run's last new frame was uninformative (the robot rests): it waits for motion.
    dormant: bool = False


@dataclass(frozen=True, slots=True, kw_only=True)
class RouterDecision:
    """The router's output at one step."""

    state: RouterState
    onset_step: int
    recoverable: bool
    hold: bool
    lag_frames: int | None
    signals: Mapping[str, float] = field(default_factory=dict)


class LagSource(Enum):
    """Where a delay's lag estimate came from."""

    EXACT = "exact"  # header stamps or an exact copy of a frame in the history
    RUN = "run"  # a run of repeats that fresh frames ended
    HISTORY = "history"  # the closest (not identical) frame in the history
    SEARCH = "search"  # the kinematic lag search


def live_views(observations: Mapping[str, ViewObservation]) -> frozenset[str]:
    """The cameras whose new frame is fresh (it changed beyond the repeat threshold): a live
    stream at this step."""
    return frozenset(
        view
        for view, observation in observations.items()
        if observation.available and observation.new_frame and observation.fresh
    )


def contradicted(view: str, observation: ViewObservation, live: frozenset[str]) -> bool:
    """Whether another camera's live frame contradicts this camera's stale repeat.

    A repeat that still changed a little (not an exact copy, no repeated header stamp) while
    another camera's stream is live is a live view that the motion barely changes: an
    arm camera looking at its own gripper and the object it holds, a far, low-texture view. A
    replayed or frozen stream repeats exactly or re-sends a stamp; those stay stale.
    """
    return (
        not observation.identical
        and not observation.stamp_repeat
        and any(other != view for other in live)
    )


class Router:
    """Deterministic state machine over the evidence, with persistence and the hold latch."""

    def __init__(
        self,
        views: tuple[str, ...],
        config: RouterConfig,
        min_delay_frames: int,
        *,
        arm_views: frozenset[str] = frozenset(),
        stamp_lag_frames: float = _TEMPORAL_DEFAULTS.stamp_lag_frames,
        lag_min_correlation: float = _TEMPORAL_DEFAULTS.lag_min_correlation,
    ) -> None:
        self.config = config
        self.min_delay = min_delay_frames
        # Header-stamp lag that counts as delay, and the correlation lag evidence needs
        # (temporal.stamp_lag_frames, temporal.lag_min_correlation).
        self._stamp_tau = stamp_lag_frames
        self.lag_min_correlation = lag_min_correlation
        # Cameras on a robot link (their proposals alone do not route to unknown, see
        # router.arm_proposal_holds).
        self.arm_views = arm_views
        self._views = {view: _ViewStreak() for view in views}
        self._freeze = False
        self._freeze_onset = 0
        self._delay = False
        self._delay_onset = 0
        # The step the delay was recognised at (its onset is back-dated to the evidence).
        self._delay_seen = 0
        self._step = 0
        self._delay_lag: int | None = None
        self._lag_run = 0
        self._lag_run_onset = 0
        # Whether a reliable lag estimate below the minimum delay was seen: the images kept up
        # with the joints at some time, so a lag found later has an onset after it.
        self._lag_kept_up = False
        self._zero_run = 0
        self._last_state = RouterState.CONSISTENT

    def _start_delay(self, onset: int, lag: int, source: LagSource) -> None:
        """Enter (or sustain) the delay state with a lag from ``source``: the lag is replaced
        only by one from an equally or more precise source (:meth:`_precision`)."""
        if not self._delay:
            self._delay = True
            self._delay_onset = onset
            self._delay_seen = self._step
            self._lag_source = None
        if self._lag_source is None or self._precision(source) >= self._precision(self._lag_source):
            self._delay_lag = lag
            self._lag_source = source
        self._zero_run = 0

    _lag_source: LagSource | None = None

    def _precision(self, source: LagSource) -> int:
        """Rank of a lag source. Stamps and exact copies count frames exactly. A resolved
        repeat run counts the frames the image stood still while the robot moved, which the
        motion floor of the stale test shortens, and the closest older frame may be one the
        robot passed again after turning back; the kinematic lag search matches the whole
        motion history, so it refines both (``router.lag_search_refines_runs``)."""
        if source is LagSource.EXACT:
            return 3
        refines = self.config.lag_search_refines_runs
        if source is LagSource.SEARCH:
            return 2 if refines else 1
        return 1 if refines else 2

    def _corroborated(
        self, view: str, onset: int, observations: Mapping[str, ViewObservation]
    ) -> bool:
        """Whether every other camera with a frame repeated too since ``onset`` (a visual
        feedback delay holds all views behind; one camera repeating alone is that camera)."""
        if not self.config.delay_repeat_all_views:
            return True
        for other, streak in self._views.items():
            if other == view or not observations[other].available:
                continue
            if streak.last_stale_step is None or streak.last_stale_step < onset:
                return False
        return True

    def open_freeze(self, last_step: int) -> int | None:
        """Onset of a stale run still open when the stream ends, if it reads as a freeze.

        A run of repeated frames lasting ``freeze_open_streak`` steps, with at least
        ``freeze_min_stale`` stale steps among them, that no fresh frame ended: the stream closed
        before the latch could confirm it. ``None`` when there is no such run (or the latch is
        already set).
        """
        if self._freeze:
            return None
        config = self.config

        def needed(onset: int) -> int:
            # Inside a delay established before the run, repeats up to the lag (give or take the
            # one frame its estimate may be off) are the delay's own catch-up; a "delay" first
            # seen during the run is the run itself.
            if self._delay and self._delay_lag is not None and self._delay_seen < onset:
                return max(config.freeze_min_stale, self._delay_lag + 2)
            return config.freeze_min_stale

        onsets = []
        for streak in self._views.values():
            if streak.onset is None or streak.stale < needed(streak.onset):
                continue
            # Mostly repeats that are not stale (the image changing a little less than the
            # threshold while the robot moves a little): a far, slow view, not a frozen one.
            if streak.gaps > config.freeze_open_gap_ratio * streak.stale:
                continue
            # The stream ended before the robot moved long enough to date the run by motion:
            # the image has been unchanged since its run started, robot at rest or not.
            start = streak.onset if streak.run_start is None else streak.run_start
            if last_step - start + 1 >= config.freeze_open_streak:
                onsets.append(start)
        return min(onsets) if onsets else None

    @property
    def current_lag(self) -> int | None:
        """The lag (frames) of an active delay, else None."""
        return self._delay_lag if self._delay else None

    def update(
        self,
        *,
        step: int,
        observations: Mapping[str, ViewObservation],
        lag: LagEstimate | None,
        lag_reliable: bool,
        overlays: Mapping[str, OverlayState],
        drift: DriftState,
    ) -> RouterDecision:
        """Route this step's evidence (docs/method.md, "Router: states, latches, persistence").

        The steps, in order: each camera's new frame (:meth:`_track_view`: its stale run, a
        history match, its header-stamp lag, the freeze latch), the release of the freeze latch
        (:meth:`_release_freeze`), the kinematic lag search (:meth:`_track_lag_search`), the
        release of the delay (:meth:`_release_delay`), the overlay regions that count
        (:meth:`_overlay_views`), and the state, the first that applies in the router's
        priority order (:meth:`_decide`). Their order matters: each reads the latches the
        previous ones left.
        """
        self._step = step
        live = live_views(observations)
        pending = False
        for view, observation in observations.items():
            if observation.available and observation.new_frame:
                tracked = self._track_view(view, observation, step, live=live, views=observations)
                pending = tracked or pending
        self._release_freeze(observations)
        self._track_lag_search(step, lag, lag_reliable)
        if self._delay:
            self._release_delay(lag, lag_reliable)
        confirmed, proposed = self._overlay_views(overlays)
        return self._decide(
            step,
            pending=pending,
            overlays=overlays,
            confirmed=confirmed,
            proposed=proposed,
            drift=drift,
            signals=self._signals(lag, drift),
        )

    def _track_view(
        self,
        view: str,
        observation: ViewObservation,
        step: int,
        *,
        live: frozenset[str],
        views: Mapping[str, ViewObservation],
    ) -> bool:
        """One camera's new frame: its stale run (:meth:`_track_repeats`), a delay from a
        history match (:meth:`_note_history_lag`) or from its header-stamp lag
        (:meth:`_track_stamp_lag`), and the freeze latch (:meth:`_latch_freeze`). Whether the
        camera's stale run holds the robot (state unknown, unless a higher state applies): it
        does while the run is open, and with ``router.dormant_stale_run_holds`` off only while
        its last new frame could test it (the robot moved)."""
        streak = self._views[view]
        self._track_repeats(view, observation, step, live=live, views=views)
        self._note_history_lag(observation, step)
        self._track_stamp_lag(streak, observation, step)
        self._latch_freeze(streak, step)
        return streak.stale > 0 and (self.config.dormant_stale_run_holds or not streak.dormant)

    def _track_repeats(
        self,
        view: str,
        observation: ViewObservation,
        step: int,
        *,
        live: frozenset[str],
        views: Mapping[str, ViewObservation],
    ) -> None:
        """The camera's stale run (docs/method.md, "Router"): a stale frame opens or extends it
        (dated by the frame's ``repeat_since``), unless another camera's live frame contradicts
        it (``router.live_view_contradicts_repeat``); a fresh frame ends it, and a short run it
        ends without gaps is a finite delay catching up (``temporal.min_delay_frames`` up to
        ``router.freeze_streak``, corroborated by the other cameras); inside a run, a repeat that
        is neither stale nor fresh is a gap, and ``router.stale_run_live_release`` live frames
        of a still scene end the run. ``live``: the cameras whose new frame is fresh
        (:func:`live_views`); ``views``: every camera's observation at this step."""
        config = self.config
        streak = self._views[view]
        if observation.stale and not (
            config.live_view_contradicts_repeat and contradicted(view, observation, live)
        ):
            if streak.stale == 0:
                since = observation.repeat_since
                streak.onset = since if since is not None else step
                start = observation.repeat_start
                streak.run_start = min(start, streak.onset) if start is not None else None
                streak.gaps = 0
                streak.live_at_rest = 0
            streak.stale += 1
            streak.dormant = False
            streak.last_stale_step = step
            streak.stamp_stale = streak.stamp_stale + 1 if observation.stamp_repeat else 0
            streak.fresh = 0
        elif observation.fresh:
            # A short run of repeats that fresh frames end: the stream was behind and caught
            # up with its own order preserved (a finite delay starting).
            if (
                self.min_delay <= streak.stale < config.freeze_streak
                and streak.gaps == 0
                and not self._freeze
                and streak.onset is not None
                and self._corroborated(view, streak.onset, views)
            ):
                self._start_delay(streak.onset, streak.stale, LagSource.RUN)
            streak.stale = 0
            streak.stamp_stale = 0
            streak.fresh += 1
        elif streak.stale > 0:
            streak.gaps += 1
            streak.dormant = True
            if observation.changed_at_rest:
                streak.live_at_rest += 1
            release = config.stale_run_live_release
            if release and streak.live_at_rest >= release and not self._freeze:
                # The stream is live: the run's stale frames were motion it only
                # mispredicted (fingers close to a wrist camera), not a frozen stream.
                streak.stale = 0
                streak.stamp_stale = 0

    def _note_history_lag(self, observation: ViewObservation, step: int) -> None:
        """A history match at least ``temporal.min_delay_frames`` old starts (or sustains) a
        delay with its age as the lag (docs/method.md, "Router", delay), an exact source when
        the match was an exact copy."""
        if observation.history_lag is not None and observation.history_lag >= self.min_delay:
            source = LagSource.EXACT if observation.history_exact else LagSource.HISTORY
            self._start_delay(step, observation.history_lag, source)

    def _track_stamp_lag(
        self, streak: _ViewStreak, observation: ViewObservation, step: int
    ) -> None:
        """A header-stamp lag of at least ``temporal.stamp_lag_frames`` on
        ``router.stamp_confirm_frames`` non-stale new frames in a row starts a delay dated from
        the run's first frame (docs/method.md, "Router", delay); a measured lag below it ends
        the run."""
        stamp_lag = observation.stamp_lag_frames
        if math.isfinite(stamp_lag) and stamp_lag >= self._stamp_tau and not observation.stale:
            if streak.stamp_lag_run == 0:
                streak.stamp_lag_onset = step
            streak.stamp_lag_run += 1
            if streak.stamp_lag_run >= self.config.stamp_confirm_frames:
                assert streak.stamp_lag_onset is not None
                self._start_delay(streak.stamp_lag_onset, round(stamp_lag), LagSource.EXACT)
        elif math.isfinite(stamp_lag):
            streak.stamp_lag_run = 0

    def _latch_freeze(self, streak: _ViewStreak, step: int) -> None:
        """Set the hold latch when the camera's stale run reaches ``router.freeze_streak``, or
        its stale frames that repeat the header stamp ``router.freeze_stamp_streak`` in a row
        (docs/method.md, "Router", freeze); the freeze is dated from the run's onset."""
        config = self.config
        if (
            streak.stale >= config.freeze_streak or streak.stamp_stale >= config.freeze_stamp_streak
        ) and not self._freeze:
            self._freeze = True
            self._freeze_onset = streak.onset if streak.onset is not None else step

    def _release_freeze(self, observations: Mapping[str, ViewObservation]) -> None:
        """Release the hold latch once every camera with an image has
        ``router.freeze_release_fresh`` fresh frames since its last stale frame (docs/method.md,
        "Router", freeze); cameras without an image neither release nor keep it."""
        available = [v for v in self._views if observations[v].available]
        if (
            self._freeze
            and available
            and all(self._views[v].fresh >= self.config.freeze_release_fresh for v in available)
        ):
            self._freeze = False

    def _track_lag_search(self, step: int, lag: LagEstimate | None, lag_reliable: bool) -> None:
        """Kinematic lag search (docs/method.md, "Router", delay): a reliable lag of at least
        ``temporal.min_delay_frames`` on ``router.lag_confirm_steps`` steps in a row starts a
        delay (with ``router.lag_search_starts_delay``) or refines the lag of one, dated from
        the run's first step minus the lag; a lag shown from the search's first reliable
        estimate on starts a delay dated from step 0
        (``router.lag_search_from_start_starts_delay``)."""
        config = self.config
        if lag is not None and lag_reliable and lag.lag >= self.min_delay:
            # A lag the search shows from its very first reliable estimates is one the log had
            # from its start: no onset to see (no repeat run, no history jump; rewritten stamps
            # say nothing), and the search is the only evidence there is.
            from_start = config.lag_search_from_start_starts_delay and not self._lag_kept_up
            if self._lag_run == 0:
                self._lag_run_onset = 0 if from_start else max(step - lag.lag, 0)
            self._lag_run += 1
            may_start = config.lag_search_starts_delay or self._delay or from_start
            if may_start and self._lag_run >= config.lag_confirm_steps:
                self._start_delay(self._lag_run_onset, lag.lag, LagSource.SEARCH)
        else:
            if lag is not None and lag_reliable:
                self._lag_kept_up = True
            self._lag_run = 0

    def _release_delay(self, lag: LagEstimate | None, lag_reliable: bool) -> None:
        """End an active delay after ``router.delay_release_steps`` steps in a row whose lag
        estimate is below ``temporal.min_delay_frames`` (with a correlation of at least
        ``temporal.lag_min_correlation``, or not reliable) while no camera is in a stamp-lag
        run (docs/method.md, "Router", delay)."""
        zero = lag is not None and lag_reliable is False and lag.lag < self.min_delay
        confident_zero = (
            lag is not None
            and lag.lag < self.min_delay
            and lag.correlation >= self.lag_min_correlation
        )
        stamp_active = any(s.stamp_lag_run > 0 for s in self._views.values())
        if (confident_zero or zero) and not stamp_active:
            self._zero_run += 1
        else:
            self._zero_run = 0
        if self._zero_run >= self.config.delay_release_steps:
            self._delay = False
            self._delay_lag = None

    def _overlay_views(self, overlays: Mapping[str, OverlayState]) -> tuple[list[str], list[str]]:
        """The cameras with a confirmed overlay region, and those with a proposal still waiting
        for confirmation that holds the robot (docs/method.md, "Router", overlay and unknown):
        a proposal on the robot only with ``router.robot_proposal_holds``, and proposals of arm
        cameras alone only with ``router.arm_proposal_holds``."""
        config = self.config
        confirmed = [v for v, o in overlays.items() if o.confirmed]
        proposed = [
            v
            for v, o in overlays.items()
            if o.proposed and not o.confirmed and (config.robot_proposal_holds or not o.on_robot)
        ]
        if not config.arm_proposal_holds and all(v in self.arm_views for v in proposed):
            proposed = []
        return confirmed, proposed

    def _signals(self, lag: LagEstimate | None, drift: DriftState) -> dict[str, float]:
        """The router's inputs and latches at this step, for the per-step results."""
        return {
            "stale_streak": float(max((s.stale for s in self._views.values()), default=0)),
            "lag_search": float(lag.lag) if lag is not None else NAN,
            "lag_correlation": lag.correlation if lag is not None else NAN,
            "lag_margin": lag.margin if lag is not None else NAN,
            "drift_score": drift.score,
            "freeze_latch": float(self._freeze),
            "delay_latch": float(self._delay),
        }

    def _decide(
        self,
        step: int,
        *,
        pending: bool,
        overlays: Mapping[str, OverlayState],
        confirmed: list[str],
        proposed: list[str],
        drift: DriftState,
        signals: Mapping[str, float],
    ) -> RouterDecision:
        """The state, the first that applies in the router's priority order (docs/method.md,
        "Router"): freeze, overlay, unknown, delay, drift, consistent, with its onset.

        ``pending``: some camera's stale run holds the robot; ``confirmed`` and ``proposed``:
        the cameras of :meth:`_overlay_views`.
        """

        def decide(
            state: RouterState,
            onset: int,
            *,
            recoverable: bool = True,
            hold: bool = False,
            lag_frames: int | None = None,
        ) -> RouterDecision:
            return RouterDecision(
                state=state,
                onset_step=onset,
                recoverable=recoverable,
                hold=hold,
                lag_frames=lag_frames,
                signals=signals,
            )

        if self._freeze:
            return decide(RouterState.FREEZE, self._freeze_onset, recoverable=False, hold=True)
        if confirmed:
            onset = min(
                o.onset_step for o in overlays.values() if o.confirmed and o.onset_step is not None
            )
            return decide(RouterState.OVERLAY, onset)
        # An established delay outranks an overlay proposal still waiting for confirmation
        # (the delayed images themselves can look like a sudden change), not a stale run that
        # may be escalating to a freeze.
        if pending or (proposed and not self._delay):
            onset = min(
                [s.onset for s in self._views.values() if s.stale > 0 and s.onset is not None]
                + [
                    o.onset_step
                    for v, o in overlays.items()
                    if v in proposed and o.onset_step is not None
                ]
                + [step]
            )
            return decide(RouterState.UNKNOWN, onset, hold=True, lag_frames=self._delay_lag)
        if self._delay:
            return decide(RouterState.DELAY, self._delay_onset, lag_frames=self._delay_lag)
        if drift.active:
            onset = drift.onset_step if drift.onset_step is not None else step
            return decide(RouterState.DRIFT, onset)
        return decide(RouterState.CONSISTENT, step)


class Monitor:
    """Runs foveation, the consistency monitor and the router, one control step at a time."""

    def __init__(self, context: MonitorContext, config: ActFoveaConfig | None = None) -> None:
        self.context = context
        self.config = config or ActFoveaConfig()
        cfg = self.config
        self.reference = KinematicReference(context, cfg.reference)
        period = context.control_period_ns
        self.views = context.views
        self.trackers = {
            view: ViewTracker(view, cfg.temporal, cfg.foveation, period) for view in self.views
        }
        self.overlays = {
            view: OverlayTracker(
                view,
                cfg.overlay,
                moving_camera=bool(
                    (camera := context.cameras.get(view)) is not None and camera.on_robot_link
                ),
            )
            for view in self.views
        }
        #: The preserve mask M_t (Eq. 2) of each camera at the last step, full resolution (None:
        #: no image, or the contact centre outside the view). What a consumer that edits the
        #: background (the safeguard's foveated candidate, Eq. 3) feeds its own B-bar with.
        self.masks: dict[str, BoolArray | None] = {}
        #: The decoded RGB image of each camera at the last step (None: missing or unreadable).
        self.images: dict[str, np.ndarray | None] = {}
        self.lag = LagEstimator(self.views, cfg.temporal)
        gripper = context.policy.gripper_index
        self.drift = DriftTracker(
            cfg.drift, cfg.chunk_geometry, LIBERO_GRIPPER_INDEX if gripper is None else gripper
        )
        self.router = Router(
            self.views,
            cfg.router,
            cfg.temporal.min_delay_frames,
            arm_views=frozenset(v for v, t in self.overlays.items() if t.moving_camera),
            stamp_lag_frames=cfg.temporal.stamp_lag_frames,
            lag_min_correlation=cfg.temporal.lag_min_correlation,
        )
        self._ema: float | None = None
        self._calibration_run = 0
        self._records: list[StepRecord] = []
        self._notes: list[MonitorNote] = [
            MonitorNote(code="context", message=note) for note in context.notes
        ]
        self._gain_noted = False

    def _decode(self, step: Step) -> dict[str, np.ndarray | None]:
        images: dict[str, np.ndarray | None] = {}
        for view in self.views:
            image = step.images.get(view)
            try:
                images[view] = None if image is None or not image.data else image.rgb()
            except ImageDecodeError:
                images[view] = None
        return images

    def step(self, step: Step) -> StepResult:
        """Consume step t (its images are decoded here, once) and return the monitor's output."""
        cfg = self.config
        reference = self.reference.update(step)
        images = self._decode(step)
        self.images = images
        self.masks = {}
        proprio_stamp = None
        if step.joint_state is not None:
            proprio_stamp = step.joint_state.stamps.header_ns
        observations: dict[str, ViewObservation] = {}
        overlay_states: dict[str, OverlayState] = {}
        lag_now = self.router.current_lag
        for tracker in self.overlays.values():
            tracker.robot_history_steps = 1 + (lag_now or 0)
        for view in self.views:
            view_reference = reference.views[view]
            rgb = images[view]
            # The frame's grey image, converted once for the temporal and the overlay evidence.
            gray = full_gray(rgb) if rgb is not None else None
            observation = self.trackers[view].observe(
                step.images.get(view),
                rgb,
                view_reference,
                proprio_stamp,
                step.index,
                lag_frames=lag_now,
                gray_full=gray,
            )
            observations[view] = observation
            if rgb is not None and observation.new_frame:
                overlay_states[view] = self.overlays[view].observe(
                    step.index,
                    rgb,
                    robot_points_px=view_reference.robot_px,
                    camera_moved=observation.informative,
                    expected_motion_px=observation.expected_motion_px,
                    silhouette_px=view_reference.silhouette_px,
                    replayed=observation.history_lag is not None,
                    gray_full=gray,
                )
            else:
                overlay_states[view] = self.overlays[view].current_state()
        self._cross_view_overlay(overlay_states, step.index)
        lag = self.lag.push(observations)
        temporal = cfg.temporal
        lag_reliable = bool(
            lag is not None
            and lag.correlation >= temporal.lag_min_correlation
            and (lag.lag == 0 or lag.margin >= temporal.lag_min_margin)
            and lag.views_agree
            and not lag.at_boundary
        )
        drift_state = self.drift.observe(step.chunk)
        decision = self.router.update(
            step=step.index,
            observations=observations,
            lag=lag,
            lag_reliable=lag_reliable,
            overlays=overlay_states,
            drift=drift_state,
        )
        proprio = proprio_agreement(reference.tcp_motion_m, reference.executed_motion_m)
        cameras = {
            view: self._camera_evidence(
                view=view,
                observation=observations[view],
                overlay=overlay_states[view],
                reference=reference,
                proprio=proprio,
                rgb=images[view],
            )
            for view in self.views
        }
        calibration_bad = self._calibration_check(cameras)
        lag_frames = decision.lag_frames
        parts = risk_from_cameras(
            cameras,
            self._ema,
            lag_frames=None if lag_frames is None else float(lag_frames),
            calibration_bad=calibration_bad,
            config=cfg.risk,
        )
        self._ema = parts.ema
        self._note_gain(reference)
        signals = dict(decision.signals)
        signals["proprio"] = proprio
        signals["robot_moving"] = float(reference.robot_moving)
        result = StepResult(
            step=step.index,
            t_ns=step.t_ns,
            risk=parts.risk,
            raw_risk=parts.raw,
            risk_ema=parts.ema,
            penalties={"cam": parts.p_cam, "lag": parts.p_lag, "cal": parts.p_cal},
            state=decision.state,
            state_onset_step=decision.onset_step,
            recoverable=decision.recoverable,
            hold=decision.hold,
            lag_frames=decision.lag_frames,
            cameras=cameras,
            signals=signals,
        )
        self._records.append(StepRecord.from_result(result))
        return result

    def _cross_view_overlay(self, states: dict[str, OverlayState], step: int) -> None:
        """Accept a camera's region only when the other cameras corroborate its onset.

        Fixed cameras must agree with each other (``require_all_views``). An arm camera's image
        moves as a whole, so its own regions are accepted only alongside a fixed camera's region
        with the same onset and, by ``arm_view_min_iou``, the same place in the image (or when the
        log has no fixed camera); one elsewhere is dropped. A proposal pending in another camera
        at an accepted onset is confirmed along; an uncorroborated region is dropped once its
        confirmation time has passed.
        """
        config = self.config.overlay
        window = config.cross_view_steps
        with_frames = [v for v in self.views if self.trackers[v].has_frames]
        fixed = [v for v in with_frames if not self.overlays[v].moving_camera]
        onsets = {
            view: state.onset_step
            for view, state in states.items()
            if (state.proposed or state.confirmed) and state.onset_step is not None
        }

        def synchronous(view: str, onset: int) -> bool:
            return view in onsets and abs(onsets[view] - onset) <= window

        accepted: list[tuple[int, str]] = []
        for view in fixed:
            state = states[view]
            if not state.confirmed or state.onset_step is None:
                continue
            others = [v for v in fixed if v != view]
            if config.require_all_views and not all(
                synchronous(v, state.onset_step) for v in others
            ):
                if step > state.onset_step + window + config.confirm_frames + 1:
                    self.overlays[view].drop()
                states[view] = replace(state, confirmed=False)
                continue
            accepted.append((state.onset_step, view))
        for view in with_frames:
            state = states[view]
            if view in fixed or state.onset_step is None:
                continue
            if not (state.proposed or state.confirmed):
                continue
            if not fixed:
                continue  # only arm cameras: their own confirmation stands
            along = [other for onset, other in accepted if abs(state.onset_step - onset) <= window]
            if along and not any(self._same_place(view, other, states) for other in along):
                self.overlays[view].drop()
                states[view] = self.overlays[view].current_state()
                continue
            if along:
                if not state.confirmed:
                    self.overlays[view].confirm_from_other_view()
                    states[view] = self.overlays[view].current_state()
                continue
            if state.confirmed:
                if step > state.onset_step + window + config.confirm_frames + 1:
                    self.overlays[view].drop()
                states[view] = replace(state, confirmed=False)
        for view in fixed:
            state = states[view]
            if (
                state.proposed
                and not state.confirmed
                and state.onset_step is not None
                and any(abs(state.onset_step - onset) <= window for onset, _ in accepted)
            ):
                self.overlays[view].confirm_from_other_view()
                states[view] = self.overlays[view].current_state()

    def _same_place(self, view: str, other: str, states: dict[str, OverlayState]) -> bool:
        """Whether two views' regions cover the same part of their images: IoU of the boxes in
        fractions of each image's width and height at least ``overlay.arm_view_min_iou``."""
        threshold = self.config.overlay.arm_view_min_iou
        if threshold <= 0.0:
            return True
        boxes = []
        for name in (view, other):
            box = states[name].box
            width, height = self.overlays[name].full_size
            if box is None or width <= 0 or height <= 0:
                return False
            boxes.append((box[0] / width, box[1] / height, box[2] / width, box[3] / height))
        return box_iou(boxes[0], boxes[1]) >= threshold

    def record_executed(self, action: np.ndarray) -> None:
        """Online use: the action executed at the last step, once it is decided (a log's steps
        carry it already). The next step's action-proprioception agreement compares the tcp
        motion with this action."""
        self.reference.record_executed(action)

    def overlay_state(self, view: str) -> OverlayState:
        """The overlay evidence of ``view`` as of the last step (box in camera pixels)."""
        return self.overlays[view].current_state()

    def _camera_evidence(
        self,
        *,
        view: str,
        observation: ViewObservation,
        overlay: OverlayState,
        reference: ReferenceState,
        proprio: float,
        rgb: np.ndarray | None,
    ) -> CameraEvidence:
        cfg = self.config
        view_reference = reference.views[view]
        temporal = NAN
        if observation.available and observation.new_frame:
            stale = 1.0 if observation.stale else 0.0
            history = 1.0 if observation.history_lag is not None else 0.0
            stamp = observation.stamp_lag_frames
            stamp_bad = (
                min(max(stamp, 0.0) / max(cfg.risk.lag_penalty_frames, 1e-6), 1.0)
                if math.isfinite(stamp) and stamp >= cfg.temporal.stamp_lag_frames
                else 0.0
            )
            temporal = 1.0 - max(stale, history, stamp_bad)
        components = {
            "geometric": observation.geometric,
            "corridor": observation.corridor,
            "dynamic": observation.dynamic,
            "temporal": temporal,
            "relevance": observation.relevance,
            "proprio": proprio,
        }
        if overlay.confirmed:
            components["geometric"] = min(
                components["geometric"] if math.isfinite(components["geometric"]) else 1.0,
                1.0 - overlay.confidence,
            )
        consistency, confidence = camera_consistency(components, cfg.risk)
        health = 0.0
        if observation.available:
            health = 1.0 if observation.new_frame else cfg.risk.stale_message_weight
        mask_share = NAN
        mask: BoolArray | None = None
        if rgb is not None and view_reference.in_view:
            height, width = rgb.shape[:2]
            mask = preserve_mask(
                height,
                width,
                (float(view_reference.contact_px[0]), float(view_reference.contact_px[1])),
                view_reference.corridor_px,
                cfg.foveation,
            )
            mask_share = mask_fraction(mask)
        self.masks[view] = mask
        extras = {
            "change": observation.change,
            "expected_motion_px": observation.expected_motion_px,
            "replay_similarity": observation.replay_similarity,
            "stale": float(observation.stale),
            "history_lag": NAN
            if observation.history_lag is None
            else float(observation.history_lag),
            "stamp_lag_frames": observation.stamp_lag_frames,
            "center_error_px": observation.center_error_px,
            "mask_fraction": mask_share,
            "overlay_confirmed": float(overlay.confirmed),
        }
        contact = view_reference.contact_px
        return CameraEvidence(
            view=view,
            available=observation.available,
            consistency=consistency,
            confidence=confidence,
            health_weight=health,
            components={name: components[name] for name in COMPONENTS},
            extras=extras,
            contact_px=(float(contact[0]), float(contact[1]))
            if np.isfinite(contact).all()
            else None,
            observed_px=observation.observed_px,
            corridor_px=view_reference.corridor_px,
            overlay_box=overlay.box if overlay.confirmed else None,
        )

    def _calibration_check(self, cameras: Mapping[str, CameraEvidence]) -> bool:
        """p_cal: the projected tcp persistently far from the observed gripper, motion agreeing."""
        risk = self.config.risk
        bad = False
        for view, evidence in cameras.items():
            error = evidence.extras.get("center_error_px", NAN)
            dynamic = evidence.components.get("dynamic", NAN)
            camera = self.context.cameras.get(view)
            if camera is None:
                continue
            side = float(min(camera.width, camera.height))
            if (
                math.isfinite(error)
                and math.isfinite(dynamic)
                and error > risk.calibration_error * side
                and dynamic >= risk.calibration_dynamic
            ):
                bad = True
        self._calibration_run = self._calibration_run + 1 if bad else 0
        return self._calibration_run >= risk.calibration_steps

    def _note_gain(self, reference: ReferenceState) -> None:
        if self._gain_noted or not reference.gain_estimated or reference.gain_m is None:
            return
        self._gain_noted = True
        self._notes.append(
            MonitorNote(
                code="gain_estimated",
                message=(
                    "the log has no position_scale_m: the action-to-motion gain was estimated "
                    "by regressing tcp motion on executed actions over the first moving steps"
                ),
                values={"position_scale_m": round(reference.gain_m, 6)},
            )
        )

    def findings(self) -> list[Finding]:
        """Findings over the steps seen so far (the stream is taken as ended here)."""
        findings = extract_findings(self._records, self.config.router)
        if self._records:
            last = self._records[-1]
            onset = self.router.open_freeze(last.step)
            index = {r.step: i for i, r in enumerate(self._records)}
            if onset is not None and onset in index:
                first = self._records[index[onset]]
                findings.append(
                    Finding(
                        type=RouterState.FREEZE.value,
                        start_step=first.step,
                        end_step=last.step,
                        start_ns=first.t_ns,
                        end_ns=last.t_ns,
                        confirmed_step=last.step,
                        confidence=last.risk,
                        recoverable=False,
                        cameras=last.cameras,
                        evidence={"open_at_end": True, "steps_in_state": 0},
                    )
                )
        return findings

    def notes(self) -> list[MonitorNote]:
        """What the report must say about this run (estimated gains, missing calibration...)."""
        return list(self._notes)


def run_offline(
    context: MonitorContext, steps: Iterable[Step], config: ActFoveaConfig | None = None
) -> Iterator[StepResult]:
    """Push every step of a log through one :class:`Monitor` (the offline mode)."""
    monitor = Monitor(context, config)
    for step in steps:
        yield monitor.step(step)
