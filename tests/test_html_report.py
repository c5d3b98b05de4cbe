"""The static HTML report: the pure page renderer, the thumbnails, and the pages in Chromium."""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass, field
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import pytest

from actfovea_replay.commands.audit import audit_logs
from actfovea_replay.ingest.load import LoadOptions
from actfovea_replay.viz.html_report import (
    INDEX_FILE,
    PAGE_FILE,
    PLOT_MAX_POINTS,
    THUMBNAIL_MIN_WIDTH_PX,
    render_log_page,
    render_thumbnails,
    write_html_reports,
)
from actfovea_replay.viz.scene import AuditResults

ROOT = Path(__file__).parent.parent
OVERLAY_LOG = ROOT / "sample_logs" / "sim_overlay.mcap"
CLEAN_LOG = ROOT / "sample_logs" / "sim_clean.mcap"
CHROMIUM = Path("/usr/bin/chromium")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
T0_NS = 1_700_000_000_000_000_000
STEP_NS = 50_000_000


# -- an HTML probe: what the tests look for, parsed rather than matched as text ---------------


@dataclass
class _Probe(HTMLParser):
    """Counts the elements the tests check (tags lower-cased, classes split)."""

    ids: set[str] = field(default_factory=set)
    finding_rows: int = 0
    finding_spans: int = 0
    data_images: int = 0
    paths: list[str] = field(default_factory=list)
    links: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        HTMLParser.__init__(self)

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = {name: value or "" for name, value in attrs}
        classes = values.get("class", "").split()
        if "id" in values:
            self.ids.add(values["id"])
        if tag == "tr" and "finding" in classes:
            self.finding_rows += 1
        if tag == "rect" and "finding-span" in classes:
            self.finding_spans += 1
        if tag == "img" and values.get("src", "").startswith("data:image/png;base64,"):
            self.data_images += 1
        if tag == "path" and "series" in classes:
            self.paths.append(values.get("d", ""))
        if tag == "a":
            self.links.append(values.get("href", ""))

    handle_startendtag = handle_starttag


def _probe(text: str) -> _Probe:
    probe = _Probe()
    probe.feed(text)
    probe.close()
    return probe


# -- synthetic audit results ------------------------------------------------------------------


def _finding(kind: str, start: int, end: int, **evidence: Any) -> dict[str, Any]:
    return {
        "type": kind,
        "start_step": start,
        "end_step": end,
        "start_ns": str(T0_NS + start * STEP_NS),
        "end_ns": str(T0_NS + end * STEP_NS),
        "confirmed_step": start + 2,
        "cameras": ["cam"],
        "confidence": 0.4567891,
        "recoverable": kind != "freeze",
        "evidence": evidence,
    }


def _results(
    findings: list[dict[str, Any]], *, steps: int = 40, name: str = "synthetic.mcap"
) -> AuditResults:
    index = np.arange(steps, dtype=np.int64)
    table = pd.DataFrame(
        {
            "step": index,
            "t_ns": T0_NS + index * STEP_NS,
            "risk": np.linspace(0.05, 0.8, steps),
            "cam.consistency": np.linspace(1.0, 0.4, steps),
        }
    )
    report = {
        "log": {"name": name, "format": "mcap", "content_hash": "sha256:" + "0" * 64},
        "verdict": "disturbed" if findings else "clean",
        "steps": {
            "count": steps,
            "invalid": 0,
            "first_ns": str(T0_NS),
            "last_ns": str(T0_NS + (steps - 1) * STEP_NS),
        },
        "cameras": [{"view": "cam"}],
        "findings": findings,
        "notes": [],
        "problems": [],
    }
    return AuditResults(slug="synthetic", report=report, steps=table)


def _png(width: int = 8, height: int = 6) -> bytes:
    image = np.zeros((height, width, 3), dtype=np.uint8)
    image[:, : width // 2] = (200, 30, 30)
    ok, encoded = cv2.imencode(".png", image)
    assert ok
    return bytes(encoded.tobytes())


TWO_FINDINGS = [
    _finding("overlay", 5, 20, regions={"cam": [1, 2, 5, 6]}, steps_in_state=15),
    _finding("delay", 25, 39, lag_frames=3, steps_in_state=14),
]


def test_page_without_findings_has_the_timeline_and_no_rows() -> None:
    text = render_log_page(_results([]), {})
    probe = _probe(text)
    assert text.startswith("<!DOCTYPE html>")
    assert "<title>synthetic.mcap \u2014 clean</title>" in text
    assert "risk-timeline" in probe.ids
    assert probe.finding_rows == 0
    assert probe.finding_spans == 0
    assert probe.data_images == 0
    assert "No findings" in text
    # R_t and the camera's consistency are both drawn.
    assert len(probe.paths) == 2


def test_page_with_two_findings_has_a_row_a_span_and_thumbnails_each() -> None:
    thumbnails = {0: {"cam": _png()}}
    text = render_log_page(_results(TWO_FINDINGS), thumbnails)
    probe = _probe(text)
    assert "<title>synthetic.mcap \u2014 disturbed</title>" in text
    assert probe.finding_rows == 2
    assert probe.finding_spans == 2
    assert "risk-timeline" in probe.ids
    assert {"finding-1", "finding-2"} <= probe.ids
    assert probe.data_images == 1
    assert base64.b64encode(_png()).decode("ascii") in text
    assert "no camera frame" in text  # the second finding has no thumbnail
    # Times are seconds since the first step, with fixed decimals; confidence likewise.
    assert '<td class="num">0.250</td>' in text
    assert '<td class="num">1.950</td>' in text
    assert '<td class="num">0.457</td>' in text
    assert "regions: cam [1, 2, 5, 6]; steps_in_state: 15" in text
    assert "lag_frames: 3; steps_in_state: 14" in text
    assert ">1: overlay</text>" in text
    assert ">2: delay</text>" in text


def test_page_is_deterministic_and_self_contained() -> None:
    first = render_log_page(_results(TWO_FINDINGS), {0: {"cam": _png()}})
    second = render_log_page(_results(TWO_FINDINGS), {0: {"cam": _png()}})
    assert first == second
    for reference in ("http://", "https://", "<script", "<link", "file:", "@import"):
        # The SVG namespace is the only URL, and it is an identifier, not a fetch.
        assert reference not in first.replace('xmlns="http://www.w3.org/2000/svg"', "")
    for absolute in (str(ROOT), str(Path.cwd()), str(Path.home())):
        assert absolute not in first


def test_page_escapes_text_from_the_log() -> None:
    text = render_log_page(_results([], name="<script>alert(1)</script>.mcap"), {})
    assert "<script>" not in text
    assert "&lt;script&gt;" in text


def test_nan_risk_breaks_the_line() -> None:
    results = _results([])
    risk = results.steps["risk"].to_numpy(dtype=np.float64).copy()
    risk[10:15] = np.nan
    results.steps["risk"] = risk
    paths = _probe(render_log_page(results, {})).paths
    assert paths[0].count("M") == 2


def test_long_logs_are_binned() -> None:
    results = _results([_finding("freeze", 100, 49_000)], steps=50_000)
    probe = _probe(render_log_page(results, {}))
    assert probe.finding_spans == 1
    for path in probe.paths:
        assert 0 < path.count(" ") // 2 <= PLOT_MAX_POINTS + 2


def test_failed_log_is_listed_without_a_page(tmp_path: Path) -> None:
    (tmp_path / "broken").mkdir()
    stale = tmp_path / "broken" / PAGE_FILE
    stale.write_text("stale", encoding="utf-8")
    summary = {
        "logs": [{"slug": "broken", "log": "broken.mcap", "verdict": "failed", "error": "x"}]
    }
    (tmp_path / "summary.json").write_text(json.dumps(summary), encoding="utf-8")
    write_html_reports(tmp_path, [(tmp_path / "broken.mcap", "broken")], LoadOptions())
    assert not stale.exists()
    index = (tmp_path / INDEX_FILE).read_text(encoding="utf-8")
    assert "broken.mcap" in index
    assert "failed" in index
    assert _probe(index).links == []


# -- the sample logs, audited, rendered, and opened in headless Chromium ----------------------


@pytest.fixture(scope="module")
def audited(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The overlay and clean sample logs audited, with their HTML pages written."""
    audit_dir = tmp_path_factory.mktemp("audit")
    options = LoadOptions()
    run = audit_logs([OVERLAY_LOG, CLEAN_LOG], audit_dir, options)
    assert all(result.outcome is not None for result in run.results)
    write_html_reports(audit_dir, [(r.path, r.slug) for r in run.results], options)
    yield audit_dir


def _chromium() -> Path:
    found = CHROMIUM if CHROMIUM.is_file() else None
    if found is None and (which := shutil.which("chromium")) is not None:
        found = Path(which)
    if found is None:
        if os.environ.get("CI") == "true":
            pytest.fail("chromium is not installed; `make test` installs it (Debian: chromium)")
        pytest.skip("chromium is not installed (apt-get install chromium); CI=true would fail")
    return found


def _run_chromium(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    home = tmp_path / "home"
    home.mkdir(exist_ok=True)
    command = [
        str(_chromium()),
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={tmp_path / 'profile'}",
        *args,
    ]
    result = subprocess.run(
        command,
        capture_output=True,
        text=True,
        check=False,
        timeout=180,
        env={**os.environ, "HOME": str(home)},
    )
    assert result.returncode == 0, result.stderr[-2000:]
    return result


def test_sample_pages_are_written_and_deterministic(audited: Path) -> None:
    pages = {
        slug: (audited / slug / PAGE_FILE).read_bytes() for slug in ("sim_overlay", "sim_clean")
    }
    index = (audited / INDEX_FILE).read_bytes()
    write_html_reports(
        audited,
        [(OVERLAY_LOG, "sim_overlay"), (CLEAN_LOG, "sim_clean")],
        LoadOptions(),
    )
    for slug, page in pages.items():
        assert (audited / slug / PAGE_FILE).read_bytes() == page
        text = page.decode("utf-8")
        for absolute in (str(audited), str(ROOT), str(Path.home())):
            assert absolute not in text
    assert (audited / INDEX_FILE).read_bytes() == index
    links = _probe(index.decode("utf-8")).links
    assert links == ["sim_clean/report.html", "sim_overlay/report.html"]
    assert not list(audited.rglob(".*"))  # no temporary file left behind


def test_overlay_thumbnails_show_every_camera(audited: Path) -> None:
    results = AuditResults.load(audited / "sim_overlay")
    assert [f["type"] for f in results.findings] == ["overlay"]
    thumbnails = render_thumbnails(results, OVERLAY_LOG, LoadOptions())
    assert set(thumbnails) == {0}
    assert set(thumbnails[0]) == set(results.views)
    for png in thumbnails[0].values():
        assert png.startswith(PNG_SIGNATURE)
        image = cv2.imdecode(np.frombuffer(png, dtype=np.uint8), cv2.IMREAD_COLOR)
        assert image is not None
        assert image.shape[1] >= THUMBNAIL_MIN_WIDTH_PX
    assert render_thumbnails(results, OVERLAY_LOG, LoadOptions()) == thumbnails
    assert (
        render_thumbnails(AuditResults.load(audited / "sim_clean"), CLEAN_LOG, LoadOptions()) == {}
    )


@pytest.mark.parametrize("slug", ["sim_overlay", "sim_clean"])
def test_chromium_renders_the_page(audited: Path, tmp_path: Path, slug: str) -> None:
    page = audited / slug / PAGE_FILE
    report = json.loads((audited / slug / "report.json").read_text(encoding="utf-8"))
    dom = _run_chromium(tmp_path, "--dump-dom", page.as_uri()).stdout
    probe = _probe(dom)
    assert "risk-timeline" in probe.ids
    assert probe.finding_rows == len(report["findings"])
    assert probe.finding_spans == len(report["findings"])
    if report["findings"]:
        assert probe.data_images >= 1

    screenshot = tmp_path / "report.png"
    _run_chromium(tmp_path, f"--screenshot={screenshot}", "--window-size=1200,1600", page.as_uri())
    data = screenshot.read_bytes()
    assert data.startswith(PNG_SIGNATURE)
    assert len(data) > 20_000
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    assert image is not None
    assert image.shape[:2] == (1600, 1200)
    # Not a blank page: many distinct colours (text, plot, badges, frames).
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 50


def test_chromium_renders_the_index(audited: Path, tmp_path: Path) -> None:
    dom = _run_chromium(tmp_path, "--dump-dom", (audited / INDEX_FILE).as_uri()).stdout
    probe = _probe(dom)
    assert "logs" in probe.ids
    assert probe.links == ["sim_clean/report.html", "sim_overlay/report.html"]


def test_audit_html_writes_a_page_per_log_and_the_index(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from actfovea_replay.cli import main

    out = tmp_path / "audit"
    result = CliRunner().invoke(main, ["audit", str(OVERLAY_LOG), "--html", "-o", str(out)])
    assert result.exit_code == 0, result.output
    index = (out / INDEX_FILE).read_text(encoding="utf-8")
    assert 'href="sim_overlay/report.html"' in index
    page = (out / "sim_overlay" / PAGE_FILE).read_text(encoding="utf-8")
    assert page.count('class="finding"') == len(
        json.loads((out / "sim_overlay" / "report.json").read_text())["findings"]
    )
