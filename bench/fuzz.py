"""Mutate the sample logs for a given time and audit each mutant: no crash, hang or overrun.

Usage (from the repository root)::

    .venv/bin/python bench/fuzz.py --minutes 10            # the run issue 22 asks for
    .venv/bin/python bench/fuzz.py --seconds 60 --seed 7    # a quick one

Each round takes one sample log (MCAP, ROS 1 bag or rosbag2 directory), applies one mutation
and runs ``actfovea audit`` (sometimes ``info``) on it in a fresh sandbox folder, as a
subprocess with a per-input time limit and a per-input memory limit (peak RSS, polled and
enforced). Mutations:

- ``bitflip``: 1-64 random bits flipped anywhere in the file;
- ``truncate``: the file cut at a random offset;
- ``record_length``: an MCAP record's or a ROS 1 record's length field set to a random,
  off-by-some or huge value;
- ``huge_length``: a declared size inside a record (an MCAP chunk's uncompressed size, a CDR
  sequence length in a message payload) set to a huge value;
- ``drop_messages``: an MCAP rewritten without a random share of its messages;
- ``duplicate_channel``: an MCAP rewritten with a second channel on one topic, carrying
  copies (some corrupted) of its messages;
- ``payload``: an MCAP rewritten with random bytes of some message payloads overwritten.

A round fails when the command exits with a code outside the documented table (0-4), prints a
traceback or "internal error", runs past the time limit, or peaks above the memory limit; when
its input was modified; or when a file outside its output folder was created, changed or
deleted (the sandbox and the sample logs are compared before and after). Failing inputs are
kept in ``--keep`` for replay. The last line is the summary.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import os
import random
import shutil
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "sample_logs"
ACTFOVEA = Path(sys.executable).with_name("actfovea")
DOCUMENTED_EXIT_CODES = frozenset({0, 1, 2, 3, 4})
MCAP_MAGIC = b"\x89MCAP0\r\n"
ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MESSAGE = 0x05
MCAP_CHUNK = 0x06
HUGE_VALUES = (2**31 - 1, 2**32 - 1, 2**40, 2**62, 2**64 - 1)
MB = 1024 * 1024
OUTSIDE = "outside the output folder"


# -- the sample logs ---------------------------------------------------------------------------


def sample_logs() -> list[Path]:
    """The shipped logs: every .mcap and .bag file, and every rosbag2 directory."""
    logs = sorted(p for p in SAMPLES.iterdir() if p.suffix in (".mcap", ".bag"))
    logs += sorted(p for p in SAMPLES.iterdir() if (p / "metadata.yaml").is_file())
    return logs


def tree_state(folder: Path, skip: Path | None = None) -> dict[str, tuple[int, str]]:
    """Relative path -> (size, sha256) of every file below ``folder`` (``skip`` excluded)."""
    state: dict[str, tuple[int, str]] = {}
    for path in sorted(folder.rglob("*")):
        if skip is not None and (path == skip or skip in path.parents):
            continue
        if path.is_file() or path.is_symlink():
            data = path.read_bytes() if path.is_file() else str(path.readlink()).encode()
            state[str(path.relative_to(folder))] = (len(data), hashlib.sha256(data).hexdigest())
        elif path.is_dir():
            state[str(path.relative_to(folder)) + "/"] = (0, "dir")
    return state


def diff_states(before: dict[str, tuple[int, str]], after: dict[str, tuple[int, str]]) -> list[str]:
    """Human-readable created/changed/deleted entries."""
    created = sorted(set(after) - set(before))
    deleted = sorted(set(before) - set(after))
    changed = sorted(k for k in set(before) & set(after) if before[k] != after[k])
    return (
        [f"created {k}" for k in created]
        + [f"deleted {k}" for k in deleted]
        + [f"changed {k}" for k in changed]
    )


# -- mutations -----------------------------------------------------------------------------------


def bitflip(data: bytes, rng: random.Random) -> bytes:
    out = bytearray(data)
    for _ in range(rng.randint(1, 64)):
        position = rng.randrange(len(out))
        out[position] ^= 1 << rng.randrange(8)
    return bytes(out)


def truncate(data: bytes, rng: random.Random) -> bytes:
    return data[: rng.randrange(len(data))]


def mcap_records(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, opcode, length) of the top-level records of an MCAP file."""
    records = []
    offset = len(MCAP_MAGIC)
    while offset + 9 <= len(data) - len(MCAP_MAGIC):
        opcode = data[offset]
        (length,) = struct.unpack_from("<Q", data, offset + 1)
        records.append((offset, opcode, length))
        offset += 9 + length
    return records


def ros1_records(data: bytes) -> list[tuple[int, int]]:
    """(offset of a length field, its value) of every header and data length of a ROS 1 bag."""
    fields = []
    offset = len(ROS1_MAGIC)
    while offset + 4 <= len(data):
        (header,) = struct.unpack_from("<I", data, offset)
        fields.append((offset, header))
        data_at = offset + 4 + header
        if data_at + 4 > len(data):
            break
        (length,) = struct.unpack_from("<I", data, data_at)
        fields.append((data_at, length))
        offset = data_at + 4 + length
    return fields


def _new_length(old: int, rng: random.Random, width_bits: int) -> int:
    choice = rng.randrange(4)
    limit = 2**width_bits - 1
    if choice == 0:
        return rng.choice([v for v in HUGE_VALUES if v <= limit])
    if choice == 1:
        return max(0, min(limit, old + rng.randint(-16, 16)))
    if choice == 2:
        return 0
    return rng.randrange(limit)


def record_length(data: bytes, rng: random.Random) -> bytes:
    out = bytearray(data)
    if data.startswith(MCAP_MAGIC):
        records = mcap_records(data)
        if records:
            offset, _, length = rng.choice(records)
            struct.pack_into("<Q", out, offset + 1, _new_length(length, rng, 64))
            return bytes(out)
    if data.startswith(ROS1_MAGIC):
        fields = ros1_records(data)
        if fields:
            offset, length = rng.choice(fields)
            struct.pack_into("<I", out, offset, _new_length(length, rng, 32))
            return bytes(out)
    return bitflip(data, rng)


def huge_length(data: bytes, rng: random.Random) -> bytes:
    """A declared size inside a record set huge: a chunk's uncompressed size, or (MCAP
    without chunks / other formats) a 4-byte little-endian length somewhere in the file."""
    out = bytearray(data)
    chunks = (
        [r for r in mcap_records(data) if r[1] == MCAP_CHUNK] if data.startswith(MCAP_MAGIC) else []
    )
    if chunks and rng.random() < 0.5:
        offset, _, _ = rng.choice(chunks)
        # Chunk: start u64, end u64, uncompressed_size u64, crc u32, compression, records ...
        struct.pack_into("<Q", out, offset + 9 + 16, rng.choice(HUGE_VALUES))
        return bytes(out)
    position = rng.randrange(max(1, len(out) - 4))
    struct.pack_into("<I", out, position, rng.choice([v for v in HUGE_VALUES if v < 2**32]))
    return bytes(out)


@dataclass
class _Message:
    channel: int
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


def _read_mcap(
    data: bytes,
) -> tuple[object, list[object], list[object], list[_Message], list[object]]:
    from mcap.reader import make_reader

    reader = make_reader(io.BytesIO(data))
    header = reader.get_header()
    summary = reader.get_summary()
    schemas = list(summary.schemas.values()) if summary else []
    channels = list(summary.channels.values()) if summary else []
    messages = [
        _Message(m.channel_id, m.log_time, m.publish_time, m.sequence, bytes(m.data))
        for _, _, m in reader.iter_messages(log_time_order=False)
    ]
    metadata = list(reader.iter_metadata())
    return header, schemas, channels, messages, metadata


def rewrite_mcap(data: bytes, rng: random.Random, how: str) -> bytes:
    """``data`` rewritten (uncompressed) with messages dropped, a duplicated channel or
    corrupted payloads."""
    from mcap.writer import CompressionType, Writer

    header, schemas, channels, messages, metadata = _read_mcap(data)
    stream = io.BytesIO()
    writer = Writer(
        stream, compression=CompressionType.NONE, chunk_size=rng.choice([4096, 65536, 1 << 20])
    )
    writer.start(profile=header.profile, library="actfovea-fuzz")  # type: ignore[attr-defined]
    schema_ids = {s.id: writer.register_schema(s.name, s.encoding, s.data) for s in schemas}  # type: ignore[attr-defined]
    channel_ids = {
        c.id: writer.register_channel(  # type: ignore[attr-defined]
            c.topic,
            c.message_encoding,
            schema_ids.get(c.schema_id, 0),
            dict(c.metadata),  # type: ignore[attr-defined]
        )
        for c in channels
    }
    twin: dict[int, int] = {}
    if how == "duplicate_channel" and channels:
        original = rng.choice(channels)
        twin[original.id] = writer.register_channel(  # type: ignore[attr-defined]
            original.topic,
            original.message_encoding,
            schema_ids.get(original.schema_id, 0),
            {},  # type: ignore[attr-defined]
        )
    share = rng.uniform(0.05, 0.9)
    for message in messages:
        payload = message.data
        if how == "drop_messages" and rng.random() < share:
            continue
        if how == "payload" and payload and rng.random() < share / 4:
            start = rng.randrange(len(payload))
            payload = payload[:start] + rng.randbytes(rng.randint(1, 16)) + payload[start + 16 :]
        if message.channel not in channel_ids:
            continue
        writer.add_message(
            channel_ids[message.channel],
            message.log_time,
            payload,
            message.publish_time,
            message.sequence,
        )
        if message.channel in twin:
            copy = payload if rng.random() < 0.7 else rng.randbytes(len(payload))
            writer.add_message(
                twin[message.channel],
                message.log_time + rng.randint(0, 5),
                copy,
                message.publish_time,
                message.sequence,
            )
    for record in metadata:
        writer.add_metadata(record.name, dict(record.metadata))  # type: ignore[attr-defined]
    writer.finish()
    return stream.getvalue()


MUTATIONS: dict[str, Callable[[bytes, random.Random], bytes]] = {
    "bitflip": bitflip,
    "truncate": truncate,
    "record_length": record_length,
    "huge_length": huge_length,
    "drop_messages": lambda data, rng: rewrite_mcap(data, rng, "drop_messages"),
    "duplicate_channel": lambda data, rng: rewrite_mcap(data, rng, "duplicate_channel"),
    "payload": lambda data, rng: rewrite_mcap(data, rng, "payload"),
}
MCAP_ONLY = frozenset({"drop_messages", "duplicate_channel", "payload"})


# -- one round -----------------------------------------------------------------------------------


@dataclass
class Outcome:
    """What one mutant did."""

    exit_code: int | None
    seconds: float
    peak_mb: float
    failures: list[str] = field(default_factory=list)


def _rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def run_limited(command: list[str], cwd: Path, timeout_s: float, memory_mb: float) -> Outcome:
    """Run ``command``; kill it past ``timeout_s`` or ``memory_mb`` of resident memory."""
    started = time.monotonic()
    process = subprocess.Popen(
        command, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    peak = 0.0
    killed: list[str] = []

    def watch() -> None:
        nonlocal peak
        while process.poll() is None:
            peak = max(peak, _rss_mb(process.pid))
            elapsed = time.monotonic() - started
            if elapsed > timeout_s:
                killed.append(f"hang: still running after {timeout_s:.0f} s")
            elif peak > memory_mb:
                killed.append(f"memory: peak RSS above {memory_mb:.0f} MB")
            if killed:
                os.killpg(process.pid, 9)
                return
            time.sleep(0.05)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    stdout, stderr = process.communicate()
    watcher.join()
    seconds = time.monotonic() - started
    outcome = Outcome(exit_code=process.returncode, seconds=seconds, peak_mb=peak, failures=killed)
    text = stdout.decode("utf-8", "replace") + stderr.decode("utf-8", "replace")
    if not killed and process.returncode not in DOCUMENTED_EXIT_CODES:
        outcome.failures.append(f"crash: exit code {process.returncode}")
    if "Traceback" in text:
        outcome.failures.append("traceback: " + text.strip().splitlines()[-1][:200])
    if "internal error" in text:
        line = next(ln for ln in text.splitlines() if "internal error" in ln)
        outcome.failures.append("internal error: " + line[:200])
    return outcome


def mutate_log(log: Path, target: Path, mutation: str, rng: random.Random) -> None:
    """Write a mutant of ``log`` to ``target`` (a file, or a copied bag directory with one
    of its files mutated)."""
    if log.is_dir():
        shutil.copytree(log, target)
        victim = rng.choice(sorted(p for p in target.iterdir() if p.is_file()))
        victim.write_bytes(MUTATIONS[mutation](victim.read_bytes(), rng))
        return
    target.write_bytes(MUTATIONS[mutation](log.read_bytes(), rng))


def one_round(
    log: Path, mutation: str, rng: random.Random, work: Path, args: argparse.Namespace
) -> Outcome:
    sandbox = Path(tempfile.mkdtemp(prefix="round-", dir=work))
    inputs = sandbox / "in"
    inputs.mkdir()
    mutant = inputs / log.name
    try:
        mutate_log(log, mutant, mutation, rng)
    except Exception as err:  # the mutation itself failed (e.g. an MCAP the rewriter rejects)
        shutil.rmtree(sandbox)
        return Outcome(exit_code=None, seconds=0.0, peak_mb=0.0, failures=[f"skip: {err}"])
    command_name = "info" if rng.random() < args.info_share else "audit"
    out = sandbox / "out" / "sub"
    if command_name == "audit":
        command = [
            str(ACTFOVEA),
            "audit",
            "--jobs",
            "1",
            "--no-progress",
            str(mutant),
            "-o",
            str(out),
        ]
    else:
        command = [str(ACTFOVEA), "info", str(mutant)]
    before = tree_state(sandbox)
    outcome = run_limited(command, sandbox, args.timeout, args.memory_mb)
    after = tree_state(sandbox, skip=sandbox / "out" / "sub")
    stray = [d for d in diff_states(before, after) if d not in ("created out/",)]
    if stray:
        outcome.failures.append(f"{OUTSIDE}: " + "; ".join(stray[:5]))
    if outcome.failures and args.keep is not None:
        kept = args.keep / f"{len(list(args.keep.glob('*')))}-{mutation}-{log.name}"
        shutil.copytree(inputs, kept)
        (kept / "FAILURES.txt").write_text("\n".join([" ".join(command), *outcome.failures]) + "\n")
    shutil.rmtree(sandbox, ignore_errors=True)
    return outcome


# -- the run -------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    span = parser.add_mutually_exclusive_group()
    span.add_argument("--minutes", type=float, help="how long to fuzz (default 10)")
    span.add_argument("--seconds", type=float, help="how long to fuzz, in seconds")
    parser.add_argument("--seed", type=int, default=22)
    parser.add_argument("--timeout", type=float, default=30.0, help="per-input time limit (s)")
    parser.add_argument("--memory-mb", type=float, default=1024.0, help="per-input peak RSS limit")
    parser.add_argument(
        "--info-share", type=float, default=0.2, help="share of rounds running info"
    )
    parser.add_argument("--keep", type=Path, help="folder to keep failing inputs in")
    args = parser.parse_args(argv)
    duration = args.seconds if args.seconds is not None else 60.0 * (args.minutes or 10.0)
    if args.keep is not None:
        args.keep.mkdir(parents=True, exist_ok=True)
    rng = random.Random(args.seed)
    logs = sample_logs()
    samples_before = tree_state(SAMPLES)
    tried: Counter[str] = Counter()
    codes: Counter[str] = Counter()
    failures: Counter[str] = Counter()
    skipped = 0
    slowest = 0.0
    heaviest = 0.0
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="actfovea-fuzz-") as scratch:
        work = Path(scratch)
        while time.monotonic() - started < duration:
            log = rng.choice(logs)
            options = [m for m in MUTATIONS if log.suffix == ".mcap" or m not in MCAP_ONLY]
            mutation = rng.choice(options)
            outcome = one_round(log, mutation, rng, work, args)
            if outcome.exit_code is None and outcome.failures[0].startswith("skip"):
                skipped += 1
                continue
            tried[mutation] += 1
            codes[str(outcome.exit_code)] += 1
            slowest = max(slowest, outcome.seconds)
            heaviest = max(heaviest, outcome.peak_mb)
            for failure in outcome.failures:
                kind = failure.split(":", 1)[0]
                failures[kind] += 1
                print(f"FAIL {mutation} {log.name}: {failure}", flush=True)
    modified = diff_states(samples_before, tree_state(SAMPLES))
    for entry in modified:
        print(f"FAIL sample logs: {entry}")
    elapsed = time.monotonic() - started
    total = sum(tried.values())
    mutations = ", ".join(f"{k}={v}" for k, v in sorted(tried.items()))
    exit_codes = ", ".join(f"{k}:{v}" for k, v in sorted(codes.items()))
    bad = sum(failures.values()) + len(modified)
    print(
        f"fuzz: {total} inputs in {elapsed:.0f} s (seed {args.seed}; {mutations}; {skipped} "
        f"skipped); exit codes {{{exit_codes}}}; crashes {failures['crash']}, tracebacks "
        f"{failures['traceback']}, internal errors {failures['internal error']}, hangs "
        f"{failures['hang']} (>{args.timeout:.0f} s), memory overruns {failures['memory']} "
        f"(>{args.memory_mb:.0f} MB), files outside the output {failures[OUTSIDE]}, "
        f"sample logs modified {len(modified)}; slowest {slowest:.1f} s, peak RSS "
        f"{heaviest:.0f} MB; {'OK' if bad == 0 else 'FAILED'}"
    )
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
