"""Detection benchmark: a fixed labelled corpus, ``actfovea audit`` over it, figures vs the bar.

Generates (or reuses) the corpus of a split with ``actfovea simulate`` / ``actfovea inject`` and
the nuisance rewriter (``bench/corpus.py``), runs ``actfovea audit <all logs> -o DIR`` (or reads
an existing audit folder with ``--audit DIR``), scores every ``DIR/<slug>/report.json`` against
the case's ground truth and prints, per type, the figures of the quality bar of issue 4:

* detection rate: a disturbed log carries a finding of its type and none of another type
  (target >= 95 % per type, freeze 100 %); clean pass rate: a clean log carries no finding
  (target >= 95 %);
* onset: the first finding of the type starts at least at onset - 1 and at most at onset + 3
  (freeze), + 5 (delay), + 8 (overlay); drift: every drift finding overlaps the drift window
  (the steps of the drifted chunks, ``chunk_steps``, each in force for ``replan_steps`` steps);
* lag: every delay finding's ``evidence.lag_frames`` is within 1 frame of the true delay;
* IoU: every region of the first overlay finding (``evidence.regions``, ``[x0, y0, x1, y1]``
  end-exclusive pixels per camera) overlaps the true patch box with IoU >= 0.5.

Onset, lag and IoU are scored over the logs that carry a finding of their type (a missed log is
already a detection failure); the target for them is 95 % too. Then a per-case failure list and a
JSON dump (``--json``, default ``<corpus>/detection.json``). Exit 0 whatever the figures.

``--source`` picks the corpus (issue 23):

* ``sim`` (default): the simulator corpus above;
* ``foreign``: the labelled corpus of another simulator (``--foreign-dir``, default
  ``<repo>/../shared/foreign-corpus``), its logs read in place: ``actfovea audit`` over the logs
  of ``labels.json`` (``--half even|odd``: only the logs whose number is even / odd) into
  ``--foreign-output`` (default ``bench/.corpus/foreign/audit``, git-ignored), or an existing
  audit folder (``--audit DIR``, or ``--foreign-audit DIR``); then that corpus's own scorer
  ``<foreign-dir>/score.py <foreign-dir>/labels.json DIR [--half even|odd]`` for all logs and
  each half (only the requested half with ``--half``). Prints the scorer's lines, a table of its
  detection rate (first finding of the type within the onset tolerance) and exclusive rate (that,
  and no finding of another type) per type, and writes ``--foreign-json`` (default
  ``<foreign-output>/../detection.json``). A scope whose logs have no report at all is shown as
  not audited;
* ``both``: both of them and one table: per type the sim detection rate of ``--split`` and the
  foreign detection / exclusive rates of all logs, the even and the odd half. ``--audit`` and
  ``--json`` then keep their sim meaning.

    .venv/bin/python bench/detection.py [--source sim|foreign|both]
        [--split test|tune|tune2..tune6|smoke] [--corpus DIR] [--audit DIR] [--generate-only]
        [--jobs 2] [--json PATH] [--foreign-dir DIR] [--foreign-output DIR]
        [--foreign-audit DIR] [--foreign-json PATH] [--half even|odd]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import corpus as corpus_module

BENCH = Path(__file__).resolve().parent
FINDING_TYPES = ("overlay", "delay", "freeze", "drift")
#: Detection-rate targets per type (quality bar of issue 4); "clean" is the clean pass rate.
TARGETS = {"overlay": 0.95, "delay": 0.95, "freeze": 1.0, "drift": 0.95, "clean": 0.95}
#: Target for onset / lag / IoU accuracy (the bar states them per log; 95 % as for detection).
LOCALIZATION_TARGET = 0.95
#: The first finding may start this many steps before the onset ...
ONSET_EARLY = 1
#: ... and at most this many after it.
ONSET_LATE = {"freeze": 3, "delay": 5, "overlay": 8}
LAG_TOLERANCE_FRAMES = 1
IOU_THRESHOLD = 0.5

Box = tuple[int, int, int, int]  # x0, y0, x1, y1 (pixels, end-exclusive)


# -- ground truth ------------------------------------------------------------------------------


@dataclass(frozen=True)
class CaseTruth:
    """What a case's report is scored against."""

    case_id: str
    kind: str  # a finding type, or "clean"
    steps: int
    onset: int | None = None
    window: tuple[int, int] | None = None  # drift: first and last drifted step (inclusive)
    frames: int | None = None  # delay: the true lag
    boxes: dict[str, Box] = field(default_factory=dict)  # overlay: the patch per camera view


def overlay_truth_box(parameters: Mapping[str, Any], height: int, width: int) -> Box:
    """The true patch box ``[x0, y0, x1, y1]`` of an overlay with ``parameters`` (its truth).

    Uses the injector's own geometry (:func:`actfovea_replay.disturb.patterns.overlay_box`:
    side ``size_px`` or ``round(size * min(h, w))``, top-left ``floor(centre - side / 2)``,
    clipped to the image), so the box is exactly the blended pixels.
    """
    from actfovea_replay.disturb.patterns import overlay_box
    from actfovea_replay.disturb.spec import OverlayConfig

    keys = ("pattern", "alpha", "size", "size_px", "x", "y", "cell", "onset", "end", "seed")
    values = {k: parameters[k] for k in keys if k in parameters}
    config = OverlayConfig.from_items({k: _spec_value(v) for k, v in values.items()})
    box, _ = overlay_box(config, height, width)
    return (box.left, box.top, box.right, box.bottom)


def _spec_value(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def truth_views(truth: Mapping[str, Any]) -> list[str]:
    """The camera views a truth changed: offline its topic -> view map, online its streams."""
    views = truth.get("views") or {}
    if views:
        return sorted(set(views.values()))
    return sorted(truth.get("frames", {}))


def drift_window(
    chunk_steps: Sequence[int], steps: int, replan_steps: int
) -> tuple[int, int] | None:
    """First and last step (inclusive) executed from a drifted chunk; None without any."""
    if not chunk_steps:
        return None
    return min(chunk_steps), min(max(chunk_steps) + replan_steps - 1, steps - 1)


def case_truth(case: Mapping[str, Any], *, replan_steps: int = 5) -> CaseTruth:
    """The :class:`CaseTruth` of one ``cases.json`` entry."""
    kind = str(case["kind"])
    steps = int(case["steps"])
    truth: Mapping[str, Any] = case.get("truth") or {}
    if kind == "clean":
        return CaseTruth(case_id=case["case_id"], kind=kind, steps=steps)
    parameters = truth.get("parameters", {})
    if kind == "drift":
        return CaseTruth(
            case_id=case["case_id"],
            kind=kind,
            steps=steps,
            onset=int(truth["onset_step"]),
            window=drift_window(truth.get("chunk_steps", []), steps, replan_steps),
        )
    boxes: dict[str, Box] = {}
    if kind == "overlay":
        size = int(case["image_size"])
        box = overlay_truth_box(parameters, size, size)
        boxes = dict.fromkeys(truth_views(truth), box)
    return CaseTruth(
        case_id=case["case_id"],
        kind=kind,
        steps=steps,
        onset=int(truth["onset_step"]),
        frames=int(parameters["frames"]) if kind == "delay" else None,
        boxes=boxes,
    )


# -- scoring -----------------------------------------------------------------------------------


def iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Intersection over union of two ``[x0, y0, x1, y1]`` end-exclusive boxes (0 if empty)."""
    ax0, ay0, ax1, ay1 = (float(v) for v in a)
    bx0, by0, bx1, by1 = (float(v) for v in b)
    inter = max(0.0, min(ax1, bx1) - max(ax0, bx0)) * max(0.0, min(ay1, by1) - max(ay0, by0))
    area_a = max(0.0, ax1 - ax0) * max(0.0, ay1 - ay0)
    area_b = max(0.0, bx1 - bx0) * max(0.0, by1 - by0)
    union = area_a + area_b - inter
    return inter / union if union > 0.0 else 0.0


@dataclass
class CaseScore:
    """How one report fares against its truth; ``None`` where a criterion does not apply."""

    case_id: str
    kind: str
    report: bool  # a report was found
    detected: bool  # disturbed: finding of the type and none other; clean: no finding
    found_types: list[str]
    onset_ok: bool | None = None
    lag_ok: bool | None = None
    iou_ok: bool | None = None
    ious: dict[str, float] = field(default_factory=dict)
    first_start: int | None = None
    problems: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """Detected and every applicable localization criterion met."""
        return self.detected and all(
            v is not False for v in (self.onset_ok, self.lag_ok, self.iou_ok)
        )


def _a(kind: Any) -> str:
    text = str(kind)
    return ("an " if text[:1] in "aeiou" else "a ") + text


def _span(finding: Mapping[str, Any]) -> str:
    return f"{finding.get('start_step')}-{finding.get('end_step')}"


def _int(value: Any) -> int | None:
    try:
        return int(value)
    except (TypeError, ValueError):
        return None


def score_case(truth: CaseTruth, report: Mapping[str, Any] | None) -> CaseScore:
    """Score one report (``None``: missing) against ``truth``."""
    if report is None:
        return CaseScore(
            case_id=truth.case_id,
            kind=truth.kind,
            report=False,
            detected=False,
            found_types=[],
            problems=["no report"],
        )
    findings = [f for f in report.get("findings", []) if isinstance(f, Mapping)]
    found = sorted({str(f.get("type")) for f in findings})
    score = CaseScore(
        case_id=truth.case_id, kind=truth.kind, report=True, detected=False, found_types=found
    )
    if truth.kind == "clean":
        score.detected = not findings
        for finding in findings:
            score.problems.append(
                f"clean log has {_a(finding.get('type'))} finding at steps {_span(finding)}"
                f" (confidence {finding.get('confidence')})"
            )
        return score
    own = sorted(
        (f for f in findings if f.get("type") == truth.kind),
        key=lambda f: (_int(f.get("start_step")) is None, _int(f.get("start_step")) or 0),
    )
    others = [f for f in findings if f.get("type") != truth.kind]
    score.detected = bool(own) and not others
    if not own:
        score.problems.append(f"no {truth.kind} finding")
    for finding in others:
        score.problems.append(f"also {_a(finding.get('type'))} finding at steps {_span(finding)}")
    if not own:
        return score
    first = own[0]
    start = _int(first.get("start_step"))
    score.first_start = start
    if truth.kind == "drift":
        score.onset_ok = _drift_overlap(truth, own, score.problems)
    else:
        assert truth.onset is not None
        low, high = truth.onset - ONSET_EARLY, truth.onset + ONSET_LATE[truth.kind]
        score.onset_ok = start is not None and low <= start <= high
        if not score.onset_ok:
            score.problems.append(
                f"onset: first {truth.kind} finding starts at step {start}, want {low}..{high}"
            )
    if truth.kind == "delay":
        score.lag_ok = _lag(truth, own, score.problems)
    if truth.kind == "overlay":
        score.iou_ok = _overlay_iou(truth, first, score)
    return score


def _drift_overlap(
    truth: CaseTruth, findings: Sequence[Mapping[str, Any]], problems: list[str]
) -> bool:
    if truth.window is None:
        problems.append("drift truth has no drifted chunk")
        return False
    w0, w1 = truth.window
    ok = True
    for finding in findings:
        start, end = _int(finding.get("start_step")), _int(finding.get("end_step"))
        if start is None or end is None or end < w0 or start > w1:
            ok = False
            problems.append(f"drift finding at steps {_span(finding)} misses the window {w0}-{w1}")
    return ok


def _lag(truth: CaseTruth, findings: Sequence[Mapping[str, Any]], problems: list[str]) -> bool:
    assert truth.frames is not None
    ok = True
    for finding in findings:
        evidence = finding.get("evidence") or {}
        lag = evidence.get("lag_frames") if isinstance(evidence, Mapping) else None
        if not isinstance(lag, int | float) or isinstance(lag, bool):
            ok = False
            problems.append(f"delay finding at steps {_span(finding)} gives no lag_frames")
        elif abs(lag - truth.frames) > LAG_TOLERANCE_FRAMES:
            ok = False
            problems.append(f"lag {lag} frames, true {truth.frames}")
    return ok


def _overlay_iou(truth: CaseTruth, finding: Mapping[str, Any], score: CaseScore) -> bool:
    evidence = finding.get("evidence") or {}
    regions = evidence.get("regions") if isinstance(evidence, Mapping) else None
    if not isinstance(regions, Mapping) or not regions:
        score.problems.append("overlay finding gives no regions")
        return False
    ok = True
    for view, region in sorted(regions.items()):
        box = truth.boxes.get(str(view))
        if box is None:
            ok = False
            score.problems.append(f"overlay region for {view}, which the overlay did not touch")
            continue
        try:
            value = iou(region, box)
        except (TypeError, ValueError):
            value = 0.0
        score.ious[str(view)] = round(value, 3)
        if value < IOU_THRESHOLD:
            ok = False
            score.problems.append(
                f"IoU {view} {value:.2f}: region {list(region)}, true {list(box)}"
            )
    return ok


# -- summary -----------------------------------------------------------------------------------


def _rate(hits: int, total: int) -> float | None:
    return hits / total if total else None


def summarize(scores: Sequence[CaseScore]) -> dict[str, dict[str, Any]]:
    """Per kind: counts and rates of detection, onset, lag, IoU and full pass, with targets."""
    summary: dict[str, dict[str, Any]] = {}
    for kind in (*FINDING_TYPES, "clean"):
        group = [s for s in scores if s.kind == kind]
        row: dict[str, Any] = {
            "logs": len(group),
            "detected": sum(s.detected for s in group),
            "target": TARGETS[kind],
        }
        row["rate"] = _rate(row["detected"], len(group))
        row["meets_target"] = row["rate"] is not None and row["rate"] >= TARGETS[kind]
        for name in ("onset_ok", "lag_ok", "iou_ok"):
            judged = [getattr(s, name) for s in group if getattr(s, name) is not None]
            row[name] = {"ok": sum(bool(v) for v in judged), "of": len(judged)}
            row[name]["rate"] = _rate(row[name]["ok"], len(judged))
        row["passed"] = sum(s.passed for s in group)
        row["missing_reports"] = sum(not s.report for s in group)
        confusion: dict[str, int] = {}
        for s in group:
            for t in s.found_types:
                confusion[t] = confusion.get(t, 0) + 1
        row["logs_with_finding_of"] = dict(sorted(confusion.items()))
        summary[kind] = row
    return summary


def _percent(rate: float | None) -> str:
    return "-" if rate is None else f"{100.0 * rate:5.1f}%"


def _fraction(cell: Mapping[str, Any]) -> str:
    if not cell["of"]:
        return "-"
    return f"{cell['ok']}/{cell['of']} {_percent(cell['rate']).strip()}"


def format_table(summary: Mapping[str, Mapping[str, Any]]) -> str:
    """The figures vs the targets, one row per type."""
    header = (
        f"{'type':<8} {'logs':>4} {'detected':>8} {'rate':>7} {'target':>7} {'met':>4}  "
        f"{'onset ok':>13} {'lag ok':>13} {'IoU ok':>13} {'all ok':>6}"
    )
    lines = [header, "-" * len(header)]
    for kind, row in summary.items():
        met = "-" if not row["logs"] else ("yes" if row["meets_target"] else "NO")
        lines.append(
            f"{kind:<8} {row['logs']:>4} {row['detected']:>8} {_percent(row['rate']):>7} "
            f"{'>=' + format(100 * row['target'], '.0f') + '%':>7} {met:>4}  "
            f"{_fraction(row['onset_ok']):>13} {_fraction(row['lag_ok']):>13} "
            f"{_fraction(row['iou_ok']):>13} {row['passed']:>6}"
        )
    lines.append(
        f"(clean: 'detected' = no finding. onset/lag/IoU over the logs with a finding of their "
        f"type, target >= {100 * LOCALIZATION_TARGET:.0f}%. 'all ok' = detected and localized.)"
    )
    return "\n".join(lines)


def format_failures(scores: Sequence[CaseScore], cases: Mapping[str, Mapping[str, Any]]) -> str:
    """One line per case that did not pass: id, how it was made, what went wrong."""
    lines = []
    for score in scores:
        if score.passed:
            continue
        case = cases.get(score.case_id, {})
        how = f"{case.get('mode')} {case.get('robot')}/{case.get('task')}"
        if case.get("nuisance_spec"):
            how += f" +{str(case['nuisance_spec']).split(':')[0]}"
        lines.append(f"{score.case_id:<20} {how:<40} {'; '.join(score.problems)}")
    return "\n".join(lines) if lines else "(none)"


# -- audit -------------------------------------------------------------------------------------


def find_report(audit_dir: Path, slug: str) -> dict[str, Any] | None:
    """``audit_dir/<slug>/report.json`` (else a unique ``.../<...slug>/report.json``)."""
    path = audit_dir / slug / "report.json"
    if not path.is_file():
        candidates = [p for p in audit_dir.rglob("report.json") if p.parent.name.endswith(slug)]
        if len(candidates) != 1:
            return None
        path = candidates[0]
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return document if isinstance(document, dict) else None


def log_slug(log: str) -> str:
    """The audit slug of a log path: its file or directory name without the extension."""
    name = Path(log).name
    return name.rsplit(".", 1)[0] if "." in name else name


def run_audit(logs: Sequence[Path], output: Path, *, jobs: int) -> tuple[int, float]:
    """``actfovea audit LOGS -o OUTPUT [--jobs N]``; returns (exit code, seconds)."""
    executable = corpus_module.actfovea_executable()
    probe = subprocess.run(
        [executable, "audit", "--help"], capture_output=True, text=True, check=False
    )
    if probe.returncode != 0:
        msg = f"actfovea audit is not available: {probe.stderr.strip()[-400:]}"
        raise RuntimeError(msg)
    argv = [executable, "audit", *[str(p) for p in logs], "-o", str(output)]
    if "--jobs" in probe.stdout:
        argv += ["--jobs", str(jobs)]
    started = time.perf_counter()
    done = subprocess.run(argv, check=False, stdout=subprocess.DEVNULL)
    return done.returncode, time.perf_counter() - started


def score_corpus(
    manifest: Mapping[str, Any], audit_dir: Path
) -> tuple[list[CaseScore], dict[str, dict[str, Any]]]:
    """Score every generated case of ``manifest`` against its report under ``audit_dir``."""
    replan = int(manifest.get("replan_steps", 5))
    scores = []
    for case in manifest["cases"]:
        if case.get("status") != "ok":
            continue
        truth = case_truth(case, replan_steps=replan)
        scores.append(score_case(truth, find_report(audit_dir, log_slug(case["log"]))))
    return scores, summarize(scores)


# -- foreign corpus --------------------------------------------------------------------------

DEFAULT_FOREIGN_DIR = BENCH.parent.parent / "shared" / "foreign-corpus"
DEFAULT_FOREIGN_OUTPUT = BENCH / ".corpus" / "foreign" / "audit"
#: Rows of the combined table: the clean pass rate, then the finding types.
TABLE_KINDS = ("clean", *FINDING_TYPES)
HALVES = ("even", "odd")
FOREIGN_SCOPES = ("all", *HALVES)
#: Top-level entries of an ``actfovea audit`` output folder (besides one folder per log).
AUDIT_FILES = frozenset({"summary.json", "summary.parquet", "index.html", ".gitignore"})


class ForeignCorpusError(Exception):
    """The foreign corpus, its scorer or an output folder cannot be used as given."""


def log_number(name: str) -> int:
    """The number in a log's name (``f017`` -> 17), as the foreign scorer reads it for halves."""
    return int("".join(c for c in name if c.isdigit()) or 0)


def in_half(name: str, half: str | None) -> bool:
    """Whether log ``name`` belongs to ``half`` (``None``: every log)."""
    return half is None or log_number(name) % 2 == HALVES.index(half)


def foreign_logs(foreign_dir: Path, half: str | None) -> list[Path]:
    """The logs of ``labels.json`` (of ``half``), each checked to lie inside ``foreign_dir``."""
    labels_path = foreign_dir / "labels.json"
    try:
        labels = json.loads(labels_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        msg = f"{labels_path}: cannot read the labels ({err})"
        raise ForeignCorpusError(msg) from err
    if not isinstance(labels, dict) or not labels:
        msg = f"{labels_path}: want a non-empty object of log name -> label"
        raise ForeignCorpusError(msg)
    root = foreign_dir.resolve()
    logs = []
    for name, label in sorted(labels.items()):
        if not in_half(name, half):
            continue
        relative = label.get("path") if isinstance(label, dict) else None
        if not isinstance(relative, str) or not relative:
            msg = f"{labels_path}: log {name!r} has no path"
            raise ForeignCorpusError(msg)
        path = (root / relative).resolve()
        if not path.is_relative_to(root) or not path.exists():
            msg = f"{labels_path}: log {name!r}: {relative!r} is not a log inside {root}"
            raise ForeignCorpusError(msg)
        logs.append(root / relative)  # as named: the audit slug is the log's own name
    if not logs:
        msg = f"{labels_path}: no log in the {half} half"
        raise ForeignCorpusError(msg)
    return logs


def clear_audit_output(output: Path, foreign_dir: Path) -> None:
    """Remove our own earlier audit output at ``output``; refuse any other folder."""
    resolved, root = output.resolve(), foreign_dir.resolve()
    if resolved.is_relative_to(root) or root.is_relative_to(resolved):
        msg = f"{output}: the audit output must lie outside the foreign corpus {root}"
        raise ForeignCorpusError(msg)
    if not output.exists():
        return
    if not output.is_dir():
        msg = f"{output}: not a folder"
        raise ForeignCorpusError(msg)
    # an audit output holds flat per-log folders and the summary files, nothing else
    strays = [
        p.name
        for p in output.iterdir()
        if not (p.name in AUDIT_FILES or (p.is_dir() and not any(q.is_dir() for q in p.iterdir())))
    ]
    if strays:
        msg = f"{output}: not an audit output folder (has {', '.join(strays[:3])})"
        raise ForeignCorpusError(msg)
    shutil.rmtree(output)


_SCORE_ROW = re.compile(
    r"^(?P<kind>[a-z]+)\s+(?P<logs>\d+)\s+(?P<ok>\d+)\s+(?P<rate>[\d.]+)\s+(?P<lat>\S+)"
    r"(?:\s+(?P<misses>.*))?$"
)
_SCORE_PAIR = re.compile(r"([a-z]+)=([\d.]+)")
_SCORE_MISS = re.compile(r"\S+?\([^)]*\)")  # "f004(none)", "f001(no report)"
NO_REPORT = "(no report)"


def parse_scorer_output(text: str) -> dict[str, Any]:
    """The figures of ``score.py``'s output: per type logs, passes, detection, exclusive rate.

    The detection rate comes from the per-type rows (exact counts), the exclusive rate from the
    ``exclusive`` line; for clean logs both are the pass rate (no finding at all), as the scorer
    defines them. Raises :class:`ForeignCorpusError` when the rate lines are missing.
    """
    types: dict[str, dict[str, Any]] = {}
    exclusive: dict[str, float] = {}
    detection: dict[str, float] = {}
    missing = 0
    for raw in text.splitlines():
        line = raw.strip()
        row = _SCORE_ROW.match(line)
        if row and row["kind"] in TABLE_KINDS:
            logs, ok = int(row["logs"]), int(row["ok"])
            types[row["kind"]] = {
                "logs": logs,
                "detected": ok,
                "rate": _rate(ok, logs),
                "latency_median": None if row["lat"] == "-" else float(row["lat"]),
                "misses": _SCORE_MISS.findall(row["misses"] or ""),
            }
        elif line.startswith("missing reports:"):
            missing = int(line.split(":", 1)[1])
        elif line.startswith("exclusive "):
            exclusive = {k: float(v) for k, v in _SCORE_PAIR.findall(line.split(":", 1)[-1])}
        elif line.startswith("detection "):
            detection = {k: float(v) for k, v in _SCORE_PAIR.findall(line)}
    if not detection or not types:
        msg = f"the foreign scorer printed no rate lines: {text.strip()[-400:]!r}"
        raise ForeignCorpusError(msg)
    for kind, row in types.items():
        row["exclusive_rate"] = (
            row["rate"] if kind == "clean" else _exact_rate(kind, row, exclusive)
        )
    logs = sum(row["logs"] for row in types.values())
    return {"types": types, "missing_reports": missing, "logs": logs, "audited": missing < logs}


def _exact_rate(kind: str, row: Mapping[str, Any], printed: Mapping[str, float]) -> float | None:
    """The exclusive rate as an exact fraction: the scorer prints two decimals over the logs
    of the type that have a report (2 decimals identify the count for up to 50 logs)."""
    if kind not in printed:
        return None
    reported = row["logs"] - sum(m.endswith(NO_REPORT) for m in row["misses"])
    if not reported or reported > 50:
        return printed[kind]
    return round(printed[kind] * reported) / reported


def run_foreign_scorer(foreign_dir: Path, audit_dir: Path, scope: str) -> dict[str, Any]:
    """``score.py labels.json AUDIT_DIR [--half H]`` of the foreign corpus, parsed."""
    argv = [
        sys.executable,
        str(foreign_dir / "score.py"),
        str(foreign_dir / "labels.json"),
        str(audit_dir),
    ]
    if scope != "all":
        argv += ["--half", scope]
    done = subprocess.run(argv, capture_output=True, text=True, check=False)
    # exit 1 only says a target was missed; anything else is a broken run
    if done.returncode not in (0, 1):
        msg = f"{argv[1]} exit {done.returncode}: {done.stderr.strip()[-400:]}"
        raise ForeignCorpusError(msg)
    result = parse_scorer_output(done.stdout)
    result.update(scope=scope, exit_code=done.returncode, output=done.stdout.splitlines())
    return result


def score_foreign(foreign_dir: Path, audit_dir: Path, half: str | None) -> dict[str, Any]:
    """Per scope (all, even, odd; only ``half`` when given): the scorer's parsed figures.

    "all" counts as not audited when a half is, since it would then be that half's figures
    diluted by failures for the logs never audited.
    """
    scopes = [half] if half else [*HALVES, "all"]
    results = {scope: run_foreign_scorer(foreign_dir, audit_dir, scope) for scope in scopes}
    if "all" in results and not all(results[h]["audited"] for h in HALVES):
        results["all"]["audited"] = False
    return {scope: results[scope] for scope in FOREIGN_SCOPES if scope in results}


def format_scorer_output(scopes: Mapping[str, Mapping[str, Any]]) -> str:
    """The foreign scorer's own lines, per scope."""
    lines = []
    for scope, result in scopes.items():
        flag = "" if scope == "all" else f" --half {scope}"
        lines.append(f"score.py{flag} (exit {result['exit_code']}):")
        lines.extend(f"  {line}" for line in result["output"])
    return "\n".join(lines)


def _cell(rate: float | None) -> str:
    return "-" if rate is None else f"{100.0 * rate:.1f}"


def format_combined_table(
    sim: Mapping[str, Mapping[str, Any]] | None,
    sim_label: str,
    foreign: Mapping[str, Mapping[str, Any]] | None,
) -> str:
    """Rows clean and the finding types; columns the sim rate and foreign detection/exclusive."""
    columns: list[tuple[str, str, Any]] = []
    if sim is not None:
        columns.append((f"sim {sim_label}", "det%", lambda k: _cell(sim[k]["rate"])))
    for scope, result in (foreign or {}).items():

        def cell(kind: str, result: Mapping[str, Any] = result) -> str:
            row = result["types"].get(kind)
            if not result["audited"] or row is None:
                return "-"
            return f"{_cell(row['rate'])}/{_cell(row['exclusive_rate'])}"

        columns.append((f"foreign {scope}", "det%/excl%", cell))
    width = 14
    lines = [
        f"{'type':<8}" + "".join(f"{title:>{width}}" for title, _, _ in columns),
        f"{'':<8}" + "".join(f"{unit:>{width}}" for _, unit, _ in columns),
    ]
    lines.append("-" * len(lines[0]))
    for kind in TABLE_KINDS:
        lines.append(f"{kind:<8}" + "".join(f"{get(kind):>{width}}" for _, _, get in columns))
    counts = []
    if sim is not None:
        counts.append(str(sum(sim[k]["logs"] for k in TABLE_KINDS)))
    for result in (foreign or {}).values():
        if not result["audited"]:
            counts.append("not audited")
        elif result["missing_reports"]:
            counts.append(f"{result['logs']} ({result['missing_reports']} no rep.)")
        else:
            counts.append(str(result["logs"]))
    lines.append(f"{'logs':<8}" + "".join(f"{c:>{width}}" for c in counts))
    if sim is not None:
        lines.append("(sim det: a finding of the type and none of another; clean: no finding.)")
    if foreign:
        lines.append(
            "(foreign det: score.py's rate, first finding of the type within the onset "
            "tolerance; excl: that and no finding of another type, over the logs with a report; "
            "clean: no finding.)"
        )
    return "\n".join(lines)


def run_foreign(args: argparse.Namespace) -> dict[str, Any]:
    """Audit (or reuse an audit of) the foreign corpus, score it, print and dump the figures."""
    foreign_dir = args.foreign_dir.resolve()
    for name in ("labels.json", "score.py"):
        if not (foreign_dir / name).is_file():
            msg = f"{foreign_dir}: no {name} (is --foreign-dir a foreign corpus?)"
            raise ForeignCorpusError(msg)
    output = args.foreign_output.resolve()
    audit_dir = args.foreign_audit
    audit_note = f"reused {audit_dir}"
    if audit_dir is None:
        logs = foreign_logs(foreign_dir, args.half)
        clear_audit_output(output, foreign_dir)
        corpus_module.mark_generated(output.parent)
        code, seconds = run_audit(logs, output, jobs=args.jobs)
        audit_dir = output
        audit_note = f"actfovea audit exit {code}, {seconds:.0f} s for {len(logs)} logs"
    audit_dir = audit_dir.resolve()
    if not audit_dir.is_dir():
        msg = f"{audit_dir}: no such audit folder"
        raise ForeignCorpusError(msg)
    scopes = score_foreign(foreign_dir, audit_dir, args.half)
    print(f"\nforeign corpus={foreign_dir} audit={audit_dir} ({audit_note})")
    print(format_scorer_output(scopes))
    dump = {
        "source": "foreign",
        "foreign_dir": str(foreign_dir),
        "audit": str(audit_dir),
        "audit_note": audit_note,
        "half": args.half,
        "scorer": str(foreign_dir / "score.py"),
        "scopes": scopes,
    }
    json_path = (args.foreign_json or output.parent / "detection.json").resolve()
    if json_path.is_relative_to(foreign_dir):
        msg = f"{json_path}: the JSON must lie outside the foreign corpus {foreign_dir}"
        raise ForeignCorpusError(msg)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(dump, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"\nforeign JSON: {json_path}")
    return scopes


# -- simulator corpus --------------------------------------------------------------------------


def run_sim(args: argparse.Namespace) -> dict[str, dict[str, Any]] | None:
    """Generate (or reuse) the sim split, audit and score it; None with ``--generate-only``."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    corpus_dir = (args.corpus or BENCH / ".corpus" / args.split).resolve()
    manifest = corpus_module.generate_split(args.split, corpus_dir, jobs=args.jobs)
    print(format_corpus(manifest))
    if args.generate_only:
        return None
    generated = [c for c in manifest["cases"] if c.get("status") == "ok"]
    audit_dir = args.audit
    audit_note = f"reused {audit_dir}"
    if audit_dir is None:
        audit_dir = corpus_dir / "audit"
        if audit_dir.exists():
            shutil.rmtree(audit_dir)  # our own output of an earlier run
        code, seconds = run_audit(
            [corpus_dir / c["log"] for c in generated], audit_dir, jobs=args.jobs
        )
        audit_note = f"actfovea audit exit {code}, {seconds:.0f} s for {len(generated)} logs"
    scores, summary = score_corpus(manifest, audit_dir)
    print(f"\nsplit={args.split} corpus={corpus_dir} audit={audit_dir} ({audit_note})")
    print(format_table(summary))
    print("\nfailures:")
    print(format_failures(scores, {c["case_id"]: c for c in generated}))
    dump = {
        "split": args.split,
        "corpus": str(corpus_dir),
        "audit": str(audit_dir),
        "audit_note": audit_note,
        "targets": {**TARGETS, "localization": LOCALIZATION_TARGET},
        "tolerances": {"onset_early": ONSET_EARLY, "onset_late": ONSET_LATE},
        "summary": summary,
        "cases": [{**asdict(s), "passed": s.passed} for s in scores],
    }
    json_path = args.json or corpus_dir / "detection.json"
    json_path.write_text(json.dumps(dump, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"\nJSON: {json_path}")
    return summary


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The options; ``--audit`` / ``--json`` belong to the source run (sim with ``both``)."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--source", choices=("sim", "foreign", "both"), default="sim")
    parser.add_argument("--split", choices=sorted(corpus_module.SPLITS), default="test")
    parser.add_argument("--corpus", type=Path, help="default: bench/.corpus/<split>")
    parser.add_argument("--audit", type=Path, help="score this existing audit folder")
    parser.add_argument("--generate-only", action="store_true")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, help="default: <corpus>/detection.json")
    parser.add_argument("--foreign-dir", type=Path, default=DEFAULT_FOREIGN_DIR)
    parser.add_argument("--foreign-output", type=Path, default=DEFAULT_FOREIGN_OUTPUT)
    parser.add_argument("--foreign-audit", type=Path, help="score this existing foreign audit")
    parser.add_argument(
        "--foreign-json", type=Path, help="default: <foreign-output>/../detection.json"
    )
    parser.add_argument("--half", choices=HALVES, help="foreign: only the even / odd logs")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    if args.source == "sim":
        for name in ("foreign_audit", "foreign_json", "half"):
            if getattr(args, name) is not None:
                parser.error(f"--{name.replace('_', '-')} needs --source foreign or both")
    if args.source == "foreign":
        if args.generate_only:
            parser.error("--generate-only generates the sim corpus; not with --source foreign")
        if args.audit is not None and args.foreign_audit is not None:
            parser.error("--audit and --foreign-audit name the same folder with --source foreign")
        args.foreign_audit = args.foreign_audit or args.audit
        args.foreign_json = args.foreign_json or args.json
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    sim = foreign = None
    if args.source in ("sim", "both"):
        sim = run_sim(args)
        if sim is None:  # --generate-only
            return 0
    if args.source in ("foreign", "both"):
        try:
            foreign = run_foreign(args)
        except (ForeignCorpusError, RuntimeError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        print()
        print(format_combined_table(sim, args.split, foreign))
    return 0


def format_corpus(manifest: Mapping[str, Any]) -> str:
    """Counts of generated / skipped cases per kind, with modes, formats and nuisances."""
    lines = [
        f"split {manifest['split']}: {manifest.get('generated', 0)} case(s) generated in "
        f"{manifest.get('generation_seconds', 0)} s this run; all cases took "
        f"{manifest.get('case_seconds_total', 0)} s of generation in total"
    ]
    for kind in corpus_module.KINDS:
        group = [c for c in manifest["cases"] if c["kind"] == kind]
        ok = [c for c in group if c.get("status") == "ok"]
        parts = []
        for label, field_name in (("modes", "mode"), ("formats", "log_format")):
            parts.append(f"{label} {_tally(str(c[field_name]) for c in ok)}")
        parts.append(f"nuisances {_tally(str(c.get('nuisance')) for c in ok if c.get('nuisance'))}")
        steps = [int(c["steps"]) for c in ok]
        mean = sum(steps) / len(steps) if steps else math.nan
        lines.append(
            f"  {kind:<8} {len(ok):>3} ok, {len(group) - len(ok)} skipped, "
            f"{sum(len(c.get('rejected', [])) for c in group)} attempt(s) rejected, "
            f"steps mean {mean:.0f} min {min(steps, default=0)} max {max(steps, default=0)}; "
            + "; ".join(parts)
        )
    for case in manifest["cases"]:
        if case.get("status") != "ok":
            reasons = "; ".join(r["reason"] for r in case.get("rejected", []))
            lines.append(f"  skipped {case['case_id']}: {case.get('error') or reasons}")
    return "\n".join(lines)


def _tally(values: Any) -> str:
    counts: dict[str, int] = {}
    for value in values:
        counts[value] = counts.get(value, 0) + 1
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) or "none"


if __name__ == "__main__":
    sys.exit(main())
