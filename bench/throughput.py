"""Audit throughput: steps/s, peak RSS and the decode floor by log length; batch speedups.

Prints, in one run:

1. For scripted Panda reach logs (two JPEG cameras at 20 Hz) of growing length (``--factors``
   times ``--base-steps``) and each image size (``--sizes``): the audit's steps/s and its
   multiple of real time, the audit's peak RSS, the decode floor (the same log read and every
   image decoded, nothing else) and the ratio of audit time to it. Then how steps/s and peak RSS
   at the longest length compare with the shortest (cost linear in length: steps/s within 15%,
   RSS within 20%). The simulated sample logs (``sample_logs/sim_*``) are measured the same way.
2. For a batch of ``--batch`` logs of ``--batch-steps`` steps each (different seeds): the wall
   time of a serial audit, of ``--jobs`` worker processes and of the Ray engine on a local
   cluster of ``--jobs`` CPUs, the speedups over serial, and whether their summaries match.

Every audit and every decode runs ``--repeats`` times (default 3), each in a fresh interpreter, so
its peak RSS (VmHWM) is its own and no cache carries over; the tables show the median time. The
runs of the logs compared with each other go round-robin, so the machine's speed drifting
during the run lands on all of them alike.
3. With ``--corpus DIR``, only this: ``actfovea audit`` of every log in DIR with ``--jobs``,
   wall time per run, round-robin with the same audit by an older tree (``--baseline-tree``, a
   ``git worktree`` of an older commit, run with this venv on ``PYTHONPATH``) when given, and
   the decode floor of the same logs (one process reads every message and decodes every new
   frame, nothing else: its wall and CPU time).

Figures only, no assertions; docs/performance.md shows a run.

    .venv/bin/python bench/throughput.py                       # the full run (about 13 minutes)
    .venv/bin/python bench/throughput.py --base-steps 60 --factors 1 2 --sizes 128 \\
        --batch 3 --batch-steps 100 --repeats 1                # a quick smoke run
    .venv/bin/python bench/throughput.py --corpus ../shared/foreign-corpus/logs \\
        --baseline-tree /tmp/perf_old --repeats 3              # the foreign corpus, old vs now
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

CONTROL_HZ = 20.0
REPO = Path(__file__).resolve().parents[1]

_PEAK = """
def _peak_mib():
    from pathlib import Path
    import resource
    status = Path("/proc/self/status")
    lines = status.read_text().splitlines() if status.exists() else []
    hwm = [int(line.split()[1]) for line in lines if line.startswith("VmHWM:")]
    return (hwm[0] if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) / 1024
"""

# Child: audit one log serially (one core), print steps, seconds, peak RSS.
_AUDIT = (
    _PEAK
    + """
import json, sys, time
from pathlib import Path
from actfovea_replay.commands.audit import audit_logs
from actfovea_replay.commands.engines import SerialEngine
log, out = Path(sys.argv[1]), Path(sys.argv[2])
start = time.perf_counter()
run = audit_logs([log], out, engine=SerialEngine(), force=True)
seconds = time.perf_counter() - start
(result,) = run.results
if result.error is not None:
    raise SystemExit(f"audit failed: {result.error.one_line()}")
steps = result.outcome.report["steps"]["count"]
print(json.dumps({"steps": steps, "seconds": seconds, "peak_rss_mib": _peak_mib()}))
"""
)

# Child: the decode floor, the same log read step by step with every new image decoded once.
_DECODE = (
    _PEAK
    + """
import json, sys, time
from pathlib import Path
from actfovea_replay.ingest.load import EpisodeSource
log = Path(sys.argv[1])
start = time.perf_counter()
steps = frames = 0
with EpisodeSource(log) as source:
    last = {}
    for step in source.steps(keep_images=True):
        steps += 1
        for view, image in step.images.items():
            if image is not None and last.get(view) != image.stamps.log_ns:
                last[view] = image.stamps.log_ns
                image.rgb()
                frames += 1
seconds = time.perf_counter() - start
figures = {"steps": steps, "frames": frames, "seconds": seconds, "peak_rss_mib": _peak_mib()}
print(json.dumps(figures))
"""
)

# Child: a whole batch with one engine; prints seconds and the summary's hash.
_BATCH = """
import hashlib, json, sys, time
from pathlib import Path
from actfovea_replay.commands.audit import audit_logs
from actfovea_replay.commands.engines import ProcessPoolEngine, RayEngine, SerialEngine
engine_name, jobs, out, logs = sys.argv[1], int(sys.argv[2]), Path(sys.argv[3]), sys.argv[4:]
engine = {"serial": lambda: SerialEngine(), "pool": lambda: ProcessPoolEngine(jobs=jobs),
          "ray": lambda: RayEngine(num_cpus=jobs)}[engine_name]()
start = time.perf_counter()
run = audit_logs([Path(p) for p in logs], out, engine=engine, force=True)
seconds = time.perf_counter() - start
summary = (out / "summary.json").read_bytes()
print(json.dumps({"seconds": seconds, "logs": len(run.results),
                  "failed": sum(r.error is not None for r in run.results),
                  "summary_sha256": hashlib.sha256(summary).hexdigest()}))
"""

# Child: write one scripted log.
_WRITE = """
import sys
from pathlib import Path
from actfovea_replay.ingest.readers.base import LogFormat
from actfovea_replay.samples.scripted import write_scripted_log
write_scripted_log(Path(sys.argv[1]), LogFormat.MCAP, seed=int(sys.argv[2]),
                   steps=int(sys.argv[3]), image_size=int(sys.argv[4]))
"""


def _child(code: str, *args: str) -> dict[str, Any]:
    environment = {**os.environ, "PYTHONHASHSEED": "0"}
    completed = subprocess.run(
        [sys.executable, "-c", code, *args],
        check=True,
        capture_output=True,
        text=True,
        cwd=REPO,
        env=environment,
    )
    figures: dict[str, Any] = json.loads(completed.stdout.strip().splitlines()[-1])
    return figures


def write_logs(specs: Sequence[tuple[Path, int, int, int]], workers: int) -> None:
    """Write scripted logs (path, seed, steps, image size), ``workers`` at a time."""
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        list(
            pool.map(
                lambda spec: subprocess.run(
                    [sys.executable, "-c", _WRITE, str(spec[0]), *map(str, spec[1:])],
                    check=True,
                    cwd=REPO,
                ),
                specs,
            )
        )


def measure(logs: Sequence[Path], scratch: Path, repeats: int) -> list[dict[str, Any]]:
    """Audit and decode figures of each of ``logs``: the median of ``repeats`` runs of each,
    every run in a fresh interpreter, and the largest peak RSS of the audit runs.

    This machine's speed drifts by 10-15% from minute to minute, so one run says little, and
    the runs go round-robin (every log once per round, audit then decode): a slow spell then
    lands on every log of the comparison instead of on whichever was being measured."""
    audits: dict[Path, list[dict[str, Any]]] = {log: [] for log in logs}
    decodes: dict[Path, list[dict[str, Any]]] = {log: [] for log in logs}
    for _ in range(repeats):
        for log in logs:
            audits[log].append(_child(_AUDIT, str(log), str(scratch / f"audit-{log.stem}")))
            decodes[log].append(_child(_DECODE, str(log)))
    rows = []
    for log in logs:
        audit_s = statistics.median(run["seconds"] for run in audits[log])
        decode_s = statistics.median(run["seconds"] for run in decodes[log])
        steps = audits[log][0]["steps"]
        steps_per_s = steps / audit_s
        rows.append(
            {
                "log": log.name,
                "steps": steps,
                "audit_s": audit_s,
                "audit_runs_s": [run["seconds"] for run in audits[log]],
                "steps_per_s": steps_per_s,
                "real_time_x": steps_per_s / CONTROL_HZ,
                "peak_rss_mib": max(run["peak_rss_mib"] for run in audits[log]),
                "decode_s": decode_s,
                "decode_runs_s": [run["seconds"] for run in decodes[log]],
                "decode_rss_mib": max(run["peak_rss_mib"] for run in decodes[log]),
                "floor_ratio": audit_s / decode_s,
            }
        )
    return rows


# Child: the decode floor of many logs in one process; prints wall and CPU seconds.
_CORPUS_DECODE = """
import json, sys, time
from pathlib import Path
from actfovea_replay.ingest.load import EpisodeSource
wall, cpu = time.perf_counter(), time.process_time()
frames = 0
for log in sys.argv[1:]:
    with EpisodeSource(Path(log)) as source:
        last = {}
        for step in source.steps(keep_images=True):
            for view, image in step.images.items():
                if image is not None and last.get(view) != image.stamps.log_ns:
                    last[view] = image.stamps.log_ns
                    image.rgb()
                    frames += 1
print(json.dumps({"seconds": time.perf_counter() - wall, "cpu_s": time.process_time() - cpu,
                  "frames": frames}))
"""


def corpus_logs(folder: Path) -> list[Path]:
    """The logs of a corpus folder: its files and rosbag2 directories, not the YAML sidecars."""
    return sorted(
        path for path in folder.iterdir() if path.suffix not in (".yaml", ".yml", ".json")
    )


def _corpus_audit(tree: Path, logs: Sequence[Path], out: Path, jobs: int) -> float:
    """Wall seconds of ``actfovea audit LOGS -o OUT --jobs JOBS --force`` with ``tree`` first on
    ``PYTHONPATH`` (run from ``out``'s parent, so no other tree is imported from the cwd)."""
    environment = {**os.environ, "PYTHONHASHSEED": "0", "PYTHONPATH": str(tree)}
    command = [sys.executable, "-c", "from actfovea_replay.cli import main; main()", "audit"]
    arguments = [*map(str, logs), "-o", str(out), "--jobs", str(jobs), "--force"]
    start = time.perf_counter()
    completed = subprocess.run(
        [*command, *arguments], check=False, capture_output=True, cwd=out.parent, env=environment
    )
    seconds = time.perf_counter() - start
    if completed.returncode not in (0, 3, 4):  # 3: degraded input, 4: --fail-on
        raise SystemExit(f"audit with {tree} failed: {completed.stderr.decode()[-400:]}")
    return seconds


def measure_corpus(
    folder: Path, baseline: Path | None, jobs: int, repeats: int, scratch: Path
) -> dict[str, Any]:
    """The corpus audit now (and with ``baseline``), alternating, ``repeats`` rounds, then
    the decode floor."""
    logs = corpus_logs(folder)
    trees = {"now": REPO, **({"baseline": baseline.resolve()} if baseline else {})}
    runs: dict[str, list[float]] = {name: [] for name in trees}
    for round_ in range(repeats):
        # Alternate which tree goes first, so neither always meets the same machine state.
        order = list(trees) if round_ % 2 else list(reversed(trees))
        for name in order:
            runs[name].append(_corpus_audit(trees[name], logs, scratch / f"corpus-{name}", jobs))
    floor = _child(_CORPUS_DECODE, *map(str, logs))
    return {"logs": len(logs), "jobs": jobs, "runs_s": runs, "decode_floor": floor}


def _table(rows: Sequence[dict[str, Any]], title: str) -> str:
    header = (
        "| log | size | steps | audit s | steps/s | x real time | peak RSS MiB | decode s | "
        "audit / decode |\n|---|---|---|---|---|---|---|---|---|"
    )
    lines = [f"### {title}", "", header]
    for row in rows:
        lines.append(
            f"| {row['log']} | {row.get('size', '-')} | {row['steps']} | {row['audit_s']:.1f} | "
            f"{row['steps_per_s']:.0f} | {row['real_time_x']:.1f} | {row['peak_rss_mib']:.0f} | "
            f"{row['decode_s']:.2f} | {row['floor_ratio']:.1f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--base-steps", type=int, default=600, help="1x length (30 s at 20 Hz)")
    parser.add_argument("--factors", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 256])
    parser.add_argument("--batch", type=int, default=20, help="logs in the batch")
    parser.add_argument("--batch-steps", type=int, default=1200, help="60 s at 20 Hz")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--no-ray", action="store_true", help="skip the Ray engine")
    parser.add_argument("--no-samples", action="store_true", help="skip sample_logs/sim_*")
    parser.add_argument("--json", type=Path, help="also write every figure as JSON here")
    parser.add_argument(
        "--repeats", type=int, default=3, help="runs per audit and decode (the median is shown)"
    )
    parser.add_argument(
        "--corpus", type=Path, help="only audit this folder's logs (section 3 of the docstring)"
    )
    parser.add_argument(
        "--baseline-tree", type=Path, help="with --corpus: an older source tree to compare"
    )
    args = parser.parse_args(argv)
    if args.corpus is not None:
        with tempfile.TemporaryDirectory(prefix="actfovea-corpus-") as folder:
            figures = measure_corpus(
                args.corpus, args.baseline_tree, args.jobs, args.repeats, Path(folder)
            )
        print(f"machine: {platform.platform()}, {os.cpu_count()} cores, load {os.getloadavg()}")
        print(f"{figures['logs']} logs of {args.corpus}, actfovea audit --jobs {args.jobs}")
        for name, runs in figures["runs_s"].items():
            shown = ", ".join(f"{run:.1f}" for run in runs)
            print(f"  {name}: median {statistics.median(runs):.1f} s (runs: {shown})")
        floor = figures["decode_floor"]
        print(
            f"  decode floor (one process, {floor['frames']} frames): "
            f"{floor['seconds']:.1f} s wall, {floor['cpu_s']:.1f} s CPU"
        )
        if args.json is not None:
            args.json.write_text(json.dumps(figures, indent=2, sort_keys=True) + "\n")
        return 0

    python = platform.python_version()
    print(f"machine: {platform.platform()}, {os.cpu_count()} cores, Python {python}")
    print(f"audit and decode times: the median of {args.repeats} runs each")
    results: dict[str, Any] = {"lengths": [], "samples": [], "batch": {}}
    with tempfile.TemporaryDirectory(prefix="actfovea-throughput-") as folder:
        scratch = Path(folder)
        specs = [
            (scratch / f"reach-{size}px-{factor}x.mcap", 0, args.base_steps * factor, size)
            for size in args.sizes
            for factor in args.factors
        ]
        write_logs(specs, args.jobs)
        for size in args.sizes:
            logs = [scratch / f"reach-{size}px-{factor}x.mcap" for factor in args.factors]
            rows = measure(logs, scratch, args.repeats)
            for row, factor in zip(rows, args.factors, strict=True):
                row.update(size=size, factor=factor)
            results["lengths"].extend(rows)
            print()
            print(_table(rows, f"Scripted reach, two {size} px cameras, by length"))
            first, last = rows[0], rows[-1]
            print(
                f"\n{last['factor']}x against {first['factor']}x: steps/s "
                f"{100 * (last['steps_per_s'] / first['steps_per_s'] - 1):+.1f}%, peak RSS "
                f"{100 * (last['peak_rss_mib'] / first['peak_rss_mib'] - 1):+.1f}%"
            )
        if not args.no_samples:
            samples = [
                *sorted((REPO / "sample_logs").glob("sim_*.mcap")),
                REPO / "sample_logs" / "sim_freeze.bag",
                REPO / "sample_logs" / "sim_delay_honest",
            ]
            rows = measure(samples, scratch, args.repeats)
            results["samples"] = rows
            print()
            print(_table(rows, "Simulated sample logs (two 128 px cameras)"))

        batch_specs = [
            (scratch / f"batch-{seed:02d}.mcap", seed, args.batch_steps, 128)
            for seed in range(args.batch)
        ]
        write_logs(batch_specs, args.jobs)
        logs = [str(spec[0]) for spec in batch_specs]
        engines = ["serial", "pool"] + ([] if args.no_ray else ["ray"])
        figures = {
            name: _child(_BATCH, name, str(args.jobs), str(scratch / f"batch-{name}"), *logs)
            for name in engines
        }
        results["batch"] = figures
        serial = figures["serial"]["seconds"]
        print(
            f"\n### Batch: {args.batch} logs of {args.batch_steps} steps "
            f"({args.batch_steps / CONTROL_HZ:.0f} s each), 128 px\n"
        )
        print("| engine | wall s | speedup over serial | failed | summary equals serial |")
        print("|---|---|---|---|---|")
        for name, row in figures.items():
            label = {
                "serial": "serial",
                "pool": f"--jobs {args.jobs}",
                "ray": f"ray ({args.jobs} CPUs)",
            }[name]
            same = row["summary_sha256"] == figures["serial"]["summary_sha256"]
            print(
                f"| {label} | {row['seconds']:.1f} | {serial / row['seconds']:.2f}x | "
                f"{row['failed']} | {'yes' if same else 'NO'} |"
            )
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
