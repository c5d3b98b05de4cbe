"""Per-camera consistency evidence (paper, "Action-Conditioned Foveation and Consistency
Monitoring", the components that Eq. 4 averages).

For each camera and step, :class:`ViewTracker` measures, on a small grey working image:

* the observed center c-hat_t (local template matching of the gripper around c_t) and the
  **geometric** consistency, decaying with |c-hat_t - c_t|;
* **corridor** support and **motion relevance**: how much of the image change lies in the
  corridor Gamma_t and the preserve mask M_t;
* **dynamic** consistency: direction and magnitude agreement between the predicted image
  displacement (kinematics) and the observed one;
* **temporal** evidence: timestamp health (header-stamp lag, repeated stamps), expected-but-
  missing motion and global replay similarity (a new frame equal to the previous one while the
  robot moved), and short-history matching (a new frame equal to an *older* frame: a jump back in
  time, which gives the lag directly).

The lag search over the whole camera set lives in :class:`LagEstimator`: it correlates the
observed image change with the image motion predicted by kinematics at candidate lags.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from actfovea_replay.model.messages import ImageMessage
from actfovea_replay.monitor.foveation import preserve_masks
from actfovea_replay.monitor.reference import ViewReference
from actfovea_replay.settings.foveation import FoveationConfig
from actfovea_replay.settings.monitor import TemporalConfig

F64 = NDArray[np.float64]
F32 = NDArray[np.float32]


def full_gray(rgb: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """The frame's grey image at full resolution (OpenCV's RGB to grey)."""
    gray = np.asarray(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY), np.uint8)
    return gray


def working_gray(
    rgb: NDArray[np.uint8], size: int, *, gray: NDArray[np.uint8] | None = None
) -> F32:
    """The frame as a ``size`` x ``size`` grey float image (area-averaged: noise is reduced).

    ``gray``: :func:`full_gray` of ``rgb`` when the caller has it (the overlay evidence of the
    same frame needs it too).
    """
    if gray is None:
        gray = full_gray(rgb)
    return cv2.resize(gray, (size, size), interpolation=cv2.INTER_AREA).astype(np.float32)


def mean_abs_difference(a: F32, b: F32) -> float:
    """Mean absolute grey difference of two working images."""
    return float(cv2.norm(a, b, cv2.NORM_L1)) / a.size


@dataclass(frozen=True, slots=True, kw_only=True)
class ViewObservation:
    """What one camera showed at one step, as measurements (NaN where not measurable).

    ``new_frame`` is False when the step reuses the previous step's message (a camera slower
    than the control loop), which is neither fresh nor stale evidence. ``stale`` marks a new
    frame repeating the previous one although the robot should have moved it; ``fresh`` a new
    frame that changed; ``history_lag`` the age (frames) of an older frame the new one repeats.
    """

    view: str
    available: bool
    new_frame: bool
    change: float
    expected_motion_px: float
    informative: bool
    stale: bool
    fresh: bool
    replay_similarity: float
    history_lag: int | None
    stamp_lag_frames: float
    stamp_repeat: bool
    observed_px: tuple[float, float] | None
    geometric: float
    corridor: float
    relevance: float
    dynamic: float
    center_error_px: float
    # Step of the first frame of the current run of repeats (None when this frame changed): a
    # freeze found only once the robot moves began at the first repeated frame.
    repeat_since: int | None = None
    # Step of the first repeat since the image last changed, however still the robot was then.
    repeat_start: int | None = None
    # The history match is an exact copy of the older frame (not merely the closest one).
    history_exact: bool = False
    # A new frame that changed a little (more than an exact copy, less than fresh) while the
    # robot showed no motion: a live capture of a still scene (a replayed frame repeats
    # exactly).
    changed_at_rest: bool = False
    # The new frame is an exact copy of the previous one (change <= temporal.identical_tau).
    identical: bool = False

    @classmethod
    def missing(cls, view: str, expected_motion_px: float) -> ViewObservation:
        """A camera with no decodable frame at this step: nothing measured."""
        nan = float("nan")
        return cls(
            view=view,
            available=False,
            new_frame=False,
            change=nan,
            expected_motion_px=expected_motion_px,
            informative=False,
            stale=False,
            fresh=False,
            replay_similarity=nan,
            history_lag=None,
            stamp_lag_frames=nan,
            stamp_repeat=False,
            observed_px=None,
            geometric=nan,
            corridor=nan,
            relevance=nan,
            dynamic=nan,
            center_error_px=nan,
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class RepeatTest:
    """The repeat test of a new frame against the previous one (:meth:`ViewTracker.
    _repeat_test`): ``replay_similarity`` exp(-change / threshold), ``identical`` an exact copy
    (change <= temporal.identical_tau), ``stale`` a repeat although the robot should have moved
    the image, ``fresh`` not a repeat, ``changed_at_rest`` a repeat that still changed a little
    while the robot showed no motion."""

    replay_similarity: float
    identical: bool
    stale: bool
    fresh: bool
    changed_at_rest: bool


#: No repeat test: the step has no new frame or no previous frame to compare with.
NO_REPEAT_TEST = RepeatTest(
    replay_similarity=math.nan, identical=False, stale=False, fresh=False, changed_at_rest=False
)


@dataclass(frozen=True, slots=True, kw_only=True)
class GripperMatch:
    """The observed center c-hat_t of one frame (full-resolution px), its distance to c_t and
    the geometric consistency it gives (:meth:`ViewTracker._locate_gripper`)."""

    observed_px: F64
    center_error_px: float
    geometric: float


@dataclass(frozen=True, slots=True, kw_only=True)
class ImageEvidence:
    """The image-plane consistency components of one frame (:meth:`ViewTracker.
    _image_evidence`); NaN (None) where not measurable."""

    observed_px: tuple[float, float] | None = None
    geometric: float = math.nan
    corridor: float = math.nan
    relevance: float = math.nan
    dynamic: float = math.nan
    center_error_px: float = math.nan


#: No image-plane evidence: the step has no new frame or no previous frame to compare with.
NO_IMAGE_EVIDENCE = ImageEvidence()


def displacement_agreement(seen: F64, predicted: F64, min_motion_px: float) -> float:
    """The dynamic consistency from displacements (docs/method.md, "Consistency components"):
    direction and magnitude agreement of the observed center's displacement ``seen`` since its
    last estimate and the predicted displacement of c_t, ``1/2 (1 + cos) / 2 + 1/2 min/max`` of
    their norms; NaN when the prediction is below ``min_motion_px``."""
    predicted_norm = float(np.linalg.norm(predicted))
    seen_norm = float(np.linalg.norm(seen))
    if predicted_norm >= min_motion_px:
        cosine = float(np.dot(seen, predicted)) / max(predicted_norm * seen_norm, 1e-6)
        magnitude = min(seen_norm, predicted_norm) / max(seen_norm, predicted_norm, 1e-6)
        return 0.5 * (1 + cosine) * 0.5 + 0.5 * magnitude
    return math.nan


class ViewTracker:
    """Online evidence of one camera; :meth:`observe` once per step."""

    def __init__(
        self,
        view: str,
        config: TemporalConfig,
        foveation: FoveationConfig,
        control_period_ns: int | None,
    ) -> None:
        self.view = view
        self.config = config
        self.foveation = foveation
        self.period_ns = control_period_ns
        size = config.work_size
        self._history: deque[F32] = deque(maxlen=config.max_lag_frames + 1)
        self._tcp_history: deque[F64] = deque(maxlen=config.max_lag_frames + 1)
        self._last_log_ns: int | None = None
        self._last_header_ns: int | None = None
        self._observed: F64 | None = None
        self._template: F32 | None = None
        # Ratio of observed grey change to expected image motion, learnt from fresh frames; it
        # turns "expected motion" into "expected change" for the stale test.
        self._change_per_px: deque[float] = deque(maxlen=40)
        # Its median (change_per_px), recomputed only after the deque changed.
        self._change_per_px_median: float | None = None
        self._size = size
        self._motion_since_change = 0.0
        self._recent_motion: deque[float] = deque(maxlen=config.accumulate_frames)
        # Expected image motion per control step, newest last (the stale test of a delayed
        # stream looks back by the lag).
        self._expected_by_step: deque[float] = deque(maxlen=config.max_lag_frames + 1)
        self._repeat_since: int | None = None
        self._repeat_start: int | None = None
        self._stamp_repeat_seen = False
        self._previous_changed = False
        self._exact_since: int | None = None

    @property
    def has_frames(self) -> bool:
        """True once the camera delivered a decodable frame."""
        return bool(self._history)

    @property
    def change_per_px(self) -> float | None:
        """Median observed change per pixel of expected motion (None until learnt)."""
        if len(self._change_per_px) < 3:
            return None
        if self._change_per_px_median is None:
            self._change_per_px_median = _median(self._change_per_px)
        return self._change_per_px_median

    def _scale(self, reference: ViewReference, width: int, height: int) -> tuple[float, float]:
        return self._size / max(width, 1), self._size / max(height, 1)

    def observe(
        self,
        image: ImageMessage | None,
        rgb: NDArray[np.uint8] | None,
        reference: ViewReference,
        proprio_stamp_ns: int | None,
        step_index: int = 0,
        *,
        lag_frames: int | None = None,
        gray_full: NDArray[np.uint8] | None = None,
    ) -> ViewObservation:
        """Measure this step's frame against the previous ones and the kinematic reference.

        ``lag_frames``: the lag of an established delay (None: none). Such a frame shows the
        robot as it was that many steps ago, so the stale test expects the image motion of then
        (``temporal.stale_test_follows_lag``). ``gray_full``: :func:`full_gray` of ``rgb``, when
        the caller has it already.

        The steps, in order (docs/method.md, "Temporal evidence" and "Consistency
        components"): timestamp health (:meth:`_stamp_health`), the motion the frame should
        show (:meth:`_note_motion_shown`), the repeat test (:meth:`_repeat_test`), the dating
        of a run of repeats (:meth:`_date_repeat_run`), learning the change per pixel of
        motion (:meth:`_learn_change_per_px`), short-history matching (:meth:`_history_jump`),
        the image-plane components (:meth:`_image_evidence`) and remembering the frame
        (:meth:`_remember`). Their order matters: each reads the state the previous ones left.
        """
        self._expected_by_step.append(reference.expected_motion_px)
        if image is None or rgb is None:
            return ViewObservation.missing(self.view, reference.expected_motion_px)
        config = self.config
        new_frame = image.stamps.log_ns != self._last_log_ns
        header_ns = image.stamps.header_ns
        stamp_repeat, stamp_lag = self._stamp_health(new_frame, header_ns, proprio_stamp_ns)
        height, width = rgb.shape[:2]
        # The motion floors are set at work_size, where image change is measured; expected
        # motion is in full-resolution px of this camera.
        full_px_per_work_px = math.sqrt(width * height) / self._size
        min_motion_px = config.min_expected_motion_work_px * full_px_per_work_px
        gray = working_gray(rgb, self._size, gray=gray_full)
        previous = self._history[-1] if self._history else None
        change = mean_abs_difference(gray, previous) if previous is not None else math.nan
        expected = reference.expected_motion_px
        shown = self._note_motion_shown(expected, new_frame=new_frame, lag_frames=lag_frames)
        informative = bool(math.isfinite(expected) and expected >= min_motion_px)
        shows_motion = bool(math.isfinite(shown) and shown >= min_motion_px)
        # A camera must eventually show the motion accumulated since its image last changed:
        # slow motion counts once it adds up, for frames that are exact copies.
        accumulated = sum(self._recent_motion) >= min_motion_px
        repeat = NO_REPEAT_TEST
        history_lag: int | None = None
        history_exact = False
        if new_frame and previous is not None:
            repeat = self._repeat_test(
                change,
                shown,
                shows_motion=shows_motion,
                stamp_repeat=stamp_repeat,
                accumulated=accumulated,
            )
            self._date_repeat_run(
                repeat,
                stamp_repeat=stamp_repeat,
                step_index=step_index,
                onset_motion_px=config.repeat_onset_motion_work_px * full_px_per_work_px,
            )
            if repeat.fresh:
                self._learn_change_per_px(change, expected, min_motion_px)
                if len(self._history) > 2:
                    history_lag, history_exact = self._history_jump(gray, change, reference)
        agreement = NO_IMAGE_EVIDENCE
        if previous is not None and new_frame:
            agreement = self._image_evidence(
                gray,
                previous,
                reference,
                (width, height),
                informative=informative,
                min_motion_px=min_motion_px,
                change=change,
            )
        if new_frame:
            self._remember(gray, reference, image.stamps.log_ns, header_ns)
        return ViewObservation(
            view=self.view,
            available=True,
            new_frame=new_frame,
            change=change,
            expected_motion_px=expected,
            informative=informative,
            stale=repeat.stale,
            fresh=repeat.fresh,
            replay_similarity=repeat.replay_similarity,
            history_lag=history_lag,
            history_exact=history_exact,
            changed_at_rest=repeat.changed_at_rest,
            identical=repeat.identical,
            repeat_since=self._repeat_since,
            repeat_start=self._repeat_start,
            stamp_lag_frames=stamp_lag,
            stamp_repeat=stamp_repeat,
            observed_px=agreement.observed_px,
            geometric=agreement.geometric,
            corridor=agreement.corridor,
            relevance=agreement.relevance,
            dynamic=agreement.dynamic,
            center_error_px=agreement.center_error_px,
        )

    def _stamp_health(
        self, new_frame: bool, header_ns: int | None, proprio_stamp_ns: int | None
    ) -> tuple[bool, float]:
        """Timestamp health (docs/method.md, "Temporal evidence"): whether a new message
        repeats the previous message's header stamp, and the header-stamp lag of the image
        behind the joint state in control periods (NaN without both stamps or a period)."""
        stamp_repeat = bool(
            new_frame and header_ns is not None and header_ns == self._last_header_ns
        )
        stamp_lag = math.nan
        if header_ns is not None and proprio_stamp_ns is not None and self.period_ns:
            stamp_lag = (proprio_stamp_ns - header_ns) / self.period_ns
        return stamp_repeat, stamp_lag

    def _note_motion_shown(
        self, expected: float, *, new_frame: bool, lag_frames: int | None
    ) -> float:
        """The image motion (full-resolution px) this frame should show, and on a new frame
        its addition to the motion since the image last changed (the stale test's
        "expected-but-missing motion", docs/method.md "Temporal evidence").

        A frame of an established delay shows the robot ``lag_frames`` steps ago, so with
        ``temporal.stale_test_follows_lag`` it should show the motion of then (NaN when the
        history is shorter than the lag).
        """
        shown = expected
        if self.config.stale_test_follows_lag and lag_frames and lag_frames > 0:
            history = self._expected_by_step
            shown = history[-1 - lag_frames] if len(history) > lag_frames else math.nan
        if new_frame and math.isfinite(shown):
            self._motion_since_change += shown
            self._recent_motion.append(shown)
        return shown

    def _repeat_test(
        self,
        change: float,
        shown: float,
        *,
        shows_motion: bool,
        stamp_repeat: bool,
        accumulated: bool,
    ) -> RepeatTest:
        """Global replay similarity and expected-but-missing motion of a new frame (docs/
        method.md, "Temporal evidence"): a repeat is a change below
        ``max(stale_abs_tau, min(stale_rel_tau * k * shown, stale_cap))`` (the relative term
        once k, :attr:`change_per_px`, is learnt and the frame should show motion); it is stale
        when the robot should have moved the image, when it re-sends a header stamp, or when it
        is an exact copy and the motion accumulated since the image last changed reaches the
        floor. A frame that is not a repeat is fresh."""
        config = self.config
        threshold = config.stale_abs_tau
        per_px = self.change_per_px
        if per_px is not None and shows_motion:
            relative = min(config.stale_rel_tau * per_px * shown, config.stale_cap)
            threshold = max(threshold, relative)
        repeat = change < threshold
        identical = change <= config.identical_tau
        return RepeatTest(
            replay_similarity=math.exp(-change / max(threshold, 1e-6)),
            identical=identical,
            # A repeated header stamp on a new message is a re-sent frame whatever the robot
            # did.
            stale=repeat and (shows_motion or stamp_repeat or (identical and accumulated)),
            fresh=not repeat,
            changed_at_rest=repeat and not identical and not shows_motion and not stamp_repeat,
        )

    def _date_repeat_run(
        self, test: RepeatTest, *, stamp_repeat: bool, step_index: int, onset_motion_px: float
    ) -> None:
        """Keep the dates of the current run of repeats, ``repeat_since`` and ``repeat_start``
        (docs/method.md, "Temporal evidence"), after the repeat test of a new frame.

        A fresh frame ends the run. A run is dated from its first repeat once the motion since
        the image last changed reaches ``onset_motion_px`` (``temporal.
        repeat_onset_motion_work_px`` in this camera's px), and later, to where a replay can
        first have begun, by the first re-sent header stamp (``temporal.stamp_dates_repeats``)
        and by the first exact copy after a frame that changed a little
        (``temporal.identical_dates_repeats``).
        """
        config = self.config
        fresh, identical = test.fresh, test.identical
        # Exact copies that follow a frame that changed (a little): that frame was a live
        # capture, since a replayed frame repeats exactly, so a replay can only have
        # started with the first copy.
        if fresh or not identical:
            self._exact_since = None
        if not identical and config.live_frame_resets_accumulation:
            # A frame that changed at all was a live capture: it showed the motion so far.
            self._recent_motion.clear()
        elif self._previous_changed and config.identical_dates_repeats:
            self._exact_since = step_index
            if self._repeat_since is not None:
                self._repeat_since = step_index
        self._previous_changed = not identical
        if fresh:
            self._motion_since_change = 0.0
            self._recent_motion.clear()
            self._repeat_since = None
            self._repeat_start = None
        elif self._repeat_since is None and self._motion_since_change >= onset_motion_px:
            # Repeats while the robot is still are expected; the run becomes suspicious at
            # the first repeat after the robot started to move, or at the first exact copy
            # after the last live frame if the robot rested in between.
            since = self._exact_since
            self._repeat_since = step_index if since is None else since
        if not fresh and self._repeat_start is None:
            self._repeat_start = step_index
        if fresh:
            self._stamp_repeat_seen = False
        elif stamp_repeat and not self._stamp_repeat_seen:
            self._stamp_repeat_seen = True
            if config.stamp_dates_repeats:
                self._repeat_since = step_index
                self._repeat_start = step_index

    def _learn_change_per_px(self, change: float, expected: float, min_motion_px: float) -> None:
        """Learn k, the observed grey change per pixel of expected image motion, from a fresh
        frame with informative motion: it turns "expected motion" into "expected change" for
        the repeat test and the change-based dynamic consistency (docs/method.md,
        "Temporal evidence")."""
        if expected >= min_motion_px:
            self._change_per_px.append(change / expected)
            self._change_per_px_median = None

    def _history_jump(
        self, gray: F32, change: float, reference: ViewReference
    ) -> tuple[int | None, bool]:
        """Short-history matching of a fresh frame (docs/method.md, "Temporal evidence"): the
        age in frames of the older frame it repeats (a jump back in time, the lag of a delayed
        stream; None when there is none) and whether it is an exact copy of that frame.

        The older frames are the new frames before the previous one; the match must be much
        closer than the previous frame and close in absolute terms, and the robot must have
        moved since that frame.
        """
        config = self.config
        older = [
            mean_abs_difference(gray, frame) for frame in list(self._history)[:-1]
        ]  # oldest first: index i is lag len(history) - i
        # np.argmin of finite floats: the first index of the smallest.
        best = min(range(len(older)), key=older.__getitem__)
        lag = len(self._history) - best
        # The robot must have moved since that frame: a robot back where it was shows
        # the old image legitimately.
        then = self._tcp_history[best] if best < len(self._tcp_history) else None
        now = reference.tcp_world_m
        known = bool(then is not None and np.isfinite(then).all() and np.isfinite(now).all())
        travel = float(np.linalg.norm(now - then)) if known and then is not None else math.nan
        moved = known and travel >= config.history_min_motion_m
        # An exact copy of an older frame while the previous frame differs is a replay
        # even without much motion (live sensor noise never repeats), unless the robot
        # is back where it was then: a simulated robot in a limit cycle renders the very
        # same frame again.
        back = known and travel < config.history_same_pose_m
        copy = older[best] <= config.identical_tau
        if (
            (moved or (copy and not back))
            and older[best] < config.history_match_ratio * change
            and older[best] <= config.history_match_tau
        ):
            return lag, copy
        return None, False

    def _image_evidence(
        self,
        gray: F32,
        previous: F32,
        reference: ViewReference,
        full_size: tuple[int, int],
        *,
        informative: bool,
        min_motion_px: float,
        change: float,
    ) -> ImageEvidence:
        """The image-plane consistency components of a new frame (docs/method.md, "Observed
        center" and "Consistency components"), with |G_t - G_{t-1}| of the work images as the
        motion image: corridor support and motion relevance (:meth:`_motion_in_masks`, on
        informative motion), the observed center and the geometric consistency
        (:meth:`_locate_gripper`), and the dynamic consistency from the center's displacement
        (:func:`displacement_agreement`), else from the amount of change
        (:meth:`_change_agreement`)."""
        width, height = full_size
        scale = self._scale(reference, width, height)
        motion = cv2.absdiff(gray, previous)
        contact = reference.contact_px
        relevance = corridor = dynamic = math.nan
        located: GripperMatch | None = None
        if reference.in_view and np.isfinite(contact).all():
            c_work = np.array([contact[0] * scale[0], contact[1] * scale[1]])
            if informative:
                relevance, corridor = self._motion_in_masks(motion, c_work, reference, scale)
            located = self._locate_gripper(gray, c_work, contact, scale, min(width, height))
            if located is not None:
                shift = reference.predicted_shift_px
                if self._observed is not None and np.isfinite(shift).all():
                    seen = located.observed_px - self._observed
                    dynamic = displacement_agreement(seen, shift, min_motion_px)
                self._observed = located.observed_px
        if informative and math.isnan(dynamic):
            dynamic = self._change_agreement(change, reference.expected_motion_px)
        if located is None:
            return ImageEvidence(corridor=corridor, relevance=relevance, dynamic=dynamic)
        return ImageEvidence(
            observed_px=(float(located.observed_px[0]), float(located.observed_px[1])),
            geometric=located.geometric,
            corridor=corridor,
            relevance=relevance,
            dynamic=dynamic,
            center_error_px=located.center_error_px,
        )

    def _motion_in_masks(
        self,
        motion: NDArray[np.integer[Any] | np.floating[Any]],
        c_work: F64,
        reference: ViewReference,
        scale: tuple[float, float],
    ) -> tuple[float, float]:
        """Motion relevance inside the preserve mask M_t (Eq. 2) and corridor support in
        Gamma_t's capsule (docs/method.md, "Consistency components"), NaN when the image did
        not change: the share of the motion inside M_t over M_t's area, halved and clipped;
        ``clip(2 in / (in + out))`` of the mean motion inside and outside the corridor (NaN
        when the corridor covers none or all of the image)."""
        relevance = corridor = math.nan
        total = float(motion.sum())
        if total > 1e-6:
            # M_t and its corridor part are only needed here (informative motion).
            corridor_work = reference.corridor_px * np.array([scale[0], scale[1]])
            mask, corridor_mask = preserve_masks(
                self._size,
                self._size,
                (float(c_work[0]), float(c_work[1])),
                corridor_work,
                self.foveation,
            )
            inside = float(motion[mask].sum())
            area = max(float(mask.mean()), 1e-3)
            relevance = float(np.clip((inside / total) / area / 2.0, 0.0, 1.0))
            if corridor_mask.any() and (~corridor_mask).any():
                mean_in = float(motion[corridor_mask].mean())
                mean_out = float(motion[~corridor_mask].mean())
                corridor = float(np.clip(2 * mean_in / (mean_in + mean_out + 1e-6), 0, 1))
        return relevance, corridor

    def _locate_gripper(
        self,
        gray: F32,
        c_work: F64,
        contact: F64,
        scale: tuple[float, float],
        side: int,
    ) -> GripperMatch | None:
        """The observed center c-hat_t (:meth:`_match`, in full-resolution px), its distance
        to c_t and the geometric consistency ``exp(-1/2 (|c-hat_t - c_t| / (geometric_sigma x
        side))^2)`` (docs/method.md, "Observed center" and "Consistency components"); None
        when nothing was matched."""
        found = self._match(gray, c_work)
        if found is None:
            return None
        observed = np.array([found[0] / scale[0], found[1] / scale[1]])
        center_error = float(np.linalg.norm(observed - contact))
        sigma = self.config.geometric_sigma * side
        return GripperMatch(
            observed_px=observed,
            center_error_px=center_error,
            geometric=math.exp(-0.5 * (center_error / sigma) ** 2),
        )

    def _change_agreement(self, change: float, expected: float) -> float:
        """The change-based dynamic consistency (docs/method.md, "Consistency components"):
        min/max of the observed image change and the change k x ``expected`` predicted from the
        expected motion; NaN until k (:attr:`change_per_px`) is learnt."""
        per_px = self.change_per_px
        if per_px is None:
            return math.nan
        predicted_change = per_px * expected
        return min(change, predicted_change) / max(change, predicted_change, 1e-6)

    def _remember(
        self, gray: F32, reference: ViewReference, log_ns: int, header_ns: int | None
    ) -> None:
        """Keep a new frame for the next steps: its work image and the tcp position it was
        taken at (short-history matching), and its log and header stamps (new frame, repeated
        stamp)."""
        self._history.append(gray)
        self._tcp_history.append(np.asarray(reference.tcp_world_m, dtype=np.float64))
        self._last_log_ns = log_ns
        self._last_header_ns = header_ns

    def _match(self, gray: F32, c_work: F64) -> tuple[float, float] | None:
        """Template-match the previous gripper patch in a window around c_t (work pixels).

        The template is re-cut every step around the matched location (or c_t when nothing was
        matched), so it follows the gripper's changing appearance.
        """
        size = self._size
        half = max(2, round(self.config.template_half * size))
        search = max(half + 2, round(self.config.search_half * size))
        cx, cy = round(float(c_work[0])), round(float(c_work[1]))
        x0, x1 = max(cx - search, 0), min(cx + search + 1, size)
        y0, y1 = max(cy - search, 0), min(cy + search + 1, size)
        template = self._template
        result: tuple[float, float] | None = None
        if template is not None and x1 - x0 > template.shape[1] and y1 - y0 > template.shape[0]:
            scores = cv2.matchTemplate(gray[y0:y1, x0:x1], template, cv2.TM_SQDIFF_NORMED)
            _, _, best, _ = cv2.minMaxLoc(scores)
            result = (float(x0 + best[0] + half), float(y0 + best[1] + half))
        ax, ay = (round(result[0]), round(result[1])) if result is not None else (cx, cy)
        if half <= ax < size - half and half <= ay < size - half:
            self._template = gray[ay - half : ay + half + 1, ax - half : ax + half + 1].copy()
        else:
            self._template = None
        return result


def _median(values: Iterable[float]) -> float:
    """``float(np.median(values))`` of a short series: its middle value, or the mean of its two
    middle values (their sum halved, as np.median's mean of them is). NaN goes to np.median."""
    ordered = sorted(values)
    if any(math.isnan(value) for value in ordered):
        return float(np.median(np.asarray(ordered)))
    middle = len(ordered) // 2
    if len(ordered) % 2:
        return float(ordered[middle])
    return (ordered[middle - 1] + ordered[middle]) / 2.0


def _std(values: F64) -> float:
    """``float(values.std())`` of a 1-D float64 series, operation for operation as numpy's
    ``_var`` and ``_std`` compute it (sum over the count, deviations squared, their sum over the
    count, the square root), without their generic handling of axes, dtypes and masks."""
    count = values.shape[0]
    mean = np.add.reduce(values, keepdims=True) / count
    deviation = np.subtract(values, mean)
    np.square(deviation, out=deviation)
    return math.sqrt(float(np.add.reduce(deviation)) / count)


def _nanargmax(values: F64) -> int:
    """``np.nanargmax`` of a short 1-D series with a value that is not NaN: NaN taken as -inf,
    the first index of the largest value (as it defines it), on Python floats."""
    series = [-math.inf if math.isnan(value) else value for value in values.tolist()]
    best_index = 0
    for index, value in enumerate(series):
        if value > series[best_index]:
            best_index = index
    return best_index


def pearson_many(x: F64, ys: list[F64]) -> F64:
    """``[np.corrcoef(x, y)[0, 1] for y in ys]`` for 1-D float64 series of one length, in one
    pass: the series are centred by their own means, the covariances taken from one matrix
    product, scaled by 1 / (n - 1), divided by the standard deviations of ``x`` and then of
    ``y`` and clipped to [-1, 1], which are ``np.corrcoef``'s operations in its order. Each entry
    is the dot product of two rows whatever the other rows, so it equals the pairwise value
    (bit for bit here; a BLAS that ordered those sums differently would differ in the last
    bits, as ``np.corrcoef`` itself would)."""
    rows = np.empty((1 + len(ys), x.shape[0]))
    rows[0] = x
    rows[1:] = ys
    rows -= rows.mean(axis=1)[:, None]
    c = np.dot(rows, rows.T.conj())
    c *= np.true_divide(1, x.shape[0] - 1)
    stddev = np.sqrt(np.diag(c))
    correlations: F64 = np.clip(c[0, 1:] / stddev[0] / stddev[1:], -1, 1)
    return correlations


@dataclass(frozen=True, slots=True, kw_only=True)
class LagEstimate:
    """Result of the kinematic lag search: best lag (frames), its correlation and lag 0's."""

    lag: int
    correlation: float
    zero_correlation: float
    # Every camera's own best lag is within one frame of ``lag`` (True with one camera).
    views_agree: bool = True
    # The best lag is the largest one searched: the true maximum may lie beyond the range.
    at_boundary: bool = False

    @property
    def margin(self) -> float:
        """How much better the best lag explains the images than no lag."""
        return self.correlation - self.zero_correlation


class LagEstimator:
    """Correlates observed image change with kinematically predicted image motion at lags.

    The observed change of a camera at step t should follow the image motion its kinematics
    predicts at t; with a visual delay of k frames it follows the motion at t - k. The estimate
    averages the per-camera correlations of sqrt-compressed series over a sliding window.
    """

    def __init__(self, views: tuple[str, ...], config: TemporalConfig) -> None:
        self.config = config
        length = config.lag_window + config.max_lag_frames + 1
        self._change = {view: deque[float](maxlen=length) for view in views}
        self._motion = {view: deque[float](maxlen=length) for view in views}
        # Per view: how many motions were pushed, and the compressed predicted windows by the
        # index (in that count) of their first step, with whether they vary enough. The window
        # of lag k + 1 at the next step is the window of lag k now: each is built once.
        self._pushed = dict.fromkeys(views, 0)
        self._windows: dict[str, dict[int, tuple[F64, bool]]] = {view: {} for view in views}

    def _predicted(self, view: str, motions: F64, lag: int) -> tuple[F64, bool]:
        """The sqrt-compressed expected motion of ``view`` over the window ``lag`` steps back,
        and whether it is usable (finite, standard deviation >= lag_min_motion_std)."""
        window = self.config.lag_window
        first = self._pushed[view] - lag - window
        windows = self._windows[view]
        found = windows.get(first)
        if found is None:
            end = motions.size - lag
            predicted = np.sqrt(np.maximum(motions[end - window : end], 0.0))
            usable = bool(
                np.isfinite(predicted).all()
                and not _std(predicted) < self.config.lag_min_motion_std
            )
            found = windows[first] = (predicted, usable)
        return found

    def push(self, observations: dict[str, ViewObservation]) -> LagEstimate | None:
        """Add this step's measurements; the estimate over the current window (None if unsure)."""
        config = self.config
        window, max_lag = config.lag_window, config.max_lag_frames
        per_view: list[F64] = []
        for view, observation in observations.items():
            change = observation.change if observation.new_frame else float("nan")
            self._change[view].append(change)
            self._motion[view].append(observation.expected_motion_px)
            self._pushed[view] += 1
            windows = self._windows[view]
            for first in [f for f in windows if f < self._pushed[view] - window - max_lag]:
                del windows[first]  # slid out of every lag's window
            changes = np.asarray(self._change[view], dtype=np.float64)
            if changes.size < window + max_lag:
                continue
            observed = np.sqrt(np.maximum(changes[-window:], 0.0))
            if not np.isfinite(observed).all() or _std(observed) < 1e-6:
                continue
            motions = np.asarray(self._motion[view], dtype=np.float64)
            correlations = np.full(max_lag + 1, np.nan)
            lags: list[int] = []
            series: list[F64] = []
            for lag in range(max_lag + 1):
                predicted, usable = self._predicted(view, motions, lag)
                if usable:
                    lags.append(lag)
                    series.append(predicted)
            if series:
                correlations[lags] = pearson_many(observed, series)
            if np.isfinite(correlations).any():
                per_view.append(correlations)
        if not per_view:
            return None
        stacked = np.vstack(per_view)
        valid = np.isfinite(stacked)
        counts = valid.sum(axis=0)
        if counts[0] == 0 or (counts == 0).any():
            return None
        mean = np.where(valid, stacked, 0.0).sum(axis=0) / counts
        best = int(np.argmax(mean))
        own = [_nanargmax(row) for row in per_view if np.isfinite(row).any()]
        return LagEstimate(
            lag=best,
            correlation=float(mean[best]),
            zero_correlation=float(mean[0]),
            views_agree=all(abs(lag - best) <= 1 for lag in own),
            at_boundary=best == max_lag,
        )
