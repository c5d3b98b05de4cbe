"""Audit memory and speed: peak RSS and steps/s of ``actfovea audit`` on long two-camera logs.

Writes scripted Panda reach logs (two 128 px JPEG cameras at 20 Hz) of each length into a
temporary folder, audits each in a fresh interpreter and prints the figures. The peak RSS is that
interpreter's VmHWM, so it belongs to the audit alone (log reading, monitor, step table, report
and Parquet writing), not to the log generation (ru_maxrss would start at the parent's peak).

The default lengths are 600 steps (30 s) and 12,000 steps (10 minutes); issue 4 asks for a peak
RSS under 500 MB on the 10-minute log, and a peak that does not grow with the log's length
shows that memory is bounded by the monitor's history windows. Figures only, no assertions.

    .venv/bin/python bench/audit_memory.py [--steps 600 12000] [--format mcap] [--seed 0]

Generating the 12,000-step log takes about a minute; the audit time depends on the monitor.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from actfovea_replay.ingest.readers.base import LogFormat

CONTROL_HZ = 20.0
SUFFIX = {LogFormat.MCAP: ".mcap", LogFormat.ROS1: ".bag"}

# Runs in the child: audit one log into a folder, print steps, seconds and the child's peak RSS.
_CHILD = """
import json, resource, sys, time
from pathlib import Path
from actfovea_replay.commands.audit import audit_logs
log, out = Path(sys.argv[1]), Path(sys.argv[2])
start = time.perf_counter()
run = audit_logs([log], out)
seconds = time.perf_counter() - start
(result,) = run.results
if result.error is not None:
    raise SystemExit(f"audit failed: {result.error.one_line()}")
steps = result.outcome.report["steps"]["count"]
# VmHWM belongs to this process image alone; ru_maxrss would inherit the parent's peak at fork.
status = Path("/proc/self/status")
lines = status.read_text().splitlines() if status.exists() else []
hwm = [int(line.split()[1]) for line in lines if line.startswith("VmHWM:")]
peak_kib = hwm[0] if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"steps": steps, "seconds": seconds, "peak_rss_mib": peak_kib / 1024}))
"""

# Runs in another child, so the parent stays small (a child's ru_maxrss starts at the parent's).
_WRITE = """
import sys
from pathlib import Path
from actfovea_replay.ingest.readers.base import LogFormat
from actfovea_replay.samples.scripted import write_scripted_log
write_scripted_log(Path(sys.argv[1]), LogFormat(sys.argv[2]), seed=int(sys.argv[3]),
                   steps=int(sys.argv[4]))
"""


def write_in_child(log: Path, log_format: LogFormat, *, seed: int, steps: int) -> None:
    """Write the scripted reach log in a fresh interpreter."""
    subprocess.run(
        [sys.executable, "-c", _WRITE, str(log), log_format.value, str(seed), str(steps)],
        check=True,
    )


def audit_in_child(log: Path, out: Path) -> dict[str, float]:
    """Audit ``log`` into ``out`` in a fresh interpreter; its steps, seconds and peak RSS."""
    completed = subprocess.run(
        [sys.executable, "-c", _CHILD, str(log), str(out)],
        check=True,
        capture_output=True,
        text=True,
    )
    figures: dict[str, float] = json.loads(completed.stdout.strip().splitlines()[-1])
    return figures


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, nargs="+", default=[600, 12_000])
    parser.add_argument(
        "--format",
        default=LogFormat.MCAP.value,
        choices=[f.value for f in LogFormat],
        help="container of the generated logs",
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    log_format = LogFormat(args.format)
    print(
        f"{'steps':>6} {'log min':>8} {'log MiB':>8} {'write s':>8} {'audit s':>8} "
        f"{'steps/s':>8} {'peak RSS':>9}"
    )
    with tempfile.TemporaryDirectory(prefix="audit-memory-") as folder:
        for steps in args.steps:
            log = Path(folder) / f"reach_{steps}{SUFFIX.get(log_format, '')}"
            start = time.perf_counter()
            write_in_child(log, log_format, seed=args.seed, steps=steps)
            written = time.perf_counter() - start
            size = (
                sum(p.stat().st_size for p in log.rglob("*") if p.is_file())
                if log.is_dir()
                else log.stat().st_size
            )
            figures = audit_in_child(log, Path(folder) / "audit")
            print(
                f"{int(figures['steps']):6d} {steps / CONTROL_HZ / 60:8.1f} "
                f"{size / 2**20:8.1f} {written:8.1f} {figures['seconds']:8.1f} "
                f"{figures['steps'] / figures['seconds']:8.0f} {figures['peak_rss_mib']:7.0f}Mi"
            )


if __name__ == "__main__":
    main()
