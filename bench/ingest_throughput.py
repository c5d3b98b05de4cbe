"""Ingest throughput: steps/s of one streaming pass, with and without decoding every image.

Prints, for scripted logs of growing length (1x, 4x, 16x the sample's 60 steps) in every format:
the stamps-only pass (what ``actfovea info`` does), the full pass that decodes every camera frame
(the decode floor later issues compare the audit against), and the peak RSS of each pass in a
fresh process (so the figures are not polluted by earlier passes).

    .venv/bin/python bench/ingest_throughput.py [--lengths 1 4 16] [--formats mcap ros1-bag]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from actfovea_replay.ingest.load import EpisodeSource
from actfovea_replay.ingest.readers.base import LogFormat
from actfovea_replay.samples.scripted import write_scripted_log

BASE_STEPS = 60


def one_pass(path: Path, *, decode: bool) -> dict[str, float]:
    """Stream ``path`` once; returns steps, seconds and this process's peak RSS in MiB."""
    start = time.perf_counter()
    steps = 0
    with EpisodeSource(path) as source:
        for step in source.steps(keep_images=decode):
            if decode:
                for image in step.images.values():
                    if image is not None:
                        image.rgb()
            steps += 1
    seconds = time.perf_counter() - start
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"steps": steps, "seconds": seconds, "peak_rss_mib": peak_mib}


def measure_in_child(path: Path, *, decode: bool) -> dict[str, float]:
    """Run :func:`one_pass` in a fresh interpreter so peak RSS belongs to that pass alone."""
    code = (
        "import json, sys; from pathlib import Path; sys.path.insert(0, 'bench');"
        "from ingest_throughput import one_pass;"
        f"print(json.dumps(one_pass(Path({str(path)!r}), decode={decode})))"
    )
    output = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True
    ).stdout
    result: dict[str, float] = json.loads(output.strip().splitlines()[-1])
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--lengths", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument(
        "--formats",
        nargs="+",
        default=[f.value for f in LogFormat],
        choices=[f.value for f in LogFormat],
    )
    args = parser.parse_args()
    print(
        f"{'format':18} {'steps':>6} {'stamps steps/s':>15} {'decode steps/s':>15} "
        f"{'RSS stamps':>11} {'RSS decode':>11}"
    )
    with tempfile.TemporaryDirectory() as folder:
        for name in args.formats:
            log_format = LogFormat(name)
            for length in args.lengths:
                suffix = (
                    ".mcap"
                    if log_format is LogFormat.MCAP
                    else ".bag"
                    if log_format is LogFormat.ROS1
                    else ""
                )
                path = Path(folder) / f"run_{name}_{length}{suffix}"
                write_scripted_log(path, log_format, steps=BASE_STEPS * length)
                light = measure_in_child(path, decode=False)
                full = measure_in_child(path, decode=True)
                print(
                    f"{name:18} {int(light['steps']):6d} {light['steps'] / light['seconds']:15.0f} "
                    f"{full['steps'] / full['seconds']:15.0f} {light['peak_rss_mib']:9.0f}Mi "
                    f"{full['peak_rss_mib']:9.0f}Mi"
                )


if __name__ == "__main__":
    main()
