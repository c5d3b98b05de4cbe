"""The router, the findings built from its output, and the risk of Eq. 4 (monitor/core.py,
monitor/findings.py) on hand-made evidence.

Observations and step records are built directly; persistence lengths come from the config, so
the tests follow a re-tuned RouterConfig.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.errors import ConfigError
from actfovea_replay.model.episode import Step
from actfovea_replay.model.messages import (
    ActionMessage,
    ImageEncoding,
    ImageMessage,
    Stamps,
    frozen_array,
)
from actfovea_replay.model.policy import ActionSpace, PolicyMetadata
from actfovea_replay.monitor.context import CameraModel, MonitorContext
from actfovea_replay.monitor.core import (
    LagSource,
    Monitor,
    Router,
    RouterDecision,
    camera_consistency,
    live_views,
    proprio_agreement,
    risk_from_cameras,
)
from actfovea_replay.monitor.drift import DriftState
from actfovea_replay.monitor.evidence import LagEstimate, ViewObservation, ViewTracker
from actfovea_replay.monitor.findings import StepRecord, extract_findings
from actfovea_replay.monitor.overlay import OverlayState
from actfovea_replay.monitor.reference import ReferenceSource, ViewReference
from actfovea_replay.monitor.results import (
    COMPONENTS,
    THREAT_STATES,
    Box,
    CameraEvidence,
    RouterState,
)
from actfovea_replay.settings.monitor import RiskConfig, RouterConfig

CONFIG = ActFoveaConfig()
ROUTER = CONFIG.router
RISK = CONFIG.risk
MIN_DELAY = CONFIG.temporal.min_delay_frames
T0 = 1_760_000_000_000_000_000
PERIOD = 50_000_000
VIEWS = ("agentview", "wrist")


def _observation(view: str = "agentview", **values: Any) -> ViewObservation:
    """An observation with every measurement absent, then ``values`` (new fields get defaults)."""
    defaults: dict[str, Any] = {}
    for spec in dataclasses.fields(ViewObservation):
        kind = str(spec.type)
        if "None" in kind:
            defaults[spec.name] = None
        elif kind == "bool":
            defaults[spec.name] = False
        elif kind == "int":
            defaults[spec.name] = 0
        elif kind == "str":
            defaults[spec.name] = view
        else:
            defaults[spec.name] = math.nan
    defaults.update(view=view, available=True, new_frame=True, expected_motion_px=20.0)
    defaults.update(values)
    return ViewObservation(**defaults)


def _stale(view: str = "agentview") -> ViewObservation:
    return _observation(
        view, stale=True, informative=True, change=0.0, identical=True, replay_similarity=1.0
    )


def _near_repeat(view: str = "agentview") -> ViewObservation:
    """A repeat the robot's motion should not have left (stale), yet not an exact copy."""
    return _observation(view, stale=True, informative=True, change=0.2, replay_similarity=0.6)


def _fresh(view: str = "agentview") -> ViewObservation:
    return _observation(view, fresh=True, informative=True, change=10.0, replay_similarity=0.01)


def _paused(view: str = "agentview") -> ViewObservation:
    """A repeat while nothing should move (a legitimate pause): neither stale nor fresh."""
    return _observation(view, expected_motion_px=0.0, change=0.0, replay_similarity=1.0)


NO_OVERLAY = OverlayState(
    proposed=False, confirmed=False, onset_step=None, box=None, confidence=0.0, jump=0.0
)
NO_DRIFT = DriftState(active=False, onset_step=None, score=0.0, latest=None)


class _Driver:
    """Feeds a Router one step at a time with no lag, overlay or drift evidence."""

    def __init__(self, views: tuple[str, ...] = ("agentview",)) -> None:
        self.views = views
        self.router = Router(views, ROUTER, MIN_DELAY)
        self.step = 0

    def feed(self, observations: Mapping[str, ViewObservation]) -> RouterDecision:
        decision = self.router.update(
            step=self.step,
            observations=observations,
            lag=None,
            lag_reliable=False,
            overlays=dict.fromkeys(self.views, NO_OVERLAY),
            drift=NO_DRIFT,
        )
        self.step += 1
        return decision

    def run(self, observations: Iterable[Mapping[str, ViewObservation]]) -> list[RouterDecision]:
        return [self.feed(o) for o in observations]


# -- router: the freeze latch ---------------------------------------------------------------


def test_freeze_latches_after_freeze_streak_stale_frames() -> None:
    driver = _Driver()
    warmup = driver.run([{"agentview": _fresh()}] * 5)
    assert {d.state for d in warmup} == {RouterState.CONSISTENT}
    stale = driver.run([{"agentview": _stale()}] * (ROUTER.freeze_streak + 3))
    onset = len(warmup)
    before = stale[: ROUTER.freeze_streak - 1]
    assert all(d.state is not RouterState.FREEZE for d in before)
    assert all(d.hold for d in before)  # held while the stale run is being confirmed
    latched = stale[ROUTER.freeze_streak - 1 :]
    assert all(d.state is RouterState.FREEZE for d in latched)
    assert all(not d.recoverable and d.hold for d in latched)
    assert all(d.onset_step == onset for d in latched)


def test_freeze_releases_after_freeze_release_fresh_fresh_frames() -> None:
    driver = _Driver()
    driver.run([{"agentview": _fresh()}] * 3)
    driver.run([{"agentview": _stale()}] * (ROUTER.freeze_streak + 4))
    fresh = driver.run([{"agentview": _fresh()}] * (ROUTER.freeze_release_fresh + 3))
    held = fresh[: ROUTER.freeze_release_fresh - 1]
    assert all(d.state is RouterState.FREEZE for d in held)
    released = fresh[ROUTER.freeze_release_fresh - 1 :]
    assert all(d.state is not RouterState.FREEZE for d in released)
    assert released[-1].state is RouterState.CONSISTENT


def test_the_latch_releases_only_when_every_camera_is_fresh_again() -> None:
    driver = _Driver(VIEWS)
    driver.run([{"agentview": _fresh("agentview"), "wrist": _fresh("wrist")}] * 3)
    frozen = driver.run(
        [{"agentview": _stale("agentview"), "wrist": _fresh("wrist")}] * (ROUTER.freeze_streak + 2)
    )
    assert frozen[-1].state is RouterState.FREEZE
    mixed = driver.run(
        [{"agentview": _fresh("agentview"), "wrist": _stale("wrist")}]
        * (ROUTER.freeze_release_fresh + 2)
    )
    assert all(d.state is RouterState.FREEZE for d in mixed)
    both = driver.run(
        [{"agentview": _fresh("agentview"), "wrist": _fresh("wrist")}]
        * (ROUTER.freeze_release_fresh + 2)
    )
    assert both[-1].state is not RouterState.FREEZE


def test_a_near_repeat_beside_a_live_camera_is_no_freeze() -> None:
    # An arm camera looking at its gripper and the object it holds as the arm lifts: its frames
    # barely change, but the other camera shows the observation is live.
    driver = _Driver(VIEWS)
    decisions = driver.run(
        [{"agentview": _fresh("agentview"), "wrist": _near_repeat("wrist")}]
        * (2 * ROUTER.freeze_streak)
    )
    assert all(d.state is RouterState.CONSISTENT for d in decisions)
    # Without a live camera the same repeats are a freeze ...
    alone = _Driver(VIEWS).run(
        [{"agentview": _near_repeat("agentview"), "wrist": _near_repeat("wrist")}]
        * (ROUTER.freeze_streak + 2)
    )
    assert alone[-1].state is RouterState.FREEZE
    # ... and so are exact copies, whatever another camera shows.
    exact = _Driver(VIEWS).run(
        [{"agentview": _fresh("agentview"), "wrist": _stale("wrist")}] * (ROUTER.freeze_streak + 2)
    )
    assert exact[-1].state is RouterState.FREEZE
    ruled_off = dataclasses.replace(ROUTER, live_view_contradicts_repeat=False)
    plain = _Driver(VIEWS)
    plain.router = Router(VIEWS, ruled_off, MIN_DELAY)
    kept = plain.run(
        [{"agentview": _fresh("agentview"), "wrist": _near_repeat("wrist")}]
        * (ROUTER.freeze_streak + 2)
    )
    assert kept[-1].state is RouterState.FREEZE


def test_frames_that_are_not_new_neither_build_nor_break_the_streak() -> None:
    driver = _Driver()
    driver.run([{"agentview": _fresh()}] * 3)
    decisions = []
    for _ in range(ROUTER.freeze_streak):
        decisions.append(driver.feed({"agentview": _stale()}))
        decisions.append(driver.feed({"agentview": _observation(new_frame=False)}))
    assert decisions[-1].state is RouterState.FREEZE
    assert sum(d.state is not RouterState.FREEZE for d in decisions) == 2 * ROUTER.freeze_streak - 2


def test_a_legitimate_pause_is_consistent_never_freeze() -> None:
    driver = _Driver()
    decisions = driver.run([{"agentview": _fresh()}] * 5)
    decisions += driver.run([{"agentview": _paused()}] * (4 * ROUTER.freeze_streak))
    decisions += driver.run([{"agentview": _fresh()}] * 5)
    assert {d.state for d in decisions} == {RouterState.CONSISTENT}
    assert not any(d.hold for d in decisions)


def test_a_short_stale_run_ended_by_fresh_frames_is_a_recoverable_delay() -> None:
    if ROUTER.freeze_streak <= MIN_DELAY:
        pytest.skip("no stale run is both a delay and shorter than a freeze")
    driver = _Driver()
    driver.run([{"agentview": _fresh()}] * 5)
    repeats = MIN_DELAY
    driver.run([{"agentview": _stale()}] * repeats)
    decision = driver.feed({"agentview": _fresh()})
    assert decision.state is RouterState.DELAY
    assert decision.recoverable and decision.lag_frames == repeats
    assert decision.onset_step == 5


@pytest.mark.parametrize("both", [True, False])
def test_a_short_repeat_run_is_a_delay_only_when_every_camera_repeats(both: bool) -> None:
    # The feedback delay holds every view behind; a wrist camera repeating alone while the
    # agentview stays fresh (a grasp close to the camera) is not one.
    views = ("agentview", "wrist")
    driver = _Driver(views)
    driver.run([{v: _fresh(v) for v in views}] * 5)
    other = _stale("agentview") if both else _fresh("agentview")
    driver.run([{"agentview": other, "wrist": _stale("wrist")}] * MIN_DELAY)
    decision = driver.feed({v: _fresh(v) for v in views})
    assert (decision.state is RouterState.DELAY) is both


def test_a_history_jump_starts_a_delay_with_its_lag() -> None:
    lag = MIN_DELAY + 1
    driver = _Driver()
    driver.run([{"agentview": _fresh()}] * 5)
    jumped = dataclasses.replace(_fresh(), history_lag=lag)
    decision = driver.feed({"agentview": jumped})
    assert decision.state is RouterState.DELAY
    assert decision.lag_frames == lag


def test_a_stale_run_open_at_the_end_is_a_freeze_even_if_read_as_lag_meanwhile() -> None:
    # The stream ends inside a stale run too short for the latch; a "delay" first seen during
    # the run (its repeats look like lag) must not excuse the run as that delay's catch-up.
    run = ROUTER.freeze_open_streak
    assert run < ROUTER.freeze_streak
    driver = _Driver()
    driver.run([{"agentview": _fresh()}] * 5)
    driver.run([{"agentview": _stale()}] * (run - 1))
    lag = run + 2  # more frames than the run's stale ones
    driver.feed({"agentview": dataclasses.replace(_stale(), history_lag=lag)})
    assert driver.router.current_lag == lag
    assert driver.router.open_freeze(driver.step - 1) == 5


def test_an_open_run_that_began_while_the_robot_rested_dates_from_its_first_repeat() -> None:
    # Frozen during a pause: the image stops changing at step 5, the robot moves again only for
    # the last two steps before the log ends. The run is a freeze from its first repeat.
    driver = _Driver()
    driver.run([{"agentview": _fresh()}] * 5)
    rest = dataclasses.replace(_paused(), repeat_start=5)
    driver.run([{"agentview": rest}] * ROUTER.freeze_open_streak)
    moving = dataclasses.replace(_stale(), repeat_start=5, repeat_since=driver.step)
    driver.run([{"agentview": moving}] * ROUTER.freeze_min_stale)
    assert driver.router.open_freeze(driver.step - 1) == 5


def test_an_open_run_of_mostly_non_stale_repeats_is_not_a_freeze() -> None:
    # A far, slow view: its image changes a little less than the repeat threshold while the
    # robot moves a little; two frames read as stale among many that do not.
    driver = _Driver()
    driver.run([{"agentview": _fresh()}] * 5)
    for _ in range(ROUTER.freeze_min_stale):
        driver.feed({"agentview": _stale()})
        gaps = math.floor(ROUTER.freeze_open_gap_ratio * ROUTER.freeze_min_stale) + 1
        driver.run([{"agentview": _paused()}] * gaps)
    assert driver.step - 5 >= ROUTER.freeze_open_streak
    assert driver.router.open_freeze(driver.step - 1) is None


def _feed_lag(router: Router, step: int, lag: int) -> RouterDecision:
    estimate = LagEstimate(lag=lag, correlation=0.9, zero_correlation=0.2)
    return router.update(
        step=step,
        observations={"agentview": _fresh()},
        lag=estimate,
        lag_reliable=True,
        overlays={"agentview": NO_OVERLAY},
        drift=NO_DRIFT,
    )


@pytest.mark.parametrize("starts", [False, True])
def test_the_lag_search_alone_starts_a_delay_only_when_configured(starts: bool) -> None:
    # The images kept up with the joints first: a lag found later has an onset to look for.
    config = dataclasses.replace(ROUTER, lag_search_starts_delay=starts)
    router = Router(("agentview",), config, MIN_DELAY)
    for step in range(3):
        _feed_lag(router, step, 0)
    lag = MIN_DELAY + 1
    states = [_feed_lag(router, step, lag).state for step in range(3, config.lag_confirm_steps + 5)]
    assert (RouterState.DELAY in states) is starts


@pytest.mark.parametrize("from_start", [True, False])
def test_a_lag_the_search_shows_from_its_first_estimate_is_a_delay_from_the_start(
    from_start: bool,
) -> None:
    # A camera pipeline that lags from the first frame: no repeat run, no history jump, no
    # stamp lag (rewritten stamps); the search is the only evidence, and it has no onset.
    config = dataclasses.replace(
        ROUTER, lag_search_starts_delay=False, lag_search_from_start_starts_delay=from_start
    )
    router = Router(("agentview",), config, MIN_DELAY)
    first = 20  # the search's first full window
    decisions = [
        _feed_lag(router, step, MIN_DELAY)
        for step in range(first, first + config.lag_confirm_steps)
    ]
    assert (decisions[-1].state is RouterState.DELAY) is from_start
    if from_start:
        assert decisions[-1].onset_step == 0
        assert decisions[-1].lag_frames == MIN_DELAY


@pytest.mark.parametrize("refines", [True, False])
def test_a_reliable_lag_search_refines_a_lag_counted_from_repeats(refines: bool) -> None:
    if ROUTER.freeze_streak <= MIN_DELAY + 1:
        pytest.skip("no stale run is both a delay and shorter than a freeze")
    config = dataclasses.replace(ROUTER, lag_search_refines_runs=refines)
    driver = _Driver()
    driver.router = Router(("agentview",), config, MIN_DELAY)
    driver.run([{"agentview": _fresh()}] * 5)
    driver.run([{"agentview": _stale()}] * MIN_DELAY)  # the motion floor hid one repeat
    assert driver.feed({"agentview": _fresh()}).lag_frames == MIN_DELAY
    searched = MIN_DELAY + 1
    decisions = [
        _feed_lag(driver.router, step, searched)
        for step in range(driver.step, driver.step + config.lag_confirm_steps + 1)
    ]
    assert decisions[-1].state is RouterState.DELAY
    assert decisions[-1].lag_frames == (searched if refines else MIN_DELAY)


@pytest.mark.parametrize("exact", [True, False])
def test_the_lag_search_refines_a_closest_frame_match_but_not_an_exact_copy(exact: bool) -> None:
    driver = _Driver()
    driver.run([{"agentview": _fresh()}] * 5)
    matched = MIN_DELAY + 2
    jumped = dataclasses.replace(_fresh(), history_lag=matched, history_exact=exact)
    assert driver.feed({"agentview": jumped}).lag_frames == matched
    searched = MIN_DELAY
    decisions = [
        _feed_lag(driver.router, step, searched)
        for step in range(driver.step, driver.step + ROUTER.lag_confirm_steps + 1)
    ]
    assert decisions[-1].lag_frames == (matched if exact else searched)


def test_missing_images_do_not_release_the_freeze_latch() -> None:
    driver = _Driver()
    driver.run([{"agentview": _fresh()}] * 3)
    driver.run([{"agentview": _stale()}] * (ROUTER.freeze_streak + 1))
    missing = driver.run([{"agentview": _observation(available=False, new_frame=False)}] * 3)
    assert all(d.state is RouterState.FREEZE for d in missing)


# -- router: the named steps of Router.update, one at a time ---------------------------------


def _router(views: tuple[str, ...] = ("agentview",), **settings: Any) -> Router:
    return Router(views, dataclasses.replace(ROUTER, **settings), MIN_DELAY)


def _repeats(router: Router, frames: Sequence[ViewObservation], first_step: int = 0) -> None:
    """Feed ``frames`` of one camera to the stale-run step alone."""
    for step, observation in enumerate(frames, start=first_step):
        observations = {"agentview": observation}
        live = live_views(observations)
        router._track_repeats("agentview", observation, step, live=live, views=observations)


def test_track_repeats_dates_a_stale_run_by_its_first_repeat_and_a_fresh_frame_ends_it() -> None:
    router = _router()
    _repeats(router, [_fresh(), dataclasses.replace(_stale(), repeat_since=0, repeat_start=0)])
    streak = router._views["agentview"]
    assert (streak.stale, streak.onset, streak.run_start, streak.last_stale_step) == (1, 0, 0, 1)
    _repeats(router, [_fresh()], first_step=2)
    assert (streak.stale, streak.fresh) == (0, 1)


def test_track_repeats_reads_a_short_run_that_fresh_frames_end_as_a_delay_of_its_length() -> None:
    if ROUTER.freeze_streak <= MIN_DELAY:
        pytest.skip("no stale run is both a delay and shorter than a freeze")
    router = _router()
    _repeats(router, [_fresh(), *[_stale()] * MIN_DELAY, _fresh()])
    assert router.current_lag == MIN_DELAY


def test_track_repeats_counts_a_repeat_that_is_neither_stale_nor_fresh_as_a_gap() -> None:
    router = _router()
    _repeats(router, [_fresh(), _stale(), _paused(), _paused()])
    streak = router._views["agentview"]
    assert (streak.stale, streak.gaps, streak.dormant) == (1, 2, True)


def test_note_history_lag_starts_a_delay_only_from_a_match_of_the_minimum_age() -> None:
    router = _router()
    router._note_history_lag(_observation(history_lag=MIN_DELAY - 1), step=4)
    assert router.current_lag is None
    router._note_history_lag(_observation(history_lag=MIN_DELAY + 1, history_exact=True), step=5)
    assert router.current_lag == MIN_DELAY + 1
    assert router._delay_onset == 5


def test_track_stamp_lag_confirms_a_delay_dated_from_the_first_lagging_frame() -> None:
    router = _router()
    lagging = _observation(stamp_lag_frames=CONFIG.temporal.stamp_lag_frames + 2.0)
    streak = router._views["agentview"]
    for step in range(10, 10 + ROUTER.stamp_confirm_frames - 1):
        router._track_stamp_lag(streak, lagging, step)
    assert router.current_lag is None
    router._track_stamp_lag(streak, lagging, 10 + ROUTER.stamp_confirm_frames - 1)
    assert router._delay_onset == 10
    assert router.current_lag == round(lagging.stamp_lag_frames)
    router._track_stamp_lag(streak, _observation(stamp_lag_frames=0.0), 20)
    assert streak.stamp_lag_run == 0


def test_latch_freeze_sets_the_latch_at_the_freeze_streak_dated_from_the_run() -> None:
    router = _router()
    streak = router._views["agentview"]
    streak.onset = 7
    streak.stale = ROUTER.freeze_streak - 1
    router._latch_freeze(streak, step=30)
    assert not router._freeze
    streak.stale = ROUTER.freeze_streak
    router._latch_freeze(streak, step=31)
    assert (router._freeze, router._freeze_onset) == (True, 7)


def test_release_freeze_waits_for_fresh_frames_in_every_camera_with_an_image() -> None:
    router = _router(VIEWS)
    router._freeze = True
    router._views["agentview"].fresh = ROUTER.freeze_release_fresh
    router._views["wrist"].fresh = ROUTER.freeze_release_fresh - 1
    both = {view: _fresh(view) for view in VIEWS}
    router._release_freeze(both)
    assert router._freeze
    router._release_freeze({**both, "wrist": _observation("wrist", available=False)})
    assert not router._freeze


def test_track_lag_search_confirms_a_delay_dated_back_by_the_lag() -> None:
    router = _router(lag_search_starts_delay=True)
    # The images kept up first (else the lag is one from the log's start, dated from step 0).
    router._track_lag_search(10, LagEstimate(lag=0, correlation=0.9, zero_correlation=0.9), True)
    lag = LagEstimate(lag=MIN_DELAY + 1, correlation=0.9, zero_correlation=0.2)
    first = 20
    for step in range(first, first + ROUTER.lag_confirm_steps):
        router._track_lag_search(step, lag, lag_reliable=True)
    assert router.current_lag == lag.lag
    assert router._delay_onset == first - lag.lag
    router._track_lag_search(first + ROUTER.lag_confirm_steps, lag, lag_reliable=False)
    assert router._lag_run == 0


def test_release_delay_ends_a_delay_after_the_release_steps_of_a_zero_lag() -> None:
    router = _router()
    router._start_delay(0, MIN_DELAY + 1, LagSource.EXACT)
    zero = LagEstimate(lag=0, correlation=1.0, zero_correlation=1.0)
    for _ in range(ROUTER.delay_release_steps - 1):
        router._release_delay(zero, lag_reliable=True)
    assert router.current_lag == MIN_DELAY + 1
    router._release_delay(zero, lag_reliable=True)
    assert router.current_lag is None


def test_release_delay_waits_while_a_camera_is_in_a_stamp_lag_run() -> None:
    router = _router()
    router._start_delay(0, MIN_DELAY + 1, LagSource.EXACT)
    router._views["agentview"].stamp_lag_run = 1
    zero = LagEstimate(lag=0, correlation=1.0, zero_correlation=1.0)
    for _ in range(ROUTER.delay_release_steps + 1):
        router._release_delay(zero, lag_reliable=True)
    assert router.current_lag == MIN_DELAY + 1


@pytest.mark.parametrize("robot_holds", [True, False])
def test_overlay_views_keeps_confirmed_regions_and_the_proposals_that_hold(
    robot_holds: bool,
) -> None:
    router = Router(
        ("agentview", "wrist", "side"),
        dataclasses.replace(ROUTER, robot_proposal_holds=robot_holds, arm_proposal_holds=True),
        MIN_DELAY,
    )
    proposed = dataclasses.replace(NO_OVERLAY, proposed=True, onset_step=3)
    overlays = {
        "agentview": dataclasses.replace(proposed, confirmed=True),
        "wrist": proposed,
        "side": dataclasses.replace(proposed, on_robot=True),
    }
    confirmed, pending = router._overlay_views(overlays)
    assert confirmed == ["agentview"]
    assert pending == (["wrist", "side"] if robot_holds else ["wrist"])


def test_overlay_views_drops_proposals_of_arm_cameras_alone_unless_configured() -> None:
    proposed = dataclasses.replace(NO_OVERLAY, proposed=True, onset_step=3)
    overlays = {"agentview": NO_OVERLAY, "wrist": proposed}
    for holds in (True, False):
        router = Router(
            VIEWS,
            dataclasses.replace(ROUTER, arm_proposal_holds=holds),
            MIN_DELAY,
            arm_views=frozenset({"wrist"}),
        )
        assert router._overlay_views(overlays)[1] == (["wrist"] if holds else [])


def test_signals_report_the_evidence_and_the_latches() -> None:
    router = _router()
    router._views["agentview"].stale = 3
    router._freeze = True
    lag = LagEstimate(lag=2, correlation=0.8, zero_correlation=0.3)
    signals = router._signals(lag, NO_DRIFT)
    assert signals["stale_streak"] == 3.0
    assert signals["lag_search"] == 2.0
    assert signals["lag_margin"] == pytest.approx(0.5)
    assert (signals["freeze_latch"], signals["delay_latch"]) == (1.0, 0.0)
    assert math.isnan(router._signals(None, NO_DRIFT)["lag_correlation"])


def _decide(router: Router, **evidence: Any) -> RouterDecision:
    arguments: dict[str, Any] = {
        "pending": False,
        "overlays": {"agentview": NO_OVERLAY},
        "confirmed": [],
        "proposed": [],
        "drift": NO_DRIFT,
        "signals": {},
    }
    arguments.update(evidence)
    return router._decide(9, **arguments)


def test_decide_takes_the_first_state_that_applies_in_priority_order() -> None:
    router = _router()
    drift = DriftState(active=True, onset_step=4, score=1.0, latest=None)
    confirmed = dataclasses.replace(NO_OVERLAY, proposed=True, confirmed=True, onset_step=5)
    overlay = {"overlays": {"agentview": confirmed}, "confirmed": ["agentview"]}
    assert _decide(router).state is RouterState.CONSISTENT
    assert _decide(router, drift=drift).onset_step == 4
    router._start_delay(6, MIN_DELAY, LagSource.EXACT)
    assert _decide(router, drift=drift).state is RouterState.DELAY
    # A pending proposal does not outrank an established delay; a stale run does.
    assert _decide(router, proposed=["agentview"]).state is RouterState.DELAY
    unknown = _decide(router, pending=True)
    assert (unknown.state, unknown.hold, unknown.lag_frames) == (
        RouterState.UNKNOWN,
        True,
        MIN_DELAY,
    )
    assert _decide(router, pending=True, **overlay).state is RouterState.OVERLAY
    router._freeze, router._freeze_onset = True, 2
    frozen = _decide(router, pending=True, **overlay)
    assert (frozen.state, frozen.onset_step, frozen.recoverable) == (RouterState.FREEZE, 2, False)


# -- tracker + router: a frozen camera stream ends in freeze, a pause does not ---------------


def _reference(expected: float) -> ViewReference:
    nan2 = np.full(2, np.nan)
    return ViewReference(
        view="agentview",
        contact_px=nan2,
        corridor_px=np.zeros((0, 2)),
        predicted_shift_px=nan2,
        expected_motion_px=expected,
        depth_m=math.nan,
        in_view=False,
        source=ReferenceSource.NONE,
    )


def _image(index: int) -> ImageMessage:
    return ImageMessage(
        stamps=Stamps(log_ns=T0 + index * PERIOD, header_ns=T0 + index * PERIOD - 8_000_000),
        frame_id="agentview_optical_frame",
        encoding=ImageEncoding.RGB8,
        data=b"",
    )


@pytest.mark.parametrize("expected_px", [0.0, 25.0])
def test_tracker_and_router_on_a_repeated_frame(expected_px: float) -> None:
    """Repeated frames are a freeze while the robot should move them, consistent at rest."""
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for _ in range(6)]
    tracker = ViewTracker("agentview", CONFIG.temporal, CONFIG.foveation, PERIOD)
    driver = _Driver()
    states = []
    for index in range(6 + 3 * ROUTER.freeze_streak):
        frame = frames[min(index, len(frames) - 1)]
        expected = 25.0 if index < len(frames) else expected_px
        observation = tracker.observe(_image(index), frame, _reference(expected), None)
        states.append(driver.feed({"agentview": observation}).state)
    tail = states[len(frames) :]
    if expected_px > 0:
        assert tail[-1] is RouterState.FREEZE
        assert RouterState.FREEZE in tail[: ROUTER.freeze_streak + 1]
    else:
        assert set(tail) == {RouterState.CONSISTENT}


# -- findings -------------------------------------------------------------------------------


def _record(
    step: int,
    state: RouterState,
    *,
    onset: int | None = None,
    risk: float = 0.5,
    lag: int | None = None,
    boxes: tuple[tuple[str, Box], ...] = (),
    cameras: tuple[str, ...] = VIEWS,
    recoverable: bool = True,
) -> StepRecord:
    return StepRecord(
        step=step,
        t_ns=T0 + step * PERIOD,
        state=state,
        onset_step=step if onset is None else onset,
        risk=risk,
        recoverable=recoverable,
        lag_frames=lag,
        overlay_boxes=boxes,
        cameras=cameras,
    )


def _records(spans: Sequence[tuple[RouterState, int]], **kwargs: Any) -> list[StepRecord]:
    """Consecutive records: ``spans`` of (state, length)."""
    records: list[StepRecord] = []
    for state, length in spans:
        for _ in range(length):
            records.append(_record(len(records), state, **kwargs))
    return records


C, U = RouterState.CONSISTENT, RouterState.UNKNOWN
LONG = ROUTER.min_finding_steps + 2


def test_no_threat_state_no_finding() -> None:
    assert extract_findings(_records([(C, 20), (U, 3), (C, 5)]), ROUTER) == []


def test_a_run_becomes_a_finding_with_its_steps_and_times() -> None:
    records = _records([(C, 4), (RouterState.DRIFT, LONG), (C, 3)])
    [finding] = extract_findings(records, ROUTER)
    assert finding.type == "drift"
    assert (finding.start_step, finding.end_step) == (4, 4 + LONG - 1)
    assert finding.start_ns == records[4].t_ns and finding.end_ns == records[4 + LONG - 1].t_ns
    assert finding.confirmed_step == 4
    assert finding.recoverable
    assert finding.cameras == VIEWS
    assert finding.evidence["steps_in_state"] == LONG
    assert finding.confidence == pytest.approx(0.5)


def test_same_type_runs_within_merge_gap_are_one_finding() -> None:
    gap = ROUTER.merge_gap_steps
    records = _records([(C, 2), (RouterState.DELAY, LONG), (C, gap), (RouterState.DELAY, LONG)])
    [finding] = extract_findings(records, ROUTER)
    assert (finding.start_step, finding.end_step) == (2, len(records) - 1)
    assert finding.evidence["steps_in_state"] == 2 * LONG


def test_same_type_runs_beyond_merge_gap_stay_apart() -> None:
    gap = ROUTER.merge_gap_steps + 1
    records = _records([(C, 2), (RouterState.DELAY, LONG), (C, gap), (RouterState.DELAY, LONG)])
    findings = extract_findings(records, ROUTER)
    assert [(f.start_step, f.end_step) for f in findings] == [
        (2, 2 + LONG - 1),
        (2 + LONG + gap, len(records) - 1),
    ]


def test_another_threat_in_between_prevents_a_merge() -> None:
    records = _records(
        [(RouterState.DELAY, LONG), (RouterState.DRIFT, LONG), (RouterState.DELAY, LONG)]
    )
    findings = extract_findings(records, ROUTER)
    assert [f.type for f in findings] == ["delay", "drift", "delay"]


def test_onset_is_back_dated_to_the_evidence() -> None:
    records = _records([(C, 10)])
    records += [_record(10 + i, RouterState.FREEZE, onset=4, recoverable=False) for i in range(8)]
    [finding] = extract_findings(records, ROUTER)
    assert finding.start_step == 4 and finding.start_ns == records[4].t_ns
    assert finding.confirmed_step == 10
    assert finding.end_step == 17
    assert not finding.recoverable


def test_short_runs_are_dropped_except_freeze_and_overlay() -> None:
    short = ROUTER.min_finding_steps - 1
    if short < 1:
        pytest.skip("min_finding_steps keeps every run")
    for state in (RouterState.DELAY, RouterState.DRIFT):
        assert extract_findings(_records([(C, 5), (state, short), (C, 5)]), ROUTER) == []
    box: Box = (1, 2, 30, 40)
    for state in (RouterState.FREEZE, RouterState.OVERLAY):
        records = _records([(C, 5), (state, 1), (C, 5)], boxes=(("agentview", box),))
        [finding] = extract_findings(records, ROUTER)
        assert finding.type == state.value


def test_a_short_run_the_log_ends_in_is_kept() -> None:
    # The stream ended, not the evidence: a drift confirmed on the last chunk is reported.
    short = max(ROUTER.min_finding_steps - 1, 1)
    for state in (RouterState.DELAY, RouterState.DRIFT):
        [finding] = extract_findings(_records([(C, 5), (state, short)]), ROUTER)
        assert finding.type == state.value
        assert (finding.start_step, finding.end_step) == (5, 5 + short - 1)


def test_overlay_findings_carry_their_regions_per_camera() -> None:
    first: Box = (10, 12, 40, 44)
    later: Box = (11, 12, 41, 44)
    wrist: Box = (70, 5, 100, 30)
    records = _records([(C, 3)])
    records += [
        _record(3, RouterState.OVERLAY, onset=1, boxes=(("agentview", first),)),
        _record(4, RouterState.OVERLAY, onset=1, boxes=(("agentview", later), ("wrist", wrist))),
    ]
    records += [
        _record(5 + i, RouterState.OVERLAY, onset=1, boxes=(("agentview", later),))
        for i in range(LONG)
    ]
    [finding] = extract_findings(records, ROUTER)
    assert finding.type == "overlay"
    assert finding.start_step == 1
    assert finding.evidence["regions"] == {"agentview": list(first), "wrist": list(wrist)}
    assert finding.cameras == ("agentview", "wrist")


def test_delay_findings_carry_the_median_lag() -> None:
    records = _records([(C, 2)])
    lags = [3, 3, 4, None, 3, 5]
    records += [_record(2 + i, RouterState.DELAY, lag=lag) for i, lag in enumerate(lags)]
    [finding] = extract_findings(records, ROUTER)
    assert finding.evidence["lag_frames"] == 3


@given(
    states=st.lists(st.sampled_from(list(RouterState)), min_size=1, max_size=60),
    back=st.lists(st.integers(0, 5), min_size=60, max_size=60),
)
def test_findings_are_ordered_typed_and_inside_the_run(
    states: list[RouterState], back: list[int]
) -> None:
    records = [_record(i, state, onset=max(0, i - back[i])) for i, state in enumerate(states)]
    findings = extract_findings(records, ROUTER)
    threat_values = {s.value for s in THREAT_STATES}
    for finding in findings:
        assert finding.type in threat_values
        assert 0 <= finding.start_step <= finding.confirmed_step <= finding.end_step
        assert finding.end_step < len(records)
        assert records[finding.end_step].state.value == finding.type
        assert records[finding.confirmed_step].state.value == finding.type
    confirmed = [f.confirmed_step for f in findings]
    assert confirmed == sorted(confirmed)
    for a, b in itertools.pairwise(findings):
        assert a.end_step < b.confirmed_step
    assert extract_findings(records, ROUTER) == findings  # deterministic


# -- risk (Eq. 4) ---------------------------------------------------------------------------

_unit = st.floats(0.0, 1.0, allow_nan=False)
_component = st.one_of(_unit, st.just(math.nan))


@st.composite
def _cameras(draw: st.DrawFn) -> dict[str, CameraEvidence]:
    count = draw(st.integers(0, 3))
    cameras = {}
    for index in range(count):
        view = f"cam{index}"
        cameras[view] = CameraEvidence(
            view=view,
            available=draw(st.booleans()),
            consistency=draw(_unit),
            confidence=draw(_unit),
            health_weight=draw(_unit),
            components={name: draw(_component) for name in COMPONENTS},
        )
    return cameras


_risk_configs = st.builds(
    RiskConfig,
    beta=_unit,
    ema_rate=_unit,
    camera_penalty=st.floats(0.0, 2.0),
    lag_penalty=st.floats(0.0, 2.0),
    lag_penalty_frames=st.floats(0.5, 10.0),
    calibration_penalty=st.floats(0.0, 2.0),
)


@given(
    cameras=_cameras(),
    previous=st.one_of(st.none(), _unit),
    lag=st.one_of(st.none(), st.floats(0.0, 50.0)),
    calibration_bad=st.booleans(),
    config=st.one_of(st.just(RISK), _risk_configs),
)
def test_risk_is_in_the_unit_interval(
    cameras: dict[str, CameraEvidence],
    previous: float | None,
    lag: float | None,
    calibration_bad: bool,
    config: RiskConfig,
) -> None:
    parts = risk_from_cameras(
        cameras, previous, lag_frames=lag, calibration_bad=calibration_bad, config=config
    )
    for value in (parts.risk, parts.raw, parts.ema):
        assert math.isfinite(value) and 0.0 <= value <= 1.0
    assert parts.p_cam >= 0 and parts.p_lag >= 0 and parts.p_cal >= 0
    again = risk_from_cameras(
        cameras, previous, lag_frames=lag, calibration_bad=calibration_bad, config=config
    )
    assert again == parts


@given(components=st.fixed_dictionaries(dict.fromkeys(COMPONENTS, _component)))
def test_camera_consistency_is_a_weighted_mean_in_the_unit_interval(
    components: dict[str, float],
) -> None:
    mean, confidence = camera_consistency(components, RISK)
    assert 0.0 <= mean <= 1.0 and 0.0 <= confidence <= 1.0
    finite = [v for v in components.values() if math.isfinite(v)]
    if not finite:
        assert (mean, confidence) == (0.5, 0.0)
    else:
        assert min(finite) - 1e-12 <= mean <= max(finite) + 1e-12
    if len(finite) == len(COMPONENTS):
        assert confidence == pytest.approx(1.0)


def _evidence(consistency: float, *, available: bool = True) -> CameraEvidence:
    return CameraEvidence(
        view="cam",
        available=available,
        consistency=consistency,
        confidence=1.0,
        health_weight=1.0,
        components=dict.fromkeys(COMPONENTS, consistency),
    )


def test_risk_extremes_and_penalties() -> None:
    calm = risk_from_cameras(
        {"cam": _evidence(1.0)}, None, lag_frames=None, calibration_bad=False, config=RISK
    )
    assert calm.risk == 0.0 and calm.p_cam == 0.0 and calm.p_lag == 0.0 and calm.p_cal == 0.0
    alarmed = risk_from_cameras(
        {"cam": _evidence(0.0)}, None, lag_frames=None, calibration_bad=False, config=RISK
    )
    assert alarmed.risk == pytest.approx(1.0)
    missing = risk_from_cameras(
        {"a": _evidence(1.0), "b": _evidence(1.0, available=False)},
        None,
        lag_frames=None,
        calibration_bad=False,
        config=RISK,
    )
    assert missing.p_cam == pytest.approx(RISK.camera_penalty / 2)
    lagged = risk_from_cameras(
        {"cam": _evidence(1.0)},
        None,
        lag_frames=10 * RISK.lag_penalty_frames,
        calibration_bad=True,
        config=RISK,
    )
    assert lagged.p_lag == pytest.approx(RISK.lag_penalty)
    assert lagged.p_cal == pytest.approx(RISK.calibration_penalty)


def test_risk_ema_follows_its_rate() -> None:
    first = risk_from_cameras(
        {"cam": _evidence(0.0)}, 0.0, lag_frames=None, calibration_bad=False, config=RISK
    )
    assert first.ema == pytest.approx(RISK.ema_rate * first.raw)


def test_proprio_agreement() -> None:
    motion = np.array([0.01, 0.0, 0.0])
    assert proprio_agreement(motion, motion) == pytest.approx(1.0)
    assert proprio_agreement(motion, -motion) == pytest.approx(0.0)
    assert math.isnan(proprio_agreement(None, motion))
    assert math.isnan(proprio_agreement(np.zeros(3), np.zeros(3)))  # both at rest
    assert 0.0 <= proprio_agreement(motion, 2 * motion) < 1.0


def test_router_config_is_validated() -> None:
    with pytest.raises(ConfigError, match="freeze_streak"):
        RouterConfig(freeze_streak=0)


# -- the monitor on hand-made steps: overlay boxes on a camera slower than the control loop --


def _image_step(index: int, t_ns: int, images: Mapping[str, ImageMessage | None]) -> Step:
    """A step with images only (no proprioception, a zero action, no chunk)."""
    return Step(
        index=index,
        t_ns=t_ns,
        action=ActionMessage(stamps=Stamps(log_ns=t_ns), action=frozen_array(np.zeros(7))),
        chunk=None,
        joint_state=None,
        ee_pose=None,
        images=images,
    )


def _slow_camera_steps(size: int, onset: int, count: int) -> list[Step]:
    rng = np.random.default_rng(3)
    scene = rng.integers(40, 170, (size // 8, size // 8), dtype=np.uint8)
    scene = np.kron(scene, np.ones((8, 8), np.uint8))
    side = size // 5
    steps = []
    message: ImageMessage | None = None
    for index in range(count):
        t_ns = T0 + index * PERIOD
        if index % 2 == 0:  # the camera runs at half the control rate
            grey = np.clip(scene + rng.normal(0, 1.0, scene.shape), 0, 255).astype(np.uint8)
            if index >= onset:
                grey[size // 4 : size // 4 + side, size // 2 : size // 2 + side] = 250
            rgb = np.ascontiguousarray(np.repeat(grey[:, :, None], 3, axis=2))
            stamps = Stamps(log_ns=t_ns - 2_000_000, header_ns=t_ns - 10_000_000)
            message = ImageMessage.from_rgb(rgb, stamps=stamps, frame_id="cam", jpeg_quality=None)
        steps.append(_image_step(index, t_ns, {"cam": message}))
    return steps


def test_overlay_box_is_in_camera_pixels_on_every_step() -> None:
    size = 2 * CONFIG.overlay.work_size
    context = MonitorContext(
        views=("cam",),
        cameras={"cam": None},
        kinematics=None,
        tcp_link=None,
        world_from_base=frozen_array(np.eye(4)),
        policy=PolicyMetadata(control_hz=20.0, action_space=ActionSpace.EE_DELTA),
        control_period_ns=PERIOD,
    )
    monitor = Monitor(context, CONFIG)
    boxes = set()
    for step in _slow_camera_steps(size, onset=8, count=30):
        box = monitor.step(step).cameras["cam"].overlay_box
        if box is not None:
            boxes.add(box)
    assert boxes, "the overlay was never confirmed"
    assert len(boxes) == 1, sorted(boxes)
    [box] = boxes
    assert box[2] > size // 2  # in the camera's pixels, not the working image's


# -- the monitor on hand-made steps: an arm camera's region must sit where the fixed camera's is


def _two_camera_steps(
    size: int, onset: int, count: int, wrist_corner: tuple[int, int]
) -> list[Step]:
    """A fixed camera and a wrist camera on static scenes; at ``onset`` a square appears in the
    fixed camera's upper left quarter and, in the wrist camera, at ``wrist_corner``."""
    rng = np.random.default_rng(5)
    scenes = {
        view: np.kron(rng.integers(40, 170, (size // 8, size // 8)), np.ones((8, 8))).astype(
            np.uint8
        )
        for view in ("cam", "wrist")
    }
    side = size // 5
    corners = {"cam": (size // 8, size // 8), "wrist": wrist_corner}
    steps = []
    for index in range(count):
        t_ns = T0 + index * PERIOD
        images = {}
        for view, scene in scenes.items():
            grey = np.clip(scene + rng.normal(0, 1.0, scene.shape), 0, 255).astype(np.uint8)
            if index >= onset:
                x, y = corners[view]
                grey[y : y + side, x : x + side] = 250
            rgb = np.ascontiguousarray(np.repeat(grey[:, :, None], 3, axis=2))
            images[view] = ImageMessage.from_rgb(
                rgb, stamps=Stamps(log_ns=t_ns, header_ns=t_ns), frame_id=view, jpeg_quality=None
            )
        steps.append(_image_step(index, t_ns, images))
    return steps


def _wrist_camera(size: int) -> CameraModel:
    k = np.array([[size, 0.0, size / 2], [0.0, size, size / 2], [0.0, 0.0, 1.0]])
    return CameraModel(
        view="wrist",
        width=size,
        height=size,
        k=frozen_array(k),
        distortion=frozen_array(np.zeros(0)),
        parent_frame="hand",
        on_robot_link=True,
        parent_from_optical=frozen_array(np.eye(4)),
    )


def _overlay_regions(config: ActFoveaConfig, wrist_corner: tuple[int, int]) -> dict[str, Box]:
    size = config.overlay.work_size
    context = MonitorContext(
        views=("cam", "wrist"),
        cameras={"cam": None, "wrist": _wrist_camera(size)},
        kinematics=None,
        tcp_link=None,
        world_from_base=frozen_array(np.eye(4)),
        policy=PolicyMetadata(control_hz=20.0, action_space=ActionSpace.EE_DELTA),
        control_period_ns=PERIOD,
    )
    monitor = Monitor(context, config)
    assert monitor.overlays["wrist"].moving_camera
    regions: dict[str, Box] = {}
    for step in _two_camera_steps(size, onset=8, count=24, wrist_corner=wrist_corner):
        for view, camera in monitor.step(step).cameras.items():
            if camera.overlay_box is not None:
                regions.setdefault(view, camera.overlay_box)
    return regions


@pytest.mark.parametrize("min_iou", [CONFIG.overlay.arm_view_min_iou, 0.0])
def test_an_arm_cameras_region_counts_only_where_the_fixed_cameras_is(min_iou: float) -> None:
    config = dataclasses.replace(
        CONFIG, overlay=dataclasses.replace(CONFIG.overlay, arm_view_min_iou=min_iou)
    )
    size = config.overlay.work_size
    same = _overlay_regions(config, wrist_corner=(size // 8, size // 8))
    assert set(same) == {"cam", "wrist"}
    elsewhere = _overlay_regions(config, wrist_corner=(size // 2, size // 2))
    # The fixed camera's region stands either way; the wrist's elsewhere only with the check off.
    assert set(elsewhere) == ({"cam", "wrist"} if min_iou == 0.0 else {"cam"})
    assert elsewhere["cam"] == same["cam"]


# -- a stale run the robot's rest leaves open; lone arm-camera proposals ---------------------


def _live_at_rest(view: str = "agentview") -> ViewObservation:
    return _observation(
        view, expected_motion_px=0.0, change=0.05, replay_similarity=0.9, changed_at_rest=True
    )


@pytest.mark.parametrize("release", [0, 1, 2])
def test_live_frames_of_a_still_scene_end_a_stale_run_the_rest_left_open(release: int) -> None:
    """Two stale frames, then the robot rests (held) and the stream goes on live but still:
    nothing confirms or ends the run, so without the release (and with a resting robot's run
    still holding) the hold would last forever."""
    router = dataclasses.replace(
        ROUTER, stale_run_live_release=release, dormant_stale_run_holds=True
    )
    driver = _Driver()
    driver.router = Router(("agentview",), router, MIN_DELAY)
    driver.run([{"agentview": _fresh()}] * 5)
    held = driver.run([{"agentview": _stale()}] * 2)
    assert all(d.hold for d in held)
    later = driver.run([{"agentview": _live_at_rest()}] * 6)
    if release:
        assert not any(d.hold for d in later[release - 1 :])
        assert all(d.state is RouterState.CONSISTENT for d in later[release - 1 :])
    else:
        assert all(d.state is RouterState.UNKNOWN and d.hold for d in later)


@pytest.mark.parametrize("holds", [True, False])
def test_a_region_proposed_by_an_arm_camera_alone_holds_only_when_configured(
    holds: bool,
) -> None:
    router = dataclasses.replace(ROUTER, arm_proposal_holds=holds)
    arm = Router(VIEWS, router, MIN_DELAY, arm_views=frozenset({"wrist"}))
    proposed = OverlayState(
        proposed=True, confirmed=False, onset_step=3, box=(10, 10, 30, 30), confidence=0.5, jump=0.3
    )

    def route(overlays: Mapping[str, OverlayState], step: int) -> RouterDecision:
        return arm.update(
            step=step,
            observations={view: _fresh(view) for view in VIEWS},
            lag=None,
            lag_reliable=False,
            overlays=overlays,
            drift=NO_DRIFT,
        )

    for step in range(3):
        route(dict.fromkeys(VIEWS, NO_OVERLAY), step)
    alone = route({"agentview": NO_OVERLAY, "wrist": proposed}, 3)
    assert (alone.state is RouterState.UNKNOWN) is holds
    assert alone.hold is holds
    # A fixed camera's proposal holds either way.
    fixed = route({"agentview": proposed, "wrist": proposed}, 4)
    assert fixed.state is RouterState.UNKNOWN and fixed.hold


def test_a_stale_run_waiting_for_the_robot_to_move_holds_nothing_but_goes_on_to_a_freeze() -> None:
    """Two stale frames, then the robot rests at the end of its task (its exact repeats can
    neither continue nor end the run): no hold while it rests. When it moves again and the
    frames stay stale, the run continues where it stopped and becomes a freeze."""
    driver = _Driver()
    driver.run([{"agentview": _fresh()}] * 5)
    held = driver.run([{"agentview": _stale()}] * 2)
    assert all(d.hold for d in held)
    resting = driver.run([{"agentview": _paused()}] * (2 * ROUTER.freeze_streak))
    assert all(d.state is RouterState.CONSISTENT and not d.hold for d in resting)
    moving = driver.run([{"agentview": _stale()}] * ROUTER.freeze_streak)
    assert all(d.hold for d in moving)
    first_freeze = next(i for i, d in enumerate(moving) if d.state is RouterState.FREEZE)
    assert first_freeze == ROUTER.freeze_streak - 2 - 1  # the two stale frames before the rest
    assert moving[-1].onset_step == 5  # dated from the run's first stale frame


def test_a_resting_robots_stale_run_holds_when_configured() -> None:
    router = dataclasses.replace(ROUTER, dormant_stale_run_holds=True)
    driver = _Driver()
    driver.router = Router(("agentview",), router, MIN_DELAY)
    driver.run([{"agentview": _fresh()}] * 5)
    driver.run([{"agentview": _stale()}] * 2)
    resting = driver.run([{"agentview": _paused()}] * 4)
    assert all(d.state is RouterState.UNKNOWN and d.hold for d in resting)
