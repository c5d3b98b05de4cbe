"""The simulated sample logs in ``sample_logs/``: one closed-loop episode per disturbance.

``python -m actfovea_replay.samples.sim_logs [--out sample_logs]`` regenerates every log byte for
byte on the same machine and renderer (each log records its renderer in the ``actfovea.renderer``
metadata record). Every log has its ground truth beside it as ``<stem>.truth.json`` (and as the
``actfovea.ground_truth`` record); regression expectations are generated from those, never
written by hand.
"""

from __future__ import annotations

import argparse
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from actfovea_replay.commands.simulate import EpisodeOutcome, SimulateOptions, simulate_episode
from actfovea_replay.disturb import parse_disturbance
from actfovea_replay.ingest.readers.base import LogFormat

DEFAULT_OUT = Path(__file__).resolve().parents[2] / "sample_logs"
#: JPEG quality of the shipped samples: lower than simulate's default to keep the set small.
SAMPLE_JPEG_QUALITY = 75


@dataclass(frozen=True, slots=True, kw_only=True)
class SampleSpec:
    """One sample log: its name, format, episode and disturbance."""

    name: str
    log_format: LogFormat
    task: str
    seed: int
    disturb: str
    description: str
    pause: tuple[int, int] | None = None


SAMPLES: tuple[SampleSpec, ...] = (
    SampleSpec(
        name="sim_clean.mcap",
        log_format=LogFormat.MCAP,
        task="pick_place",
        seed=1,
        disturb="none",
        description="clean pick-and-place; the stub pauses briefly while the fingers close",
    ),
    SampleSpec(
        name="sim_pause.mcap",
        log_format=LogFormat.MCAP,
        task="pick_place",
        seed=2,
        disturb="none",
        pause=(25, 30),
        description="clean; a 30-step legitimate pause from step 25 (still robot, fresh frames)",
    ),
    SampleSpec(
        name="sim_overlay.mcap",
        log_format=LogFormat.MCAP,
        task="pick_place",
        seed=3,
        disturb="overlay:onset=15",
        description="checker overlay (alpha 0.6) on both views from step 15",
    ),
    SampleSpec(
        name="sim_delay_honest",
        log_format=LogFormat.ROS2_SQLITE3,
        task="pick_place",
        seed=4,
        disturb="delay:frames=3,stamps=honest",
        description="both views 3 frames late, header stamps honest (rosbag2 sqlite3 directory)",
    ),
    SampleSpec(
        name="sim_delay_restamped.mcap",
        log_format=LogFormat.MCAP,
        task="pick_place",
        seed=5,
        disturb="delay:frames=3,stamps=restamped",
        description="both views 3 frames late, restamped (stale content, fresh stamps)",
    ),
    SampleSpec(
        name="sim_drift.mcap",
        log_format=LogFormat.MCAP,
        task="pick_place",
        seed=6,
        disturb="drift:onset=10",
        description="smooth drift on the chunk's motion dims during the approach from step 10",
    ),
    SampleSpec(
        name="sim_freeze.bag",
        log_format=LogFormat.ROS1,
        task="pick_place",
        seed=7,
        disturb="freeze:onset=30",
        description="both views replay the step-30 frame to the end, re-encoded (ROS 1 bag + "
        "policy sidecar)",
    ),
)


def write_sample(spec: SampleSpec, out: Path) -> EpisodeOutcome:
    """Simulate and write one sample into ``out``."""
    target = out / spec.name
    if target.is_dir():
        shutil.rmtree(target)
    options = SimulateOptions(
        task=spec.task,
        seed=spec.seed,
        disturbance=parse_disturbance(spec.disturb),
        log_format=spec.log_format,
        jpeg_quality=SAMPLE_JPEG_QUALITY,
        pause=spec.pause,
    )
    return simulate_episode(target, options)


def main(argv: Sequence[str] | None = None) -> int:
    """Regenerate the simulated samples; prints one line per log."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--only", nargs="*", help="sample names to regenerate (default: all)")
    args = parser.parse_args(argv)
    for spec in SAMPLES:
        if args.only and spec.name not in args.only:
            continue
        outcome = write_sample(spec, args.out)
        verdict = "success" if outcome.success else "failure"
        print(f"{spec.name}: {spec.disturb} {verdict} after {outcome.steps} steps")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
