"""bench/detection.py scoring against hand-made truths and reports; bench/corpus.py plans."""

from __future__ import annotations

import importlib.util
import itertools
import json
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from actfovea_replay.disturb import OverlayConfig, OverlayPainter, parse_disturbance

BENCH = Path(__file__).resolve().parents[1] / "bench"


def _load(name: str) -> ModuleType:
    """Import ``bench/<name>.py`` (bench is no package); registered so detection finds corpus."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


corpus = _load("corpus")
detection = _load("detection")

ONSET = 20


def _finding(kind: str, start: int, end: int | None = None, **evidence: Any) -> dict[str, Any]:
    return {
        "type": kind,
        "start_step": start,
        "end_step": start + 30 if end is None else end,
        "start_ns": "0",
        "end_ns": "0",
        "confirmed_step": start + 2,
        "confidence": 0.9,
        "recoverable": kind != "freeze",
        "cameras": ["agentview", "wrist"],
        "evidence": evidence,
    }


def _report(*findings: dict[str, Any]) -> dict[str, Any]:
    return {"verdict": "disturbed" if findings else "clean", "findings": list(findings)}


def _truth(kind: str, **fields: Any) -> Any:
    values: dict[str, Any] = {"case_id": f"case-{kind}", "kind": kind, "steps": 120}
    if kind != "clean":
        values["onset"] = ONSET
    if kind == "delay":
        values["frames"] = 3
    if kind == "overlay":
        values["boxes"] = {"agentview": (40, 40, 80, 80), "wrist": (40, 40, 80, 80)}
    if kind == "drift":
        values["window"] = (25, 54)
    values.update(fields)
    return detection.CaseTruth(**values)


# -- overlay geometry ------------------------------------------------------------------------------


@given(
    size=st.floats(0.02, 1.0),
    x=st.floats(0.0, 1.0),
    y=st.floats(0.0, 1.0),
    height=st.integers(16, 96),
    width=st.integers(16, 96),
    size_px=st.none() | st.integers(1, 120),
)
def test_truth_box_is_exactly_the_painted_pixels(
    size: float, x: float, y: float, height: int, width: int, size_px: int | None
) -> None:
    config = OverlayConfig(alpha=1.0, size=size, size_px=size_px, x=x, y=y, cell=3)
    frame = np.full((height, width, 3), 128, np.uint8)
    changed = np.any(OverlayPainter(config).apply(frame) != frame, axis=2)
    x0, y0, x1, y1 = detection.overlay_truth_box(config.parameters(), height, width)
    expected = np.zeros((height, width), bool)
    expected[y0:y1, x0:x1] = True
    assert np.array_equal(changed, expected)


def test_truth_box_from_sidecar_parameters() -> None:
    config = parse_disturbance("overlay:size=0.3,x=0.5,y=0.5")
    assert isinstance(config, OverlayConfig)
    params = json.loads(json.dumps(config.parameters()))  # as stored in <log>.truth.json
    # side round(0.3 * 128) = 38, left = floor(64 - 19) = 45
    assert detection.overlay_truth_box(params, 128, 128) == (45, 45, 83, 83)
    assert detection.overlay_truth_box({**params, "size_px": 20}, 128, 128) == (54, 54, 74, 74)
    # clipped at the border: x = 1 keeps the left half of the patch inside
    assert detection.overlay_truth_box({**params, "x": 1.0}, 128, 128) == (109, 45, 128, 83)


def test_iou() -> None:
    assert detection.iou((0, 0, 10, 10), (0, 0, 10, 10)) == 1.0
    assert detection.iou((0, 0, 10, 10), (10, 0, 20, 10)) == 0.0  # end-exclusive: touching
    assert detection.iou((0, 0, 10, 10), (5, 0, 15, 10)) == pytest.approx(50 / 150)
    assert detection.iou((0, 0, 0, 0), (0, 0, 0, 0)) == 0.0
    assert detection.iou((0, 0, 10, 10), (2, 2, 8, 8)) == pytest.approx(36 / 100)


# -- case scores ---------------------------------------------------------------------------------


def test_clean_logs() -> None:
    truth = _truth("clean")
    ok = detection.score_case(truth, _report())
    assert ok.detected and ok.passed and not ok.problems
    flagged = detection.score_case(truth, _report(_finding("freeze", 40)))
    assert not flagged.detected and not flagged.passed
    assert flagged.problems == ["clean log has a freeze finding at steps 40-70 (confidence 0.9)"]
    missing = detection.score_case(truth, None)
    assert not missing.report and not missing.passed and missing.problems == ["no report"]


def test_no_findings_and_wrong_types() -> None:
    truth = _truth("freeze")
    none = detection.score_case(truth, _report())
    assert not none.detected and none.onset_ok is None and none.problems == ["no freeze finding"]
    wrong = detection.score_case(truth, _report(_finding("delay", ONSET, lag_frames=2)))
    assert not wrong.detected and wrong.found_types == ["delay"]
    assert wrong.problems == ["no freeze finding", "also a delay finding at steps 20-50"]
    both = detection.score_case(truth, _report(_finding("freeze", ONSET), _finding("overlay", 5)))
    assert not both.detected and both.onset_ok is True  # localized, but another type too
    assert both.problems == ["also an overlay finding at steps 5-35"]


@pytest.mark.parametrize(
    ("kind", "late"),
    [("freeze", 3), ("delay", 5), ("overlay", 8)],
)
def test_onset_window(kind: str, late: int) -> None:
    truth = _truth(kind)
    evidence: dict[str, Any] = {"lag_frames": 3, "regions": {"agentview": [40, 40, 80, 80]}}
    for start, ok in (
        (ONSET - 2, False),
        (ONSET - 1, True),
        (ONSET, True),
        (ONSET + late, True),
        (ONSET + late + 1, False),
    ):
        score = detection.score_case(truth, _report(_finding(kind, start, **evidence)))
        assert score.detected
        assert score.onset_ok is ok, (kind, start)
        assert score.passed is ok
        if not ok:
            want = f"want {ONSET - 1}..{ONSET + late}"
            assert score.problems == [f"onset: first {kind} finding starts at step {start}, {want}"]


def test_first_finding_is_the_earliest() -> None:
    truth = _truth("freeze")
    report = _report(_finding("freeze", 90), _finding("freeze", ONSET + 1, ONSET + 10))
    score = detection.score_case(truth, report)
    assert score.first_start == ONSET + 1 and score.onset_ok
    early = detection.score_case(truth, _report(_finding("freeze", 90), _finding("freeze", 3)))
    assert early.first_start == 3 and early.onset_ok is False


def test_delay_lag() -> None:
    truth = _truth("delay")  # 3 frames
    for lag, ok in ((2, True), (3, True), (4, True), (5, False), (1, False)):
        score = detection.score_case(truth, _report(_finding("delay", ONSET, lag_frames=lag)))
        assert score.lag_ok is ok, lag
    missing = detection.score_case(truth, _report(_finding("delay", ONSET)))
    assert missing.lag_ok is False and "gives no lag_frames" in missing.problems[0]
    second = _finding("delay", 80, lag_frames=7)
    two = detection.score_case(truth, _report(_finding("delay", ONSET, lag_frames=3), second))
    assert two.lag_ok is False and two.problems == ["lag 7 frames, true 3"]


def test_overlay_regions() -> None:
    truth = _truth("overlay")  # (40, 40, 80, 80) in both views
    exact = {"agentview": [40, 40, 80, 80], "wrist": [40, 40, 80, 80]}
    score = detection.score_case(truth, _report(_finding("overlay", ONSET, regions=exact)))
    assert score.iou_ok and score.passed and score.ious == {"agentview": 1.0, "wrist": 1.0}
    shifted = {"agentview": [40, 40, 80, 80], "wrist": [60, 40, 100, 80]}  # IoU 1/3
    score = detection.score_case(truth, _report(_finding("overlay", ONSET, regions=shifted)))
    assert score.detected and score.iou_ok is False and not score.passed
    assert score.ious["wrist"] == pytest.approx(1 / 3, abs=1e-3)
    assert score.problems == ["IoU wrist 0.33: region [60, 40, 100, 80], true [40, 40, 80, 80]"]
    half = {"agentview": [40, 40, 80, 60]}  # IoU exactly 0.5 passes; one view is enough
    score = detection.score_case(truth, _report(_finding("overlay", ONSET, regions=half)))
    assert score.iou_ok is True
    unknown = {"front": [40, 40, 80, 80]}
    score = detection.score_case(truth, _report(_finding("overlay", ONSET, regions=unknown)))
    assert score.iou_ok is False
    score = detection.score_case(truth, _report(_finding("overlay", ONSET)))
    assert score.iou_ok is False and score.problems == ["overlay finding gives no regions"]


def test_drift_window() -> None:
    assert detection.drift_window([25, 30, 35, 50], 120, 5) == (25, 54)
    assert detection.drift_window([25, 30], 28, 5) == (25, 27)
    assert detection.drift_window([], 100, 5) is None
    truth = _truth("drift")  # window 25-54
    for start, end, ok in ((10, 25, True), (54, 70, True), (30, 40, True), (55, 90, False)):
        score = detection.score_case(truth, _report(_finding("drift", start, end)))
        assert score.onset_ok is ok, (start, end)
    early = detection.score_case(truth, _report(_finding("drift", 0, 24)))
    assert early.onset_ok is False
    assert early.problems == ["drift finding at steps 0-24 misses the window 25-54"]


def test_case_truth_from_manifest_entries() -> None:
    overlay = parse_disturbance("overlay:onset=12,size=0.25,x=0.4,y=0.6")
    assert isinstance(overlay, OverlayConfig)
    online: dict[str, Any] = {
        "case_id": "t-overlay-000",
        "kind": "overlay",
        "steps": 80,
        "image_size": 128,
        "truth": {
            "type": "overlay",
            "onset_step": 12,
            "parameters": overlay.parameters(),
            "frames": {"agentview": [12, 13], "wrist": [12, 13]},
            "views": {},
        },
    }
    truth = detection.case_truth(online)
    box = detection.overlay_truth_box(overlay.parameters(), 128, 128)
    assert truth.onset == 12 and truth.boxes == {"agentview": box, "wrist": box}
    offline = dict(online, truth={**online["truth"], "views": {"/a/compressed": "agentview"}})
    assert detection.case_truth(offline).boxes == {"agentview": box}
    delay = {
        "case_id": "t-delay-000",
        "kind": "delay",
        "steps": 50,
        "truth": {"type": "delay", "onset_step": 0, "parameters": {"frames": 4}},
    }
    assert detection.case_truth(delay).frames == 4
    drift = {
        "case_id": "t-drift-000",
        "kind": "drift",
        "steps": 40,
        "truth": {"type": "drift", "onset_step": 5, "chunk_steps": [10, 15, 20]},
    }
    assert detection.case_truth(drift).window == (10, 24)


# -- summary, reports ----------------------------------------------------------------------------


def test_summary_rates_and_targets() -> None:
    freeze = _truth("freeze")
    overlay = _truth("overlay")
    regions = {"agentview": [40, 40, 80, 80]}
    scores = [detection.score_case(freeze, _report(_finding("freeze", ONSET)))] * 19
    scores.append(detection.score_case(freeze, _report()))
    scores += [detection.score_case(overlay, _report(_finding("overlay", ONSET, regions=regions)))]
    scores += [detection.score_case(_truth("clean"), _report())] * 2
    summary = detection.summarize(scores)
    assert summary["freeze"]["rate"] == 0.95 and not summary["freeze"]["meets_target"]
    assert summary["freeze"]["onset_ok"] == {"ok": 19, "of": 19, "rate": 1.0}
    assert summary["overlay"]["meets_target"] and summary["overlay"]["iou_ok"]["ok"] == 1
    assert summary["clean"]["rate"] == 1.0 and summary["delay"]["rate"] is None
    table = detection.format_table(summary)
    assert "freeze" in table and " NO " in table and "95.0%" in table
    failures = detection.format_failures(scores, {})
    assert failures.count("no freeze finding") == 1


def test_reports_are_found_by_slug(tmp_path: Path) -> None:
    assert detection.log_slug("logs/test-overlay-001.mcap") == "test-overlay-001"
    assert detection.log_slug("logs/test-clean-003") == "test-clean-003"
    assert detection.log_slug("logs/test-drift-002.bag") == "test-drift-002"
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "report.json").write_text(json.dumps(_report()))
    (tmp_path / "logs_b").mkdir()
    (tmp_path / "logs_b" / "report.json").write_text(json.dumps(_report(_finding("drift", 3))))
    assert detection.find_report(tmp_path, "a") == _report()
    found = detection.find_report(tmp_path, "b")  # a slug made unique with its parent folder
    assert found is not None and found["findings"][0]["type"] == "drift"
    assert detection.find_report(tmp_path, "c") is None


# -- the corpus plan -----------------------------------------------------------------------------


def test_splits_are_fixed_large_enough_and_disjoint() -> None:
    plans = {split: corpus.plan_split(split) for split in corpus.SPLITS}
    assert plans["test"] == corpus.plan_split("test")  # deterministic
    for recipes in plans.values():
        assert len({r.case_id for r in recipes}) == len(recipes)
    test = plans["test"]
    for kind in corpus.KINDS:
        group = [r for r in test if r.kind == kind]
        assert len(group) >= 30, kind
        assert {r.robot for r in group} == {"panda", "ur5e"}
        assert {r.task for r in group} == {"reach", "pick", "pick_place"}
        if kind in ("overlay", "delay", "freeze"):
            assert {r.mode for r in group} == {"closed-loop", "offline"}
    assert {r.log_format for r in test} == {"mcap", "ros1-bag", "ros2-bag-sqlite3"}
    assert {r.nuisance for r in test} == {None, "noise", "lighting", "jpeg"}
    for r in test:
        if r.log_format != "mcap":  # one simulate run: no inject, no nuisance rewrite
            assert r.mode != "offline" and r.nuisance is None
        if r.kind == "overlay" and r.nuisance is not None:
            assert r.mode == "offline"  # the nuisance goes under the overlay
    seeds = {
        split: {corpus.sim_seed(r, a) for r in recipes for a in range(corpus.MAX_ATTEMPTS)}
        for split, recipes in plans.items()
    }
    for first, second in itertools.combinations(sorted(seeds), 2):
        assert not seeds[first] & seeds[second], (first, second)
    assert min(min(s) for s in seeds.values()) > 1000  # far from the tests' and samples' seeds


def test_draws_are_within_the_documented_ranges() -> None:
    for recipe in corpus.plan_split("tune"):
        draw = corpus.draw_attempt(recipe, 0)
        assert draw == corpus.draw_attempt(recipe, 0)
        params = draw.params
        if recipe.kind == "overlay":
            assert corpus.OVERLAY_ALPHA[0] <= params["alpha"] <= corpus.OVERLAY_ALPHA[1]
            assert corpus.OVERLAY_SIZE[0] <= params["size"] <= corpus.OVERLAY_SIZE[1]
            assert parse_disturbance(corpus.disturbance_spec("overlay", {**params, "onset": 9}))
        if recipe.kind == "delay":
            assert corpus.DELAY_FRAMES[0] <= params["frames"] <= corpus.DELAY_FRAMES[1]
        if recipe.mode == "closed-loop":
            low = draw.onset_bounds[0]
            assert low <= params["onset"] <= max(low, corpus.closed_loop_limit(recipe.task))
        if recipe.kind == "clean" and recipe.variant == "pause":
            assert draw.pause is not None
    assert corpus.onset_range((15, 60), 40) == (15, 40)
    assert corpus.onset_range((15, 60), 14) is None
