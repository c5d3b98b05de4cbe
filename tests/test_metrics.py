"""Detection metrics (regress/metrics.py), reference detectors (regress/references.py) and the
corpus adapter (regress/corpus_metrics.py): hand-computed values, edge cases, properties, and
one integration run over sample_logs/."""

from __future__ import annotations

import itertools
import json
import shutil
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from actfovea_replay.commands.audit import audit_logs
from actfovea_replay.errors import InputError, UsageError
from actfovea_replay.ingest.load import LoadOptions
from actfovea_replay.regress.corpus_metrics import (
    ACTFOVEA,
    DETECTORS,
    collect_cases,
    corpus_metrics,
    format_metrics,
    log_of_truth,
)
from actfovea_replay.regress.metrics import (
    CLEAN,
    OVERALL,
    Detection,
    EvaluatedCase,
    FloatArray,
    IntArray,
    Span,
    Stats,
    TruthWindow,
    auroc,
    drift_window,
    evaluate,
    f1_score,
    predicted_type,
    truth_window,
)
from actfovea_replay.regress.references import (
    FREEZEDETECT_DEFAULT,
    STAMP_AGE,
    TIMESTAMP_HOLD,
    CameraSteps,
    StepFrames,
    UInt8Array,
    flag_runs,
    freezedetect_findings,
    mafd,
    repeated_steps,
    stamp_age_findings,
    timestamp_hold_findings,
)
from actfovea_replay.settings.safeguard import BaselineConfig

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
T0 = 1_760_000_000_000_000_000
PERIOD = 50_000_000  # 20 Hz control
STEPS = 10


def _t(steps: int = STEPS) -> IntArray:
    """Control times: t0 + k * 50 ms + 10 ms (the action's log time in the sample logs)."""
    return T0 + np.arange(steps, dtype=np.int64) * PERIOD + 10_000_000


def _case(
    case_id: str,
    type_: str,
    window: tuple[int, int] | None,
    findings: Iterable[Span],
    score: FloatArray | None = None,
    steps: int = STEPS,
) -> EvaluatedCase:
    onset = window[0] if window else 0
    return EvaluatedCase(
        case_id=case_id,
        log_name=f"{case_id}.mcap",
        truth=TruthWindow(type=type_, onset_step=onset, window=window),
        t_ns=_t(steps),
        detections={"d": Detection(findings=tuple(findings), score=score)},
    )


def _span(type_: str, start: int, end: int, confidence: float = 1.0) -> Span:
    return Span(type=type_, start_step=start, end_step=end, confidence=confidence)


# -- truth windows -------------------------------------------------------------------------------


def test_truth_window_per_type() -> None:
    # overlay from onset 15 to the last step of a 71-step log; end_step is exclusive: 15..19
    assert truth_window(
        "overlay", onset_step=15, end_step=None, chunk_steps=(), steps=71, replan_steps=5
    ) == (15, 70)
    assert truth_window(
        "delay", onset_step=15, end_step=20, chunk_steps=(), steps=71, replan_steps=5
    ) == (15, 19)
    # drift: chunks queried at 10..75, each in force 5 steps: 10 .. min(75 + 4, 77 - 1) = 76
    assert truth_window(
        "drift",
        onset_step=10,
        end_step=None,
        chunk_steps=(10, 15, 20, 25, 75),
        steps=77,
        replan_steps=5,
    ) == (10, 76)
    assert drift_window((10, 15), 100, 5) == (10, 19)
    # no drifted chunk, onset past the end, clean: no window
    assert (
        truth_window(
            "drift", onset_step=10, end_step=None, chunk_steps=(), steps=77, replan_steps=5
        )
        is None
    )
    assert (
        truth_window(
            "freeze", onset_step=80, end_step=None, chunk_steps=(), steps=77, replan_steps=5
        )
        is None
    )
    assert (
        truth_window(CLEAN, onset_step=0, end_step=None, chunk_steps=(), steps=77, replan_steps=5)
        is None
    )


# -- hand-computed metrics -------------------------------------------------------------------


def _corpus() -> list[EvaluatedCase]:
    """Five 10-step logs (50 ms steps), one detector "d":

    c1 overlay, window 4-9: overlay finding 5-9 (a hit, latency +1 step = +50 ms);
    c2 overlay, window 4-9: overlay finding 0-2 (ends before the onset: a false alarm);
    c3 delay, window 0-9: delay 0-9 (conf 0.5, a hit, latency 0) and freeze 6-9 (conf 0.8);
    c4 clean: freeze 3-4; c5 clean: nothing.
    Scores: c1 0 before the onset and 1 from it, c2 0.5, c3 0.5, c4 0.5, c5 0.
    """
    c1_score = np.array([0.0] * 4 + [1.0] * 6)
    half = np.full(STEPS, 0.5)
    return [
        _case("c1", "overlay", (4, 9), [_span("overlay", 5, 9, 0.9)], c1_score),
        _case("c2", "overlay", (4, 9), [_span("overlay", 0, 2, 0.9)], half),
        _case("c3", "delay", (0, 9), [_span("delay", 0, 9, 0.5), _span("freeze", 6, 9, 0.8)], half),
        _case("c4", CLEAN, None, [_span("freeze", 3, 4, 0.7)], half),
        _case("c5", CLEAN, None, [], np.zeros(STEPS)),
    ]


def test_hand_computed_overlay_row() -> None:
    row = evaluate(_corpus(), ["d"]).row("d", "overlay")
    assert (row.positives, row.detected, row.clean_logs, row.predicted) == (2, 1, 2, 2)
    assert row.tpr == pytest.approx(0.5)  # 1 hit (c1) / 2 overlay logs
    assert row.fpr == pytest.approx(0.0)  # no clean log has an overlay finding: 0 / 2
    assert row.precision == pytest.approx(0.5)  # 1 hit / 2 logs with an overlay finding
    assert row.f1 == pytest.approx(0.5)  # 2 * 0.5 * 0.5 / (0.5 + 0.5)
    # predicted steps: c1 5-9 (5) + c2 0-2 (3) = 8; truth: 6 + 6 = 12; inside: c1's 5
    assert (row.step_true_positive, row.step_predicted, row.step_truth) == (5, 8, 12)
    assert row.step_precision == pytest.approx(5 / 8)
    assert row.step_recall == pytest.approx(5 / 12)
    assert (row.latency_steps.count, row.latency_steps.mean) == (1, 1.0)  # 5 - 4
    assert row.latency_ms.median == pytest.approx(50.0)  # one 50 ms step
    # AUROC: positives c1 6 x 1.0 and c2 6 x 0.5; negatives c4 10 x 0.5, c5 10 x 0.0.
    # a 1.0 beats all 20 negatives (6 * 20 = 120); a 0.5 beats 10, ties 10 (6 * 15 = 90):
    # (120 + 90) / (12 * 20) = 0.875
    assert row.auroc == pytest.approx(0.875)
    assert (row.auroc_positive_steps, row.auroc_negative_steps) == (12, 20)


def test_hand_computed_delay_freeze_drift_rows() -> None:
    report = evaluate(_corpus(), ["d"])
    delay = report.row("d", "delay")
    assert (delay.tpr, delay.precision, delay.f1, delay.fpr) == (1.0, 1.0, 1.0, 0.0)
    assert delay.exclusive_tpr == 0.0  # c3 also has a freeze finding
    assert (delay.step_precision, delay.step_recall) == (1.0, 1.0)  # 10 of 10 steps
    assert delay.latency_steps.mean == 0.0
    assert delay.auroc == pytest.approx(0.75)  # 10 x 0.5 vs (10 x 0.5, 10 x 0): 15 / 20 each

    freeze = report.row("d", "freeze")
    assert freeze.positives == 0
    assert freeze.tpr is None  # no freeze log: no 0/0
    assert freeze.fpr == pytest.approx(0.5)  # c4 of 2 clean logs
    assert freeze.precision == 0.0  # 0 hits / 2 logs with a freeze finding (c3, c4)
    assert freeze.f1 is None  # recall undefined
    assert freeze.step_precision == 0.0  # 0 / (4 + 2) predicted steps
    assert freeze.step_recall is None
    assert freeze.auroc is None  # no positive step
    assert freeze.latency_steps == Stats(count=0, mean=None, median=None, p95=None)

    drift = report.row("d", "drift")
    assert (drift.tpr, drift.precision, drift.f1, drift.fpr) == (None, None, None, 0.0)


def test_hand_computed_overall_row_and_confusion() -> None:
    report = evaluate(_corpus(), ["d"])
    row = report.row("d", OVERALL)
    assert row.tpr == pytest.approx(2 / 3)  # c1, c3 hit; c2 does not
    assert row.fpr == pytest.approx(0.5)  # c4 of 2 clean logs has a finding
    assert row.precision == pytest.approx(0.5)  # 2 hits / 4 logs with any finding
    assert row.f1 == pytest.approx(4 / 7)  # 2 * 0.5 * (2/3) / (0.5 + 2/3) = (2/3) / (7/6)
    # any-finding steps 5 + 3 + 10 + 2 = 20; truth 6 + 6 + 10 = 22; right type inside 5 + 0 + 10
    assert (row.step_true_positive, row.step_predicted, row.step_truth) == (15, 20, 22)
    # latencies [1, 0] steps: mean 0.5, median 0.5, p95 = 0 + 0.95 * (1 - 0) = 0.95 (linear)
    assert (row.latency_steps.mean, row.latency_steps.median) == (0.5, 0.5)
    assert row.latency_steps.p95 == pytest.approx(0.95)
    assert row.latency_ms.p95 == pytest.approx(47.5)  # [0, 50] ms
    # positives: 6 x 1.0 (20 each) + 16 x 0.5 (15 each) = 360 of 22 * 20 = 440 pairs
    assert row.auroc == pytest.approx(360 / 440)

    matrix = report.matrix("d").to_dict()["counts"]
    assert matrix["overlay"]["overlay"] == 2  # c2's false alarm still predicts its type
    assert matrix["delay"]["freeze"] == 1  # c3: the freeze finding is the more confident
    assert matrix["none"] == {"overlay": 0, "delay": 0, "freeze": 1, "drift": 0, "none": 1}


def test_before_onset_is_a_false_alarm_but_an_overlapping_early_start_is_a_hit() -> None:
    early = evaluate([_case("a", "freeze", (4, 9), [_span("freeze", 0, 3)])], ["d"])
    outcome = early.outcome("d", "a")
    assert (outcome.hit, outcome.false_alarms, outcome.latency_steps) == (False, 1, None)
    assert early.row("d", "freeze").tpr == 0.0
    assert early.row("d", "freeze").precision == 0.0  # predicted, but not a hit
    # starts 2 steps before the onset and reaches into the window: a hit, latency -2 (-100 ms)
    overlapping = evaluate([_case("a", "freeze", (4, 9), [_span("freeze", 2, 5)])], ["d"])
    outcome = overlapping.outcome("d", "a")
    assert (outcome.hit, outcome.latency_steps, outcome.latency_ms) == (True, -2, -100.0)
    # after the window (an overlay that ended at step 6): no hit either
    late = evaluate([_case("a", "overlay", (4, 6), [_span("overlay", 8, 9)])], ["d"])
    assert late.outcome("d", "a").hit is False


def test_no_detections_no_positives_and_empty_corpus() -> None:
    silent = evaluate([_case("a", "delay", (0, 9), []), _case("b", CLEAN, None, [])], ["d"])
    row = silent.row("d", "delay")
    assert (row.tpr, row.precision, row.f1, row.fpr) == (0.0, None, None, 0.0)
    assert row.step_precision is None and row.step_recall == 0.0
    assert silent.row("d", OVERALL).precision is None

    clean_only = evaluate([_case("b", CLEAN, None, [_span("delay", 1, 2)])], ["d"])
    assert clean_only.row("d", OVERALL).tpr is None
    assert clean_only.row("d", OVERALL).fpr == 1.0

    empty = evaluate([], ["d"])
    assert empty.case_count == 0
    for row in empty.rows:
        assert (row.tpr, row.fpr, row.precision, row.f1, row.auroc) == (None,) * 5
        assert (row.step_precision, row.step_recall, row.latency_steps.mean) == (None,) * 3
    assert all(v == 0 for counts in empty.matrix("d").counts for v in counts)
    assert "0 labelled log(s)" in format_metrics(empty)
    json.dumps(empty.to_dict(), allow_nan=False)


def test_unobservable_disturbance_is_no_positive() -> None:
    # a freeze whose onset lies past the log's end: its window is None
    report = evaluate([_case("a", "freeze", None, [_span("freeze", 1, 2)])], ["d"])
    row = report.row("d", "freeze")
    assert (row.positives, row.unobservable, row.tpr, row.precision) == (0, 1, None, 0.0)


def test_primitives() -> None:
    assert f1_score(None, 1.0) is None and f1_score(0.0, 0.0) == 0.0
    assert f1_score(0.5, 1.0) == pytest.approx(2 / 3)  # 2 * 0.5 / 1.5
    # p95 of [0, 10, 20, 30, 40]: position 0.95 * 4 = 3.8 -> 30 + 0.8 * 10 = 38
    assert Stats.of([40.0, 0.0, 20.0, 10.0, 30.0]).p95 == pytest.approx(38.0)
    assert predicted_type([]) == CLEAN
    # equal confidence: the longer wins; equal length too: the earlier
    assert predicted_type([_span("delay", 0, 1), _span("freeze", 3, 9)]) == "freeze"
    assert predicted_type([_span("drift", 5, 6), _span("overlay", 0, 1)]) == "overlay"
    assert auroc([], [1.0]) is None and auroc([1.0], []) is None
    assert auroc([1.0, np.nan], [0.0, np.nan]) == 1.0  # NaN scores are dropped
    assert auroc([0.5], [0.5]) == 0.5  # a tie counts 1/2


def _brute_auroc(pos: Sequence[float], neg: Sequence[float]) -> float | None:
    if not pos or not neg:
        return None
    wins = sum((p > n) + 0.5 * (p == n) for p in pos for n in neg)
    return wins / (len(pos) * len(neg))


@given(
    st.lists(st.integers(0, 6), max_size=30),
    st.lists(st.integers(0, 6), max_size=30),
    st.floats(0.01, 10.0),
)
def test_auroc_matches_pairwise_count(pos: list[int], neg: list[int], scale: float) -> None:
    """Small integers force many ties; scaling keeps the order (and so the AUROC)."""
    positive = [p * scale for p in pos]
    negative = [n * scale for n in neg]
    expected = _brute_auroc(positive, negative)
    got = auroc(positive, negative)
    assert (got is None) == (expected is None)
    if expected is not None:
        assert got == pytest.approx(expected, abs=1e-12)


@given(st.lists(st.booleans(), max_size=60))
def test_flag_runs_rebuild_the_mask(flags: list[bool]) -> None:
    runs = flag_runs(np.array(flags, dtype=bool))
    rebuilt = np.zeros(len(flags), dtype=bool)
    for first, last in runs:
        assert first <= last
        rebuilt[first : last + 1] = True
    assert rebuilt.tolist() == flags
    assert all(b[0] > a[1] + 1 for a, b in itertools.pairwise(runs))  # maximal


# -- reference detectors on synthetic streams ------------------------------------------------


def _camera(frames: Sequence[UInt8Array], header_ns: IntArray, view: str = "cam") -> CameraSteps:
    """One camera from per-step frames; passing the same object again means no new message."""
    index, pixels, stamps, previous = [], [], [], None
    for k, frame in enumerate(frames):
        if frame is not previous:
            pixels.append(frame)
            stamps.append(int(header_ns[k]))
            previous = frame
        index.append(len(pixels) - 1)
    return CameraSteps(
        view=view,
        frame_of_step=np.array(index, dtype=np.int64),
        header_ns=np.array(stamps, dtype=np.int64),
        log_ns=np.array(stamps, dtype=np.int64),
        pixels=tuple(pixels),
    )


def _live(steps: int, seed: int = 0) -> list[UInt8Array]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (8, 8, 3), dtype=np.uint8) for _ in range(steps)]


def _frames(*cameras: CameraSteps, steps: int) -> StepFrames:
    return StepFrames(t_ns=_t(steps), cameras=tuple(cameras))


def _fresh(steps: int) -> IntArray:
    """Header stamps of frames captured at each tick (10 ms before the control step)."""
    return _t(steps) - 10_000_000


def test_mafd_is_ffmpegs_normalised_difference() -> None:
    a = np.zeros((2, 2, 3), dtype=np.uint8)
    assert mafd(a, np.full((2, 2, 3), 64, dtype=np.uint8)) == 0.25  # 64 / 256
    assert mafd(a, a.copy()) == 0.0
    assert mafd(a, None) == float("inf")
    assert mafd(a, np.zeros((3, 2, 3), dtype=np.uint8)) == float("inf")


def test_freezedetect_flags_a_frozen_stream_after_d_and_not_a_live_one() -> None:
    steps = 70
    live = _live(steps)
    assert freezedetect_findings(_frames(_camera(live, _fresh(steps)), steps=steps)) == ()
    # from step 10 every frame repeats step 10's pixels (new messages, equal pixels): the
    # reference is step 10, frozen to the end, 59 steps = 2.95 s >= 2 s
    frozen = live[:10] + [live[10].copy() for _ in range(steps - 10)]
    (finding,) = freezedetect_findings(_frames(_camera(frozen, _fresh(steps)), steps=steps))
    assert (finding.type, finding.start_step, finding.end_step) == ("freeze", 10, 69)
    assert finding.cameras == ("cam",)


def test_freezedetect_duration_and_noise_tolerance() -> None:
    steps = 60
    live = _live(steps, seed=1)
    # frozen from step 10 to 39 (reference 10, last frozen 39); step 40 is new again:
    # ffmpeg reports it when the frame ending it is >= d after the reference: 30 steps = 1.5 s
    short = live[:10] + [live[10]] * 30 + live[40:]
    camera = _camera(short, _fresh(steps))
    assert freezedetect_findings(_frames(camera, steps=steps)) == ()  # 1.5 s < 2 s
    (finding,) = freezedetect_findings(_frames(camera, steps=steps), duration_s=1.5)
    assert (finding.start_step, finding.end_step) == (10, 39)  # 1.5 s >= 1.5 s: reported
    assert freezedetect_findings(_frames(camera, steps=steps), duration_s=1.55) == ()
    # within the noise: +1 on a tenth of the samples is mafd ~0.1 / 256 = 0.0004 <= 0.001
    rng = np.random.default_rng(2)
    noisy = [
        np.clip(live[10].astype(np.int16) + (rng.random((8, 8, 3)) < 0.1), 0, 255).astype(np.uint8)
        for _ in range(50)
    ]
    camera = _camera(live[:10] + noisy, _fresh(steps))
    assert len(freezedetect_findings(_frames(camera, steps=steps))) == 1
    assert freezedetect_findings(_frames(camera, steps=steps), noise=0.0001) == ()


def test_stamp_age_flags_stale_stamps_and_labels_stalled_ones_freeze() -> None:
    steps = STEPS
    live = _live(steps)
    fresh = _fresh(steps)
    assert stamp_age_findings(_frames(_camera(live, fresh), steps=steps)) == ()
    # honest delay from step 5: each frame 150 ms older (160 ms > 100 ms), stamps advancing
    stale = fresh.copy()
    stale[5:] -= 150_000_000
    (finding,) = stamp_age_findings(_frames(_camera(live, stale), steps=steps))
    assert (finding.type, finding.start_step, finding.end_step) == ("delay", 5, 9)
    # honest freeze from step 5: the stamp stays at step 5's, age 10, 60, 110 ms ... from step 7
    stalled = fresh.copy()
    stalled[5:] = fresh[5]
    (finding,) = stamp_age_findings(_frames(_camera(live, stalled), steps=steps))
    assert (finding.type, finding.start_step, finding.end_step) == ("freeze", 7, 9)


def test_timestamp_hold_on_repeats_and_on_age() -> None:
    steps = STEPS
    config = BaselineConfig()
    live = _live(steps)
    fresh = _fresh(steps)
    assert timestamp_hold_findings(_frames(_camera(live, fresh), steps=steps), config) == ()
    # restamped freeze from step 5: fresh stamps, pixels of step 5 re-sent: held from step 6
    frozen = live[:5] + [live[5].copy() for _ in range(5)]
    camera = _camera(frozen, fresh)
    assert repeated_steps(camera).tolist() == [False] * 6 + [True] * 4
    (finding,) = timestamp_hold_findings(_frames(camera, steps=steps), config)
    assert (finding.type, finding.start_step, finding.end_step) == ("freeze", 6, 9)
    # honest delay (old stamps, new pixels): held by age only -> delay
    stale = fresh.copy()
    stale[3:] -= 150_000_000
    (finding,) = timestamp_hold_findings(_frames(_camera(live, stale), steps=steps), config)
    assert (finding.type, finding.start_step, finding.end_step) == ("delay", 3, 9)
    # without the repeated-image rule the restamped freeze is invisible to it
    quiet = BaselineConfig(hold_on_repeated_image=False)
    assert timestamp_hold_findings(_frames(camera, steps=steps), quiet) == ()


# -- the adapter on sample_logs ----------------------------------------------------------------

EXPECTED_HITS = (
    "sim_delay_honest",
    "sim_delay_restamped",
    "sim_drift",
    "sim_freeze",
    "sim_overlay",
)


@pytest.fixture(scope="module")
def audited(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sample logs audited once (about 10 s)."""
    out = tmp_path_factory.mktemp("metrics") / "audit"
    logs = sorted(
        p
        for p in SAMPLES.iterdir()
        if p.suffix in (".mcap", ".bag") or (p / "metadata.yaml").is_file()
    )
    run = audit_logs(logs, out, LoadOptions())
    assert all(r.outcome is not None for r in run.results)
    return out


def test_sample_logs_metrics(audited: Path, tmp_path: Path) -> None:
    options = LoadOptions()
    truths = sorted(SAMPLES.glob("*.truth.json"))
    cases = collect_cases(truths, audited, options)
    assert [c.case_id for c in cases] == sorted(["sim_clean", "sim_pause", *EXPECTED_HITS])
    report = corpus_metrics(cases, options)
    assert report.detectors == DETECTORS
    for case_id in EXPECTED_HITS:
        assert report.outcome(ACTFOVEA, case_id).hit, case_id
    for case_id in ("sim_clean", "sim_pause"):
        assert report.outcome(ACTFOVEA, case_id).finding_types == (), case_id
    overall = report.row(ACTFOVEA, OVERALL)
    assert (overall.tpr, overall.fpr, overall.precision) == (1.0, 0.0, 1.0)
    assert overall.auroc is not None and overall.auroc > 0.5
    assert report.row(STAMP_AGE, OVERALL).auroc is None  # references have no score
    # the references behave as their rules say on these logs
    assert report.outcome(STAMP_AGE, "sim_delay_honest").hit  # old header stamps
    assert not report.outcome(STAMP_AGE, "sim_delay_restamped").hit  # stamps look fresh
    assert report.outcome(FREEZEDETECT_DEFAULT, "sim_freeze").hit  # 270 frozen steps
    assert report.outcome(TIMESTAMP_HOLD, "sim_freeze").hit  # re-encoded, equal pixels

    text = format_metrics(report)
    assert text.count("| actfovea |") == 5 and "| timestamp-hold | all |" in text
    assert "Confusion matrix, freezedetect-tuned" in text
    document = report.to_dict()
    dumped = json.dumps(document, sort_keys=True, allow_nan=False)
    assert str(SAMPLES) not in dumped and str(audited) not in dumped
    # deterministic: a second run gives the same JSON and Markdown
    again = corpus_metrics(collect_cases(truths, audited, options), options)
    assert json.dumps(again.to_dict(), sort_keys=True) == dumped
    assert format_metrics(again) == text
    (tmp_path / "metrics.md").write_text(text, encoding="utf-8")


def test_collect_cases_paths(audited: Path, tmp_path: Path) -> None:
    options = LoadOptions()
    by_log = collect_cases([SAMPLES / "sim_freeze.bag"], audited, options)
    by_truth = collect_cases([SAMPLES / "sim_freeze.truth.json"], audited, options)
    assert by_log == by_truth
    assert by_log[0].case_id == "sim_freeze" and by_log[0].truth.type == "freeze"
    assert by_log[0].to_dict()["truth_source"] == "sim_freeze.truth.json"
    # a rosbag2 directory and its truth, given twice: one case
    bag = collect_cases(
        [SAMPLES / "sim_delay_honest", SAMPLES / "sim_delay_honest.truth.json"], audited, options
    )
    assert [c.case_id for c in bag] == ["sim_delay_honest"]
    # no sidecar: the MCAP record; a moved copy still finds its audit by content hash
    copy = tmp_path / "moved_overlay.mcap"
    shutil.copyfile(SAMPLES / "sim_overlay.mcap", copy)
    (case,) = collect_cases([copy], audited, options)
    assert case.case_id == "sim_overlay" and case.truth.onset_step == 15
    assert case.truth_source == "record actfovea.ground_truth"
    # a directory: every *.truth.json below it, each with the log of its stem; logs without a
    # truth (scripted_reach) and sidecars (sim_freeze.policy.yaml) are no cases
    corpus = tmp_path / "corpus" / "nested"
    corpus.mkdir(parents=True)
    for name in (
        "sim_clean.mcap",
        "sim_clean.truth.json",
        "scripted_reach.mcap",
        "sim_freeze.bag",
        "sim_freeze.truth.json",
        "sim_freeze.policy.yaml",
        "sim_freeze.metadata.yaml",
    ):
        shutil.copyfile(SAMPLES / name, corpus / name)
    found = collect_cases([tmp_path / "corpus"], audited, options)
    assert [(c.case_id, c.log_name) for c in found] == [
        ("sim_clean", "sim_clean.mcap"),
        ("sim_freeze", "sim_freeze.bag"),
    ]


def test_collect_cases_errors(audited: Path, tmp_path: Path) -> None:
    options = LoadOptions()
    with pytest.raises(InputError, match=r"scripted_reach\.mcap: no ground truth"):
        collect_cases([SAMPLES / "scripted_reach.mcap"], audited, options)
    lonely = tmp_path / "lonely.truth.json"
    shutil.copyfile(SAMPLES / "sim_clean.truth.json", lonely)
    with pytest.raises(InputError, match=r"lonely\.truth\.json: no log beside this truth file"):
        collect_cases([lonely], audited, options)
    (tmp_path / "lonely.mcap").write_bytes(b"not audited")
    with pytest.raises(InputError, match=r"lonely\.mcap: no audit report of this log"):
        collect_cases([lonely], audited, options)
    (tmp_path / "lonely.bag").write_bytes(b"x")
    with pytest.raises(InputError, match="several logs share this truth file's stem"):
        log_of_truth(lonely)
    with pytest.raises(UsageError, match="nowhere: no such file or directory"):
        collect_cases([tmp_path / "nowhere"], audited, options)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match=r"no \*.truth.json below this directory"):
        collect_cases([empty], audited, options)
    with pytest.raises(InputError, match="no such audit folder"):
        collect_cases([SAMPLES], tmp_path / "no_audit", options)
    bad = tmp_path / "bad.truth.json"
    bad.write_text("{}", encoding="utf-8")
    with pytest.raises(InputError, match=r"bad\.truth\.json: not a ground-truth file"):
        collect_cases([bad], audited, options)


def test_metrics_command_prints_and_writes_the_tables(audited: Path, tmp_path: Path) -> None:
    from click.testing import CliRunner

    from actfovea_replay.cli import main

    out_json, out_md = tmp_path / "m.json", tmp_path / "m.md"
    result = CliRunner().invoke(
        main,
        [
            "metrics",
            "--truth",
            str(SAMPLES),
            "--audit",
            str(audited),
            "--json",
            str(out_json),
            "--markdown",
            str(out_md),
            "--no-references",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "| actfovea | all |" in result.output
    assert out_md.read_text().strip() == result.output.strip()
    assert json.loads(out_json.read_text())
    missing = CliRunner().invoke(
        main, ["metrics", "--truth", str(SAMPLES), "--audit", str(tmp_path / "none")]
    )
    assert missing.exit_code != 0
