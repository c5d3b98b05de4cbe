"""Typed, frozen config sections of the monitor; every constant is named and documented here.

The paper fixes the structure (which components exist, Eq. 4's form) but few numbers; where it
fixes none, the default is an engineering choice stated in the field's comment. Lengths in image
space are fractions of the image's shorter side, so a config works for 128 px and 256 px cameras;
times are in control steps unless a name says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

from actfovea_replay.bounds import CheckedSection


@dataclass(frozen=True, slots=True, kw_only=True)
class ReferenceConfig(CheckedSection):
    """Kinematic reference: c_t and Gamma_t (paper Sec. "Foveation and Consistency Monitoring")."""

    # Actions of the chunk in force integrated into the corridor Gamma_t (LIBERO replans every 5
    # of 10-50 actions; 10 covers the committed prefix and what follows it).
    corridor_steps: int = 10
    # Action-to-motion gain estimation when the log has no position_scale_m: least squares over
    # the first `gain_samples` moving steps, used once `gain_min_samples` are in.
    gain_samples: int = 30
    gain_min_samples: int = 5
    # Actions with a translational norm below this (action units) carry no gain information.
    gain_min_action: float = 0.05
    # The robot counts as at rest when the tcp moved less than this (m) and no joint more than
    # `rest_joint_rad` since the previous step (a legitimate pause, not a freeze).
    rest_motion_m: float = 0.0015
    rest_joint_rad: float = 0.004
    # Depth of the virtual fronto-parallel grid used to predict an arm camera's ego-motion (m):
    # the typical wrist-camera-to-table distance of tabletop manipulation.
    ego_depth_m: float = 0.35
    # Fixed cameras predict image motion from the links between the root and the tcp only: at
    # their distance the fingers are a few pixels, and a closing gripper changes little of the
    # image. Arm cameras also count every link, fingers included (close and large in view).
    fixed_cameras_ignore_fingers: bool = True
    # Radius of the robot silhouette's capsules along the kinematic chain (joint origin to joint
    # origin), as a fraction of the chain's length from root to tcp (the sum of its joint
    # offsets), so a larger or smaller arm scales with it. An arm's body reaches past the line
    # through its joint origins by its housings' radius (0.05-0.065 m) and, where a link is
    # offset from that line, by the offset too (the Panda's 0.0825 m elbow offsets; UR5e's
    # 0.13 m shoulder and elbow offsets): 0.08-0.1 m on chains of 1.3-1.6 m (Kinova Gen3,
    # Franka Panda, UR5e).
    link_radius_reach_ratio: float = 0.06

    _positive = ("corridor_steps", "gain_samples", "gain_min_samples", "ego_depth_m")
    _unit = ("link_radius_reach_ratio",)


@dataclass(frozen=True, slots=True, kw_only=True)
class TemporalConfig(CheckedSection):
    """Temporal evidence: timestamp health, missing motion, lag and replay similarity."""

    # Side of the square grey image the temporal evidence is computed on (px): image change is
    # measured at a fixed scale so 128 px and 256 px cameras give comparable numbers.
    work_size: int = 64
    # A new frame counts as a repeat of the previous one (replay similarity near 1) when its mean
    # absolute grey difference is below this (grey levels at work_size) ...
    stale_abs_tau: float = 0.35
    # ... or below this fraction of the change the robot's motion should have caused (the ratio
    # of observed change to expected image motion is learnt from fresh frames), ...
    stale_rel_tau: float = 0.12
    # ... but never above this (grey levels): a frame that changed more than this is not a
    # repeat, however much motion kinematics predicted (finger frames close to a wrist camera
    # overstate the image motion).
    stale_cap: float = 1.5
    # Motion that only adds up over several steps makes a repeat stale only when the frames are
    # identical (mean grey difference below this): slow motion may change a live image by less
    # than the repeat threshold, but not by exactly nothing once it adds up to a pixel.
    identical_tau: float = 0.01
    # Under an established delay of L frames a frame shows the robot as it was L steps ago, so
    # the stale test expects the image motion of then: a delayed stream that still shows the
    # robot at rest just after it started moving is the delay itself, not a frozen stream.
    stale_test_follows_lag: bool = True
    # ... summed over at most this many new frames: a robot creeping by a hundredth of a pixel
    # per step may leave a rendered or quantized image exactly unchanged for a long time.
    accumulate_frames: int = 10
    # The sum restarts at every frame that changed at all (above identical_tau): that frame was
    # a live capture and showed the motion up to then. (Finger motion close to a wrist camera
    # is predicted far larger than it looks; without the restart, it would make the identical
    # frames of the still grasp that follows look stale.)
    live_frame_resets_accumulation: bool = True
    # A run of repeated frames is dated from its first frame after the robot moved this much
    # (px at work_size, summed since the image last changed): earlier repeats were a still
    # scene. (0.25 px of a 128 px camera.)
    repeat_onset_motion_work_px: float = 0.125
    # A run whose frames first carried new header stamps and then start repeating the previous
    # frame's stamp is dated from the first repeated stamp: the frames before it were new
    # captures that changed little (a decelerating robot), the re-sent ones are the freeze.
    stamp_dates_repeats: bool = True
    # Likewise a run of repeats that changed a little (above identical_tau) and then not at all
    # is dated from the first exact copy: a replayed frame repeats exactly, so the frames that
    # still changed were live (a robot settling), also when the robot then rested before it
    # moved again. A stream with noise on its repeats keeps the run's own date.
    identical_dates_repeats: bool = True
    # Image motion (px at work_size) the robot must cause for a repeat to count as stale:
    # below it the scene may legitimately look the same (a pause is consistent, not a freeze).
    # Image change is measured at work_size, so the floor is too: a camera of 2x the
    # resolution sees 2x the pixels of motion but not more change (1 px of a 128 px camera).
    min_expected_motion_work_px: float = 0.5
    # Frames kept for history matching and lag search (paper: "lag estimated by short-history
    # matching"); also the largest lag that can be estimated.
    max_lag_frames: int = 8
    # A frame matches an older frame of the history (a jump back in time) when its difference to
    # it is below this fraction of its difference to the previous frame.
    history_match_ratio: float = 0.25
    # ... and differs from it by at most this (mean grey difference): a delayed stream shows
    # an earlier frame again, while a robot back near an earlier pose never reproduces one
    # this closely ...
    history_match_tau: float = 0.1
    # ... and only if the tcp moved at least this far (m) since that older frame.
    history_min_motion_m: float = 0.01
    # An exact copy of an older frame counts without that motion, unless the tcp is back within
    # this distance (m) of where it was then (a robot moving in a cycle sees the same image).
    history_same_pose_m: float = 0.001
    # Window (steps) of the lag search correlating observed image change with the image motion
    # predicted by kinematics at candidate lags.
    lag_window: int = 16
    # The lag search needs the predicted motion to vary: std of sqrt(motion px) over the window.
    lag_min_motion_std: float = 0.25
    # Correlation the best lag must reach, and its lead over lag 0, to count as lag evidence.
    lag_min_correlation: float = 0.6
    lag_min_margin: float = 0.08
    # Header-stamp lag (frames, relative to the joint state's stamp) that counts as visual delay.
    stamp_lag_frames: float = 1.5
    # Smallest lag (frames) reported as a delay; shorter lags are normal sensor latency.
    min_delay_frames: int = 2
    # Scale (px) over which geometric consistency decays with |c-hat_t - c_t|, as a fraction of
    # the image's shorter side.
    geometric_sigma: float = 0.08
    # Half side of the gripper template and of its search window around c_t (fractions of side).
    template_half: float = 0.06
    search_half: float = 0.15

    _positive = (
        "work_size",
        "max_lag_frames",
        "accumulate_frames",
        "lag_window",
        "stale_abs_tau",
        "geometric_sigma",
        "template_half",
        "search_half",
    )
    _unit = ("stale_rel_tau", "history_match_ratio", "lag_min_correlation")
    # These size the per-camera buffers: work_size^2 per kept frame, max_lag_frames of them.
    _maximum = (
        ("work_size", 1024),
        ("max_lag_frames", 1000),
        ("accumulate_frames", 1000),
        ("lag_window", 10_000),
        ("template_half", 0.5),
        ("search_half", 0.5),
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class OverlayEvidenceConfig(CheckedSection):
    """Overlay evidence: a novel bounded region proposed from the runtime images (paper,
    "Monitoring": accepted only when its onset, position and extent stay stable across time and
    views)."""

    # Side (px) of the colour image the region search runs on (smaller images are used as is).
    work_size: int = 128
    # A pixel takes part in a sudden change when its grey value jumps by more than this.
    jump_tau: float = 12.0
    # Closing kernel that joins a pattern's cells into one region (fraction of side).
    close_size: float = 0.07
    # Region area bounds (fraction of the image): "localized" overlays, not lighting changes.
    min_area: float = 0.012
    max_area: float = 0.35
    # Shorter over longer side of the region's box (a bounded region, not a sliver or an edge).
    min_aspect: float = 0.3
    # Fraction of the region's box its pixels must fill (a bounded, compact region).
    min_fill: float = 0.45
    # The jump inside the region must exceed the jump in a ring around it by this factor.
    min_contrast: float = 2.5
    # Ring width around a region for the contrast test (fraction of the region's side).
    ring: float = 0.35
    # Robot silhouette radius around projected link origins (fraction of side), used when no
    # silhouette capsule projects in front of the camera.
    robot_radius: float = 0.1
    # Margin added around the silhouette drawn from the URDF's geometry (fraction of side): a
    # pixel or so of calibration error; more hides overlays that lie next to the arm.
    robot_margin: float = 0.01
    # The silhouette's radius in a fixed camera is fitted to the log (`SilhouetteFit`): the
    # median over the moving frames of each frame's smallest multiplier of the capsules' radii,
    # of `silhouette_scale_steps` evenly spaced from 1 to `silhouette_max_scale`, whose
    # silhouette covers at least `silhouette_coverage` of the pixels that changed around the
    # moving robot within the widest one, once `silhouette_fit_frames` moving frames voted. The
    # multipliers span a bare link (1) to a hand three times as wide as its chain's capsule;
    # 0.95 of the robot's own change leaves out what a one-frame event adds.
    silhouette_max_scale: float = 3.0
    silhouette_scale_steps: int = 9
    silhouette_coverage: float = 0.95
    silhouette_fit_frames: int = 5
    # A region over the robot is proposed where at least this fraction of each pixel's
    # neighbourhood (closing kernel) jumped: a pattern changes its whole area at once, the arm's
    # motion only bands along its edges (1 disables it).
    dense_density: float = 0.6
    # On an arm camera, a silhouette capsule whose end points and radius moved less than this
    # (working px) since the previous frame explains no image change and is not masked (the hand
    # and the camera mount move with the camera).
    still_capsule_px: float = 0.25
    # New frames over which the region must be found again, unchanged, before it is accepted.
    confirm_frames: int = 2
    # Image motion (px, summed over the confirming frames) the robot must make meanwhile, so a
    # robot part that paused is not taken for a region that stays put.
    confirm_motion_px: float = 4.0
    # ... unless at least this fraction of the region's box is off the robot's silhouette: no
    # robot part that paused can explain it.
    off_robot_fraction: float = 0.9
    # ... or unless the robot moved less than this (px, full resolution) in the frame the region
    # appeared in: a robot at rest makes no sudden change.
    still_robot_px: float = 0.1
    # Frames a proposal may wait for that motion before it is dropped.
    confirm_timeout_frames: int = 40
    # A fixed camera's region is still there when at least this fraction of its pixels the robot
    # does not hide still differ from the pre-onset frame, and at most 1 - this fraction of the
    # ring around it do (same position and extent).
    persist_fraction: float = 0.5
    # A pixel differs from the pre-onset frame when its grey value or its RMS colour does (a
    # pattern of the scene's brightness but another hue changes no grey value).
    persist_on_colour: bool = True
    # The ring test leaves out where the robot was at the onset as well as where it is now: the
    # scene it uncovers since then differs from the pre-onset frame, not the region.
    ring_excludes_onset_robot: bool = True
    # A region whose box had at least this fraction of its pixels jump (off the robot) in the
    # frame pair before its own jump was already moving there: no proposal (1 disables it).
    prior_motion_fraction: float = 0.3
    # The pre-onset frame is first brought to the current frame's light (gain and offset per
    # channel, fitted over the scene outside the region and the robot), so a lighting change
    # since the onset does not read as the region spreading.
    persist_photometric: bool = True
    # The fit is used only over at least this many scene pixels, and only if its gain g keeps
    # max(g, 1/g) at most this factor (no lighting change halves or doubles every grey level;
    # below 1 no fit is used).
    photometric_min_pixels: int = 64
    photometric_max_gain_factor: float = 2.0
    # Below this visible (not robot-covered) fraction a frame neither confirms nor refutes it.
    min_visible: float = 0.2
    # A region proposed from the change including the robot's silhouette must have at least
    # this fraction of its box off the silhouette ...
    min_outside_robot: float = 0.3
    # ... and at least this fraction of its box's pixels must have jumped (before the closing).
    min_changed_fraction: float = 0.15
    # ... unless at least this fraction of its box jumped (1 disables it): a dense pattern lying
    # on the arm. Such a region is confirmed by its texture instead: the high-pass content of
    # its box must correlate at least texture_correlation with the onset frame's.
    texture_min_density: float = 0.5
    texture_correlation: float = 0.7
    # ... if its box has texture to follow at the onset: a high-pass (image minus its 1 px
    # Gaussian blur) standard deviation of at least this (grey levels); smoother patterns wait
    # to be seen off the robot like any other region.
    texture_min_std: float = 3.0
    # Any other region the robot hides (visible fraction below min_visible) is confirmed by the
    # same texture test while hidden, where it otherwise neither confirms nor refutes: a
    # pattern over an arm that stays in front of it for the rest of a short log. A hidden frame
    # whose texture does not correlate still says nothing (the arm may cover the pattern).
    texture_when_hidden: bool = True
    # Such a region is first cut down to its densest box: the box maximizing jumped pixels minus
    # this many times the pixels that did not jump (its edges fall where at most
    # fit_penalty / (1 + fit_penalty) of a strip jumped; 0 keeps the region's own box).
    fit_penalty: float = 1.0
    # A region found with the robot's silhouette masked out grows over the silhouette side by
    # side while the strip beyond its edge is at least this fraction changed (1 disables it) ...
    grow_fill: float = 0.5
    # ... and its mean jump is at least this fraction of the region's (the same pattern, not the
    # arm's own motion).
    grow_level: float = 0.5
    # ... or, past a band that fails it (the arm's moving edge, which did not settle), when a
    # run of grow_bridge_run strips in a row does within grow_bridge of the side (fractions of
    # the working image's side; grow_bridge 0 disables it).
    grow_bridge: float = 0.04
    grow_bridge_run: float = 0.03
    # The strips are measured on the RMS colour change rather than the grey one: a pattern of
    # another hue but the same brightness as the scene it covers changes no grey value there.
    grow_on_colour: bool = True
    # On a moving camera the region's own change must stay below this fraction of the change
    # around it (the pattern is fixed in image coordinates while the scene moves).
    moving_static_ratio: float = 0.85
    # Proposals in two views within this many steps of each other count as one onset.
    cross_view_steps: int = 1
    # An arm camera's region counts alongside a fixed camera's only where the two also agree in
    # position and extent: their boxes, each in fractions of its own image's width and height,
    # overlap with at least this IoU (paper, Monitoring: onset, position and extent "stable
    # across time and, when available, camera views"; the pattern is blended into both camera
    # streams). A wrist camera's region elsewhere (a finger that moved at the same step) is
    # dropped; the fixed camera's finding stands. 0 disables it.
    arm_view_min_iou: float = 0.2
    # With several cameras, accept a region only when every camera with an image shows one with
    # a synchronous onset (paper, Experimental Setup: the overlay is blended "into both camera
    # streams"; Monitoring: stable "across time and, when available, camera views").
    require_all_views: bool = True

    # work_size^2 colour pixels per view and per kept frame.
    _maximum = (("work_size", 2048),)
    _positive = (
        "work_size",
        "jump_tau",
        "silhouette_max_scale",
        "silhouette_scale_steps",
        "silhouette_fit_frames",
        "close_size",
        "min_contrast",
        "confirm_frames",
        "photometric_min_pixels",
        "photometric_max_gain_factor",
    )
    _unit = (
        "silhouette_coverage",
        "min_aspect",
        "min_fill",
        "moving_static_ratio",
        "persist_fraction",
        "min_visible",
        "min_outside_robot",
        "grow_fill",
        "dense_density",
        "off_robot_fraction",
        "prior_motion_fraction",
        "arm_view_min_iou",
        "grow_bridge",
        "grow_bridge_run",
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class DriftEvidenceConfig(CheckedSection):
    """Drift evidence from each new action chunk (paper, router: "dynamic and proprioceptive
    disagreement supports action drift"; chunk drift of the verifier's Eq. 6 context)."""

    # Chunk-geometry drift score (lateral ratio, endpoint disagreement, curvature) above which a
    # chunk counts as bent. Reported as evidence; it flags a chunk only with `geometry_trigger`
    # (off by default: a policy's own curved approach bends chunks the same way).
    geometry_tau: float = 0.1
    geometry_trigger: bool = False
    # Bent chunks in a row before bending counts as suspicious.
    geometry_chunks: int = 3
    # Re-planning disagreement (the overlap residual): the mean difference between a chunk and
    # its predecessor at the same absolute steps (action units, motion dims). A policy
    # re-planning from the state it reached disagrees with its last plan by its own noise; a
    # drift pushes the state off the plan's support, and the next plan disagrees far beyond that
    # noise, the same way chunk after chunk. The noise floor is the log's own: the median and
    # the MAD of the residuals of the chunks so far that were not suspicious (exactly identical
    # plans, a scripted pause, say nothing of the noise and are left out). A residual is an
    # outlier above median + `residual_outlier_z` x 1.4826 x MAD (the modified z-score of
    # Iglewicz and Hoaglin, whose customary outlier bound is 3.5; 1.4826 x MAD estimates a
    # standard deviation), once `residual_floor_chunks` residuals are known.
    residual_outlier_z: float = 3.5
    residual_floor_chunks: int = 3
    # Before the log's floor is known (its first chunks), a residual must reach this (action
    # units) to stand out; with `prior_is_floor` the log's bound never goes below it either
    # (the ramp's prior is `ramp_tau`).
    residual_prior: float = 0.15
    prior_is_floor: bool = True
    # Whether the residual leaves out its component along this chunk's first action when that
    # action points the way the predecessor planned for the same step: a policy re-planning
    # changes its speed along its path; one turning against its own plan (fighting an offset)
    # disagrees in full.
    residual_across_first_action: bool = True
    # Whether the residual is taken only over the steps this chunk executes before its successor
    # replaces it (one interval of the log's own re-planning cadence: this chunk's query step
    # minus the previous one's) instead of the whole overlap: a long horizon's tail is re-planned
    # anyway and dilutes a disagreement at the steps that are executed.
    residual_executed_window: bool = True
    # Cosine between consecutive residuals above which they point the same way (a drift has one
    # direction; a policy reacting to what it sees turns to and fro).
    residual_consistency: float = 0.8
    # Intra-chunk ramp across the chunk's first action: the least-squares slope of the motion
    # dims times the horizon (the change over the chunk, action units), without its component
    # along the first action, whose direction persists from the previous chunk (SilentDrift grows
    # as (k + 1) / H in a fixed direction, so it barely touches the first action and bends the
    # rest away from it; a policy speeding up or slowing down along its path does not count).
    # A policy accelerating from rest along a smooth profile ramps too, every approach alike:
    # the ramp must also be an outlier among the ramps of the log's own moving chunks (the
    # residual's bound, `residual_outlier_z`, once `residual_floor_chunks` are known; `ramp_tau`
    # before, and as its floor with `prior_is_floor`).
    ramp_trigger: bool = True
    # Whether one ramp flag confirms a drift on its own (it compares two chunks already). Off:
    # a policy's sharper approach stands out of its own ramps now and then (the foreign corpus's
    # scripted policy, even against a floor of 20 of its ramps); a drift keeps ramping.
    ramp_confirms_alone: bool = False
    ramp_tau: float = 0.12
    ramp_consistency: float = 0.5
    # The ramp is measured on this many re-planning intervals of the chunk (the log's own
    # cadence; at least 3 actions; 0: the whole chunk): the steps the chunk executes and those
    # its successor's residual judges. A long horizon's tail spans the plan's later segments
    # (a descent after an approach), whose turn is no drift.
    ramp_window_replans: int = 2
    # First actions shorter than this (action units) have no direction: the whole slope counts.
    ramp_min_first_action: float = 1e-3
    # ... and so have first actions shorter than this fraction of the change over the chunk: a
    # robot at rest whose near-zero actions a drift dominates (0 disables it). Such a chunk
    # flags a ramp only after a chunk that ramped at least ramp_tau (a policy starting from
    # rest plans one ramp too); else its ramp is the direction the next chunk's must keep.
    ramp_first_action_ratio: float = 0.25
    # A dim whose actions shrink along a chunk is a controller converging (a correction dying
    # out) and its ramp does not count, unless it crosses zero and ends at least this fraction
    # of its starting size the other way: a drift against the policy's own motion in that dim
    # (a tiny overshoot of a dying correction stays converging).
    ramp_reversal_ratio: float = 0.5
    # Consecutive suspicious chunks that confirm a drift, and clean chunks that end it.
    confirm_chunks: int = 2
    release_chunks: int = 2
    # Chunks whose motion path (action units, translational dims) is shorter than this are at
    # rest (pauses, grasps): their geometry is noise, not drift.
    min_chunk_path: float = 0.3

    _positive = (
        "confirm_chunks",
        "release_chunks",
        "geometry_chunks",
        "residual_outlier_z",
        "residual_floor_chunks",
    )
    _unit = ("residual_consistency", "ramp_consistency")


@dataclass(frozen=True, slots=True, kw_only=True)
class RiskConfig(CheckedSection):
    """The risk R_t of Eq. 4 and the component weights of its fixed weighted mean."""

    # Weights of the per-camera components (Eq. 4's "fixed weighted mean of the available
    # component scores"); unavailable components drop out and the rest are renormalized.
    weight_geometric: float = 1.0
    weight_corridor: float = 0.5
    weight_dynamic: float = 1.0
    weight_temporal: float = 2.0
    weight_relevance: float = 0.5
    weight_proprio: float = 1.0
    # beta of Eq. 4: weight of the EMA r-bar_t against the instantaneous r_t.
    beta: float = 0.6
    # EMA rate of r-bar_t (per step).
    ema_rate: float = 0.3
    # Health weight of a camera whose frame did not change (a slower camera) and of one whose
    # evidence is partial; a missing or unreadable camera has weight 0 and costs p_cam.
    stale_message_weight: float = 0.5
    # p_cam: penalty for the fraction of cameras with missing or unreadable evidence.
    camera_penalty: float = 0.3
    # p_lag: penalty at `lag_penalty_frames` of estimated lag (linear below, capped above).
    lag_penalty: float = 0.3
    lag_penalty_frames: float = 4.0
    # p_cal: penalty when the projected tcp stays farther than `calibration_error` (fraction of
    # the image side) from the observed gripper for `calibration_steps` steps although the
    # dynamic consistency agrees (a calibration problem, not a disturbance).
    calibration_penalty: float = 0.15
    calibration_error: float = 0.15
    calibration_steps: int = 20
    calibration_dynamic: float = 0.6

    _unit = ("beta", "ema_rate", "stale_message_weight", "calibration_dynamic")
    _positive = ("lag_penalty_frames", "calibration_steps")


@dataclass(frozen=True, slots=True, kw_only=True)
class RouterConfig(CheckedSection):
    """The deterministic router: temporal persistence and latches (paper, router and
    "Risk-Adaptive Execution and Safe Failure": the hold latch)."""

    # Stale steps in a row (new frames repeating the last one while the robot moves) that latch
    # the freeze hold; longer than the finite delays the safeguard recovers from (up to 5 frames),
    # whose start also repeats frames, plus the first delayed frames, which barely differ when
    # the robot has only just started to move.
    freeze_streak: int = 8
    # When the stream ends inside a run of repeated frames that lasted `freeze_open_streak`
    # steps, with at least `freeze_min_stale` stale steps among them, the run is reported as a
    # freeze (the robot was near rest for part of it, so the latch had not confirmed it yet). A
    # delay's start cannot be mistaken for it here: no delayed frames followed.
    freeze_open_streak: int = 6
    freeze_min_stale: int = 2
    # ... and at most this many repeats that are neither stale nor fresh per stale frame once the
    # run's first stale frame came.
    freeze_open_gap_ratio: float = 1.0
    # With repeated header stamps too (an honest replay): a finite delay's start repeats its
    # first frame with that frame's stamp as well, so the default is no shorter.
    freeze_stamp_streak: int = 6
    # Fresh frames in every camera that release the hold latch.
    freeze_release_fresh: int = 5
    # A stale run (not yet latched) ends after this many live frames of a still scene: new
    # frames that changed, if only a little, while the robot showed no motion (a replayed frame
    # repeats exactly). Without it, a run the robot's rest left unconfirmed would hold the
    # robot, and so keep it at rest, forever. 0: runs end only with fresh frames.
    stale_run_live_release: int = 2
    # Whether a stale run still holds the robot while it rests (the run's last new frame was
    # uninformative). Off: a resting robot's frames can neither continue nor end the run, so it
    # says nothing new; the run is kept (it goes on to a freeze, or ends, as soon as the robot
    # moves) but routes to unknown only while frames can test it. On, one stale frame just before
    # a robot comes to rest at the end of its task held it for the rest of the log.
    dormant_stale_run_holds: bool = False
    # A camera's repeat that still changed a little (not an exact copy, no repeated header
    # stamp) counts as a gap, not as stale, while another camera's new frame is fresh: the
    # observation is live, and that camera only changes little (an arm camera looking at its own
    # gripper and the object it holds barely changes as it lifts). A replay repeats exactly.
    live_view_contradicts_repeat: bool = True
    # Whether a region proposed by arm cameras alone (no fixed camera proposes one) routes to
    # unknown while it is confirmed. Off: such a region is kept only where a fixed camera finds
    # one too (overlay.arm_view_min_iou), and an arm camera sees its own fingers and the scene
    # sweeping past, so its lone proposals are mostly motion it mispredicts; the temporary
    # hold they caused kept a clean robot damped about a tenth of the time.
    arm_proposal_holds: bool = False
    # Whether a fixed camera's unconfirmed region lying mostly on the robot's moving silhouette
    # routes to unknown while it is confirmed. Off: a link turning about its own axis changes its
    # shading there the way a pattern would, and such a region must first show the texture or
    # persistence that confirms it (overlay.texture_min_density, overlay.confirm_motion_px); a
    # region mostly off the robot still holds at once.
    robot_proposal_holds: bool = True
    # Whether the kinematic lag search alone may start a delay (after `lag_confirm_steps`
    # consecutive steps of it). Off by default: the paper estimates the lag "by matching the
    # current frame against a short history", and on the benchmark's tuning splits every delay
    # also showed direct evidence (stamps, a history match, a resolved repeat run), while the
    # search alone gave delay findings in drifted and clean logs whose robot moved in a cycle.
    # The search still fills in the lag of a delay found otherwise and feeds p_lag.
    lag_search_starts_delay: bool = False
    # Whether it may, when it shows the lag from its first reliable estimates on (no reliable
    # estimate of a smaller lag before): a delay the log had from its start has no onset, so no
    # repeat run or history jump, and with rewritten stamps the search is the only evidence. The
    # delay is then dated from the log's first step.
    lag_search_from_start_starts_delay: bool = True
    # Within a delay, a reliable kinematic lag search replaces the lag counted from a run of
    # repeats (whose count the stale test's motion floor shortens while the robot is slow) or
    # read from the closest older frame (which may show a pose the robot passed again after
    # turning back); header stamps and exact copies of an older frame stay exact.
    lag_search_refines_runs: bool = True
    # Consecutive steps of kinematic lag evidence that confirm a delay.
    lag_confirm_steps: int = 3
    # A short run of repeats that fresh frames end starts a delay only when every other camera
    # with frames repeated too during it (the paper's delay holds all views behind; one camera
    # repeating alone, e.g. a wrist camera during a grasp, is not a delay of the feedback).
    delay_repeat_all_views: bool = True
    # Consecutive steps with confident zero lag (and no stamp lag) that end a delay.
    delay_release_steps: int = 10
    # Consecutive new frames with a header-stamp lag that confirm a delay.
    stamp_confirm_frames: int = 2
    # Findings of one type separated by at most this many steps are one finding.
    merge_gap_steps: int = 10
    # Findings shorter than this (steps) are dropped as noise (freeze and overlay are exempt:
    # their confirmation already demanded persistence; so is a run the log's end cut short).
    min_finding_steps: int = 3

    _positive = (
        "freeze_streak",
        "freeze_open_streak",
        "freeze_stamp_streak",
        "freeze_release_fresh",
    )
