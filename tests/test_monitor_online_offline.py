"""The whole monitor on logs: online == offline, determinism, topic-order invariance, audits.

* Online: messages are pushed one at a time through an EpisodeBuilder as they come out of the
  reader, and each step goes into Monitor.step the moment its action arrives. Offline: the
  EpisodeSource streams the whole log through run_offline. Every field of every StepResult must
  be identical (NaN equal to NaN).
* The same log rewritten with its channels registered in another order (and messages of equal
  log time interleaved in that order) must give identical results.
* The sample logs' audits: what each log holds (its truth file) is what the monitor finds.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer

from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.ingest.load import EpisodeSource
from actfovea_replay.model.episode import EpisodeBuilder, Step
from actfovea_replay.monitor.context import MonitorContext, build_context
from actfovea_replay.monitor.core import Monitor, run_offline
from actfovea_replay.monitor.results import Finding, StepResult

ROOT = Path(__file__).parent.parent
SAMPLES = ROOT / "sample_logs"
CONFIG = ActFoveaConfig()


# -- helpers ---------------------------------------------------------------------------------


def _context(source: EpisodeSource) -> MonitorContext:
    return build_context(
        views=source.views, calibration=source.calibration, policy=source.policy, config=CONFIG
    )


def _difference(a: Any, b: Any, path: str = "$") -> str | None:
    """Where two monitor outputs differ (None when identical; NaN equals NaN)."""
    if type(a) is not type(b):
        return f"{path}: {type(a).__name__} != {type(b).__name__}"
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        for spec in dataclasses.fields(a):
            found = _difference(getattr(a, spec.name), getattr(b, spec.name), f"{path}.{spec.name}")
            if found:
                return found
        return None
    if isinstance(a, Mapping):
        if list(a) != list(b):
            return f"{path}: keys {list(a)} != {list(b)}"
        for key in a:
            found = _difference(a[key], b[key], f"{path}[{key!r}]")
            if found:
                return found
        return None
    if isinstance(a, np.ndarray):
        if a.shape != b.shape or a.dtype != b.dtype:
            return f"{path}: array {a.shape}/{a.dtype} != {b.shape}/{b.dtype}"
        if not np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"):
            return f"{path}: arrays differ"
        return None
    if isinstance(a, tuple | list):
        if len(a) != len(b):
            return f"{path}: length {len(a)} != {len(b)}"
        for index, (x, y) in enumerate(zip(a, b, strict=True)):
            found = _difference(x, y, f"{path}[{index}]")
            if found:
                return found
        return None
    if isinstance(a, float):
        same = (math.isnan(a) and math.isnan(b)) or a == b
        return None if same else f"{path}: {a!r} != {b!r}"
    return None if a == b else f"{path}: {a!r} != {b!r}"


def _assert_same_results(left: Sequence[StepResult], right: Sequence[StepResult]) -> None:
    assert len(left) == len(right), f"{len(left)} steps != {len(right)} steps"
    for a, b in zip(left, right, strict=True):
        found = _difference(a, b, f"step[{a.step}]")
        assert found is None, found


def _finding_dicts(findings: Sequence[Finding]) -> list[dict[str, Any]]:
    return [finding.to_dict() for finding in findings]


@dataclasses.dataclass(frozen=True)
class Run:
    results: tuple[StepResult, ...]
    findings: tuple[Finding, ...]
    notes: tuple[Any, ...]


def _offline_run(path: Path) -> Run:
    """The offline mode: the source streams the whole log into one Monitor."""
    with EpisodeSource(path) as source:
        monitor = Monitor(_context(source), CONFIG)
        results = tuple(monitor.step(step) for step in source.steps(keep_images=True))
        return Run(results, tuple(monitor.findings()), tuple(monitor.notes()))


@functools.cache
def _offline(name: str) -> Run:
    """One offline run per sample log per test session (shared by the tests below)."""
    return _offline_run(SAMPLES / name)


def _online_steps(source: EpisodeSource) -> Iterator[Step]:
    """Steps as an online monitor sees them: one raw message at a time through the builder."""
    builder = EpisodeBuilder(source.views, keep_images=True)
    for raw in source.reader.messages(sorted(source.roles.topic_roles)):
        message = source._convert(raw.topic, raw.data, raw.log_ns, raw.publish_ns, count=False)
        if message is None:
            continue
        step = builder.push(source.roles.topic_roles[raw.topic], message)
        if step is not None:
            yield step


# -- online == offline ----------------------------------------------------------------------

ONLINE_LOGS = ["sim_overlay.mcap", "sim_delay_restamped.mcap", "sim_freeze.bag"]


@pytest.mark.parametrize("name", ONLINE_LOGS)
def test_online_step_by_step_equals_offline(name: str) -> None:
    offline = _offline(name)
    with EpisodeSource(SAMPLES / name) as source:
        monitor = Monitor(_context(source), CONFIG)
        online = []
        for step in _online_steps(source):
            online.append(monitor.step(step))  # each step as soon as its action arrives
        findings = monitor.findings()
        notes = monitor.notes()
    _assert_same_results(online, offline.results)
    assert _finding_dicts(findings) == _finding_dicts(offline.findings)
    assert notes == list(offline.notes)


def test_run_offline_equals_a_step_loop() -> None:
    name = "sim_overlay.mcap"
    with EpisodeSource(SAMPLES / name) as source:
        results = list(run_offline(_context(source), source.steps(keep_images=True), CONFIG))
    _assert_same_results(results, _offline(name).results)


def test_a_prefix_of_the_log_gives_the_same_steps() -> None:
    """A step's output depends only on the steps up to it (no look-ahead)."""
    name = "sim_overlay.mcap"
    full = _offline(name)
    with EpisodeSource(SAMPLES / name) as source:
        monitor = Monitor(_context(source), CONFIG)
        steps = source.steps(keep_images=True)
        prefix = [
            monitor.step(step)
            for _, step in zip(range(len(full.results) // 2), steps, strict=False)
        ]
    _assert_same_results(prefix, full.results[: len(prefix)])


# -- determinism ----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["sim_overlay.mcap", "scripted_reach.mcap"])
def test_two_runs_give_identical_results(name: str) -> None:
    first = _offline(name)
    second = _offline_run(SAMPLES / name)
    _assert_same_results(second.results, first.results)
    assert _finding_dicts(second.findings) == _finding_dicts(first.findings)


# -- invariance to topic order --------------------------------------------------------------

REORDER_LOG = "sim_overlay.mcap"


def _rewrite_mcap(source: Path, target: Path, order: Sequence[str]) -> None:
    """Copy an MCAP with channels registered in ``order`` and equal-time messages in that order."""
    rank = {topic: index for index, topic in enumerate(order)}
    with source.open("rb") as stream:
        reader = make_reader(stream)
        profile = reader.get_header().profile
        metadata = [(record.name, dict(record.metadata)) for record in reader.iter_metadata()]
        records = list(reader.iter_messages(log_time_order=True))
    channels = {channel.topic: (schema, channel) for schema, channel, _ in records}
    assert set(channels) <= set(rank)
    records.sort(key=lambda item: (item[2].log_time, rank[item[1].topic]))
    with target.open("wb") as stream:
        writer = Writer(stream)
        writer.start(profile=profile, library="actfovea-replay tests")
        for name, data in metadata:
            writer.add_metadata(name, data)
        ids: dict[str, int] = {}
        schema_ids: dict[str, int] = {}
        for topic in order:
            if topic not in channels:
                continue
            schema, channel = channels[topic]
            assert schema is not None
            if schema.name not in schema_ids:
                schema_ids[schema.name] = writer.register_schema(
                    name=schema.name, encoding=schema.encoding, data=schema.data
                )
            ids[topic] = writer.register_channel(
                topic=topic,
                message_encoding=channel.message_encoding,
                schema_id=schema_ids[schema.name],
                metadata=dict(channel.metadata),
            )
        for _, channel, message in records:
            writer.add_message(
                channel_id=ids[channel.topic],
                log_time=message.log_time,
                data=message.data,
                publish_time=message.publish_time,
                sequence=message.sequence,
            )
        writer.finish()  # type: ignore[no-untyped-call]


@functools.cache
def _topics(name: str) -> tuple[str, ...]:
    with (SAMPLES / name).open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    return tuple(sorted({channel.topic for channel in summary.channels.values()}))


def _assert_same_as_original(rewritten: Path) -> None:
    original = _offline(REORDER_LOG)
    reordered = _offline_run(rewritten)
    _assert_same_results(reordered.results, original.results)
    assert _finding_dicts(reordered.findings) == _finding_dicts(original.findings)


def test_reversed_topic_order_gives_identical_results(tmp_path: Path) -> None:
    target = tmp_path / REORDER_LOG
    _rewrite_mcap(SAMPLES / REORDER_LOG, target, list(reversed(_topics(REORDER_LOG))))
    assert target.read_bytes() != (SAMPLES / REORDER_LOG).read_bytes()
    _assert_same_as_original(target)


@settings(max_examples=3, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(order=st.permutations(_topics(REORDER_LOG)))
def test_any_topic_order_gives_identical_results(tmp_path: Path, order: list[str]) -> None:
    target = tmp_path / "permuted.mcap"  # rewritten by every example
    _rewrite_mcap(SAMPLES / REORDER_LOG, target, order)
    _assert_same_as_original(target)


# -- the sample logs' audits ----------------------------------------------------------------


def _truth_type(name: str) -> str | None:
    stem = name.removesuffix(".mcap").removesuffix(".bag")
    truth = json.loads((SAMPLES / f"{stem}.truth.json").read_text())
    kind = truth["type"]
    return None if kind in (None, "none") else str(kind)


def _types(name: str) -> list[str]:
    return sorted({finding.type for finding in _offline(name).findings})


def test_sim_freeze_has_a_freeze_finding() -> None:
    findings = [f for f in _offline("sim_freeze.bag").findings if f.type == "freeze"]
    assert findings, _finding_dicts(_offline("sim_freeze.bag").findings)
    assert not findings[0].recoverable


@pytest.mark.parametrize("name", ["sim_clean.mcap", "sim_pause.mcap"])
def test_clean_sample_logs_have_no_finding(name: str) -> None:
    assert _truth_type(name) is None
    assert _offline(name).findings == (), _finding_dicts(_offline(name).findings)


@pytest.mark.parametrize(
    "name",
    [
        "sim_freeze.bag",
        "sim_delay_restamped.mcap",
        "sim_delay_honest",
        "sim_drift.mcap",
        "sim_overlay.mcap",
    ],
)
def test_disturbed_sample_logs_carry_only_their_type(name: str) -> None:
    expected = _truth_type(name)
    assert expected is not None
    assert _types(name) == [expected], _finding_dicts(_offline(name).findings)
