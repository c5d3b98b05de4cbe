"""Configuration of the recovery bank, the action verifier and the executor (pure data).

The paper fixes the structure of these stages (Eqs. 5-7) but almost none of their numbers; the
defaults below are ours, each documented where it is declared, and every one is written into the
reports of ``actfovea replay`` / ``actfovea eval``.
"""

from __future__ import annotations

from dataclasses import dataclass

from actfovea_replay.bounds import CheckedSection
from actfovea_replay.errors import ConfigError


@dataclass(frozen=True, slots=True, kw_only=True)
class RecoveryConfig(CheckedSection):
    """The candidate bank (paper Sec. "Consistency-Guided Recovery"): raw, foveated, temporally
    stabilized and overlay-deblended observations."""

    # Temporally stabilized candidate: the image is translated by gain x the observed-to-predicted
    # centre bias, the gain rising by this much per frame of estimated lag ...
    stabilize_gain_per_frame: float = 0.25
    # ... up to this gain ...
    stabilize_max_gain: float = 1.0
    # ... and falling with freshness: gain x (1 - freshness), freshness the camera's temporal
    # consistency in [0, 1] (a frame the temporal evidence calls fresh is not moved).
    stabilize_uses_freshness: bool = True
    # Wrist-camera translations are attenuated by this factor (the whole image moves with the
    # hand, so a bias there is mostly the camera's own motion).
    stabilize_wrist_factor: float = 0.3
    # No translation larger than this fraction of the image's shorter side.
    stabilize_max_shift: float = 0.15
    # Overlay repair (Eq. 5): the clean reference is aligned to the overlaid frame by the median
    # dense optical flow (Farneback) over the pixels outside the box dilated by this fraction of
    # its longer side.
    align_exclusion_margin: float = 0.1
    # alpha-hat is the least alpha under which the first overlaid frame is a blend of the aligned
    # reference and a pattern within [0, 255]: this percentile of the per-pixel bounds (a high
    # percentile rather than the maximum, against compression noise) ...
    alpha_percentile: float = 95.0
    # ... only over pixels that changed by more than this (grey levels, any channel) ...
    alpha_min_change: float = 6.0
    # ... unless the bounds have a sharp peak: at least alpha_peak_share of them within one
    # histogram bin of alpha_peak_width either side of the fullest (a pattern with cells at 0
    # or 255, like the paper's checker, puts every bound at alpha; motion spreads them above).
    alpha_peak_share: float = 0.3
    alpha_peak_width: float = 0.01
    # ... and kept within these bounds (an alpha near 1 has nothing left to recover).
    alpha_min: float = 0.05
    alpha_max: float = 0.9
    # Q-hat is the per-pixel median of the estimates from up to this many overlaid frames, each
    # against the reference aligned to it (alpha-hat from the first): a robot part that crossed
    # the box in one of them does not imprint itself on the pattern.
    pattern_frames: int = 3
    # The paper blends one overlay, with one alpha, into every stream: alpha-hat is the least
    # of the views' estimates (what else moves in a box only raises its bounds).
    alpha_shared_across_views: bool = True
    # An arm (moving) camera whose own evidence found no region while a fixed camera confirmed
    # one is tested for the same overlay at the same place (the fixed camera's box in fractions
    # of the image): the paper's overlay sits still in image space in every stream. The
    # hypothesis is kept only when the onset frame changed inside that box by at least this
    # many times its change outside (the camera's own motion aligned away).
    transfer_to_arm_views: bool = True
    transfer_min_contrast: float = 2.0
    # The repair's box grows past the detected one, a pixel line at a time, while the line's
    # change at onset (against the aligned reference) is at least this fraction of the box's
    # median change: a detector's box often stops short of a pattern lying over the robot.
    # It grows by at most repair_grow_max x the box's side on each side (0: no growth) ...
    repair_grow_ratio: float = 0.5
    repair_grow_max: float = 1.0
    # ... and, when several views hold the overlay, each view's box becomes the union of all of
    # them in fractions of the image (the overlay's place is the same in every stream).
    repair_union_views: bool = True
    # Gaussian feathering of the repair at the box boundary: the correction continues this many
    # sigmas beyond the box, weighted by a Gaussian of sigma feather_sigma_px (0: none).
    feather_sigma_px: float = 1.0
    feather_extent_sigmas: float = 2.0
    # A reconstructed pixel is clipped when Eq. 5 before clipping leaves [0, 255] by more than
    # this (grey levels).
    clip_tolerance: float = 2.0
    # Boundary continuity: exp(-excess / seam_scale), excess the mean absolute step across the
    # box edge (inner vs outer ring of pixels) beyond the clean reference's own step there.
    seam_scale: float = 25.0
    # The repair is admitted only when every detected view is reconstructed and the weakest
    # view's quality (detection confidence x (1 - clipping ratio) x boundary continuity) is at
    # least this. (Chosen with overlay_strong_quality on the closed-loop calibration seeds
    # 1000-1011, never the reported ones: good repairs there score 0.2-0.6, their seams
    # lowering continuity most.)
    admit_quality: float = 0.25

    _positive = ("alpha_percentile", "pattern_frames", "transfer_min_contrast")
    _unit = (
        "stabilize_wrist_factor",
        "stabilize_max_shift",
        "align_exclusion_margin",
        "alpha_min",
        "alpha_peak_share",
        "alpha_peak_width",
        "admit_quality",
    )

    def __post_init__(self) -> None:
        CheckedSection.__post_init__(self)
        if self.alpha_max >= 1.0:
            msg = f"recovery.alpha_max must be < 1, got {self.alpha_max!r}"
            raise ConfigError(msg)
        if self.alpha_percentile > 100.0:
            msg = f"recovery.alpha_percentile must be <= 100, got {self.alpha_percentile!r}"
            raise ConfigError(msg)


@dataclass(frozen=True, slots=True, kw_only=True)
class VerifierConfig(CheckedSection):
    """The action verifier (Eq. 6), candidate selection and the overlay rule (paper Sec.
    "Consistency-Guided Recovery and Action Verification")."""

    # The fixed non-negative weights w of Eq. 6 over the terms u_k (renormalized over the terms
    # a chunk defines): first-action direction, endpoint direction, motion magnitude, smoothness,
    # horizon and chunk drift.
    weight_first_direction: float = 0.2
    weight_endpoint_direction: float = 0.1
    weight_magnitude: float = 0.2
    weight_smoothness: float = 0.15
    weight_horizon: float = 0.1
    weight_drift: float = 0.2
    # Magnitude agreement exp(-|ln((m + floor) / (m_ref + floor))| / tolerance): the first step's
    # norm against the last executed one's (action units; the floor keeps a robot at rest
    # comparable).
    magnitude_tolerance: float = 1.0
    magnitude_floor: float = 0.05
    # Only a first step faster than the last executed one lowers the magnitude term: a policy
    # that slows down or stops (to grasp, to release) makes the conservative change.
    magnitude_one_sided: bool = True
    # A direction term is defined only for motions at least this long (action units, Euclidean
    # over the motion dims): the direction of a step at rest is noise.
    direction_min_norm: float = 0.05
    # A direction's disagreement counts in full from this speed (action units per step; the
    # reference's: the last executed step, the plan in force's mean step) and in proportion
    # below it: a robot creeping to a sub-goal reverses legitimately when the policy moves on
    # to the next one (approach to descent), a fast one does not.
    direction_full_norm: float = 0.3
    # The per-policy action envelope: the largest motion step (action units, Euclidean over the
    # motion dims) a chunk may hold; beyond it the magnitude term shrinks by envelope / step, and
    # during confirmed overlay recovery the selected chunk is scaled into it.
    action_envelope: float = 1.0
    # The threat-conditioned bonus b_k of the candidate matched to the threat (deblended under an
    # overlay, stabilized under a delay, foveated under unknown evidence).
    matched_bonus: float = 0.05
    # Execution modes from V_k: normal at or above normal_min_score, short horizon above
    # short_min_score, servo recovery above servo_min_score, safe failure below.
    normal_min_score: float = 0.7
    short_min_score: float = 0.5
    servo_min_score: float = 0.3
    # Their caps: a short horizon executes this many actions; servo recovery this many at this
    # motion scale.
    short_horizon_steps: int = 2
    servo_horizon_steps: int = 1
    servo_scale: float = 0.5
    # Selection utility: V_k plus the mode's utility (minus safe_failure_penalty for a chunk only
    # safe failure would execute), minus priority_step per rank below the highest-priority
    # candidate, plus threat_preference for the candidate matched to the threat.
    utility_normal: float = 0.1
    utility_short: float = 0.05
    utility_servo: float = 0.0
    safe_failure_penalty: float = 1.0
    priority_step: float = 0.01
    threat_preference: float = 0.02
    # Candidate expansion: beyond the first candidate only when the risk is at least this or the
    # router names a recoverable threat, and the first candidate's V is below normal_min_score
    # (an overlay with an admitted repair always compares raw and repaired).
    expand_min_risk: float = 0.3
    # The overlay rule: raw and repaired agree when their first overlay_compare_steps motion
    # actions have summed displacements at least this cosine apart and an RMS difference of at
    # most overlay_agree_rms (action units); the repaired chunk is taken otherwise only with a
    # reconstruction quality of at least overlay_strong_quality and a V no more than
    # overlay_score_tolerance below raw's.
    overlay_compare_steps: int = 3
    overlay_agree_cosine: float = 0.9
    overlay_agree_rms: float = 0.1
    overlay_strong_quality: float = 0.3
    overlay_score_tolerance: float = 0.1

    _positive = ("magnitude_tolerance", "action_envelope", "overlay_compare_steps")
    _unit = (
        "normal_min_score",
        "short_min_score",
        "servo_min_score",
        "servo_scale",
        "overlay_strong_quality",
        "overlay_agree_cosine",
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class ExecutorConfig(CheckedSection):
    """The risk-adaptive executor (Eq. 7) and safe failure (paper Sec. "Risk-Adaptive Execution
    and Safe Failure")."""

    # Monitor stage: below damp_risk execution is preserved; from it motion is damped by
    # damp_scale; from shorten_risk the horizon is also cut to shorten_horizon_steps; from
    # hold_risk, and in the freeze state, the robot holds.
    damp_risk: float = 0.45
    damp_scale: float = 0.6
    shorten_risk: float = 0.6
    shorten_horizon_steps: int = 2
    hold_risk: float = 0.9
    # In the router's drift state a chunk runs at most this many actions before the policy is
    # queried again, whatever the risk (0: the risk decides alone): the paper's bounded
    # execution for action-side drift. Drift grows along a chunk (row k carries (k + 1) / H of
    # it), so its first action carries the least. On calibration seeds 1000-1079 under drift
    # with a direction per episode, success was 88.8% at 0, 95.0% at 2 and 97.5% at 1; clean,
    # overlay and delay episodes on seeds 1000-1029 were the same at all three.
    drift_horizon_steps: int = 1
    # The router's "unknown" state (evidence being confirmed) holds too: the paper's temporary
    # hold that keeps uncertain observations from the policy.
    hold_while_unknown: bool = True
    # ... during which the policy is not queried. While a region is being confirmed (the views
    # stay fresh) the robot goes on with the rest of the chunk it was executing, damped by
    # damp_scale and cut to shorten_horizon_steps; while a stale run is (it may be a freeze),
    # when nothing is left, or with this off, it holds still.
    continue_while_holding: bool = True
    # A temporary hold for a region being confirmed lasts at most this many steps; then the
    # policy is queried again and its chunk executed damped and short (the region's
    # confirmation needs the robot to move).
    max_temporary_hold_steps: int = 5
    # Under a finite delay of L frames (router state delay), a plan runs at least L + 1 actions
    # before the next query, whatever horizon the monitor or the verifier set (still within the
    # replanning period and the chunk): a query sooner would show the policy an image from
    # before its last plan began, and it would correct again what it already corrected. Off by
    # default: with the policy stub, on calibration seeds 1012-1051 under a 3-frame delay, it
    # took success from 87.5% to 72.5% (longer damped prefixes overshoot the grasp alignment).
    delay_horizon_covers_lag: bool = False
    # Safe failure (and a hold the freeze latch triggers) may prepend one reverse action: the
    # last executed motion negated and scaled to at most reverse_max_norm (action units).
    reverse_on_safe_failure: bool = True
    reverse_max_norm: float = 0.5
    # Length of the guard chunk emitted under an unrecoverable hold without querying the policy.
    guard_chunk_steps: int = 5

    _positive = ("shorten_horizon_steps", "guard_chunk_steps")
    _unit = ("damp_risk", "damp_scale", "shorten_risk", "hold_risk")


@dataclass(frozen=True, slots=True, kw_only=True)
class OpenPiConfig(CheckedSection):
    """The openpi policy-server client (``--policy openpi://HOST:PORT``): how an observation
    becomes openpi's LIBERO example element."""

    # Side of the square images sent to the server (openpi's LIBERO example: 224).
    image_size: int = 224
    # The log's views sent as observation/image and observation/wrist_image.
    image_view: str = "agentview"
    wrist_view: str = "wrist"
    # Rotate both images by 180 degrees first (for logs recorded from LIBERO's raw renders,
    # which LIBERO draws upside down; a ROS camera's images are upright).
    rotate_180: bool = False
    # Seconds to wait for the connection and the metadata frame, and for each reply.
    open_timeout_s: float = 30.0
    reply_timeout_s: float = 120.0

    _positive = ("image_size", "open_timeout_s", "reply_timeout_s")
    _maximum = (("image_size", 4096), ("open_timeout_s", 86_400), ("reply_timeout_s", 86_400))


@dataclass(frozen=True, slots=True, kw_only=True)
class BaselineConfig(CheckedSection):
    """The paper's three training-free runtime baselines (Table "Training-free runtime
    comparisons"). Their parameters are fixed here, before ActFovea is tuned."""

    # Action Clip/Smoothing: each motion dim is smoothed by an exponential moving average with
    # this weight on the new action (1: no smoothing) ...
    smoothing_weight: float = 0.5
    # ... and clipped to +/- this (action units).
    clip_limit: float = 0.5
    # Fixed Short Horizon: only this many actions of every chunk are executed before the policy
    # is queried again.
    short_horizon_steps: int = 2
    # Timestamp-Only Hold: hold (zero motion, the previous gripper command) while a camera's
    # newest frame is older than this (ms, header stamp against the control step's time) ...
    max_frame_age_ms: float = 100.0
    # ... or repeats the previous frame's pixels exactly (a stalled stream).
    hold_on_repeated_image: bool = True

    _positive = ("clip_limit", "short_horizon_steps", "max_frame_age_ms")
    _unit = ("smoothing_weight",)
