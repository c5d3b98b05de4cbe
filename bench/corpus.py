"""The labelled corpus of the detection benchmark: case plans per split, generation, manifest.

A split (``smoke``, ``tune`` to ``tune6``, ``test``) is a fixed, deterministic list of cases
(:func:`plan_split`). Each case is one log: a disturbance type (``overlay``, ``delay``,
``freeze``, ``drift``) or ``clean``, a robot, a task, a log format, an image size, an optional
nuisance (:mod:`actfovea_replay.disturb.nuisance`) and how it is made:

* ``closed-loop``: ``actfovea simulate --disturb SPEC`` (the stub reacts to the disturbance);
* ``offline``: ``actfovea simulate`` clean, then ``actfovea inject --disturb SPEC``;
* ``clean``: ``actfovea simulate`` (plain, with a ``--pause``, heavy ``--jpeg-quality`` or
  ``--raw-images``).

A nuisance is applied to the clean recording *before* an offline injection; on a closed-loop log
it is applied afterwards with the ground truth's frame mapping, which is equivalent for delay and
freeze (an overlay case with a nuisance is always made offline).

Parameters are drawn per case and attempt from ``numpy.random.default_rng([split base, kind,
index, attempt])``. An attempt is rejected (and the next one tried, with a new simulator seed)
when the disturbance would not fall inside the episode: an episode ends on task success, so the
log must keep at least :data:`MIN_TAIL` steps from the onset on. Rejections are logged in the
manifest; a case whose :data:`MAX_ATTEMPTS` attempts all fail is skipped.

Generation runs the commands as subprocesses in the corpus folder (relative paths, so every
command in the manifest can be re-run there), over a process pool, and caches each case in
``cases/<id>.json`` keyed by a hash of its plan: a second run only reuses. The manifest
``cases.json`` lists every case with its plan, seed, robot, task, format, nuisance, step count,
commands and ground truth.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: Bump when a change to the plan or the generation makes cached cases stale.
GENERATOR_VERSION = 2

KINDS = ("overlay", "delay", "freeze", "drift", "clean")
DISTURBANCE_KINDS = KINDS[:4]
ROBOTS = ("panda", "ur5e")
TASKS = ("reach", "pick", "pick_place")


@dataclass(frozen=True)
class SplitPlan:
    """How many cases a split has and where its seeds start."""

    seed_base: int
    per_type: int
    clean: int


#: Seeds: case i of kind k, attempt a, runs the simulator with seed
#: ``seed_base + 10_000 * k + 10 * i + a``. The bases are far from every seed the tests, the
#: sample logs and ``bench/stub_success.py`` use (0..~100), and the splits' ranges are disjoint.
SPLITS: dict[str, SplitPlan] = {
    "smoke": SplitPlan(seed_base=710_000, per_type=2, clean=2),
    "tune": SplitPlan(seed_base=510_000, per_type=12, clean=12),
    # A second, larger tuning set: more variety to tune on, still disjoint from ``test``.
    "tune2": SplitPlan(seed_base=610_000, per_type=24, clean=24),
    "tune3": SplitPlan(seed_base=660_000, per_type=12, clean=12),
    # A fourth tuning set, between ``tune`` and ``tune2`` in seed space.
    "tune4": SplitPlan(seed_base=560_000, per_type=24, clean=24),
    # A fifth, past ``smoke`` in seed space (its seeds end below 760 000).
    "tune5": SplitPlan(seed_base=760_000, per_type=24, clean=24),
    # A sixth, generated and audited once at the end of a round to check it on fresh seeds.
    "tune6": SplitPlan(seed_base=810_000, per_type=24, clean=24),
    "test": SplitPlan(seed_base=910_000, per_type=30, clean=30),
}

#: A log must keep at least this many steps from the disturbance onset on (the detectors get
#: 3-8 steps to report an onset; the rest shows the disturbance persisting).
MIN_TAIL = 10
#: A freeze or delay (with fresh stamps) needs some joint to move at least this far (rad or m)
#: from its onset pose before the log ends: 0.01 rad moves a link tip about 5 mm, under a pixel
#: at 128 px, so anything less leaves every frozen or delayed frame equal to the live one.
NOOP_TRAVEL = 0.01
#: Attempts per case before it is skipped (at most 10: the seed scheme gives each case 10 seeds).
#: A closed-loop reach freeze survives about half of its attempts (the stub often reaches the
#: object before step 25 even blind), so 6 were not always enough on ``test``.
MAX_ATTEMPTS = 10
#: Typical clean episode length per task (the stub's successes; measured over seeds 1000-1009 of
#: both robots): onsets of closed-loop cases are capped at this minus MIN_TAIL, so the episode
#: usually lasts past the onset (it is checked after the run either way).
TYPICAL_STEPS = {"reach": 22, "pick": 40, "pick_place": 70}
#: Step limits of the tasks (docs/simulation.md "Tasks").
STEP_LIMIT = {"reach": 150, "pick": 220, "pick_place": 300}
REPLAN_STEPS = 5
DEFAULT_JPEG_QUALITY = 90

# -- documented parameter ranges (docs/detection-benchmark.md) ---------------------------------

OVERLAY_PATTERNS = ("checker", "noise", "logo", "gradient")
OVERLAY_ALPHA = (0.35, 0.8)
OVERLAY_SIZE = (0.15, 0.35)
OVERLAY_POSITION = (0.3, 0.7)
OVERLAY_ONSET = (8, 30)
OVERLAY_CELLS = (4, 6, 8, 10, 12, 16)
DELAY_FRAMES = (2, 5)
DELAY_LATE_ONSET = (10, 40)  # else onset 0 (half of the cases)
FREEZE_ONSET = (15, 60)
DRIFT_MAGNITUDE = (0.2, 0.5)
DRIFT_RAMP = (5, 15)
DRIFT_ONSET = (5, 30)
PAUSE_START = (5, 50)
PAUSE_STEPS = (10, 40)
HEAVY_JPEG_QUALITY = (20, 50)
NOISE_SIGMA = (1.5, 6.0)
LIGHTING_START = (5, 40)
LIGHTING_RAMP = (5, 30)
LIGHTING_BRIGHTNESS = (15.0, 40.0)  # magnitude; the sign is drawn
LIGHTING_CONTRAST = (0.75, 1.25)
NUISANCE_JPEG_QUALITY = (20, 50)

NUISANCES = ("noise", "lighting", "jpeg")
CLEAN_VARIANTS = ("plain", "pause", "jpeg", "raw")
#: Formats cycled over the cases that are one ``simulate`` run (no inject, no nuisance).
FORMAT_CYCLE = ("ros1-bag", "mcap", "ros2-bag-sqlite3", "mcap", "mcap")
SUFFIX = {"mcap": ".mcap", "ros1-bag": ".bag", "ros2-bag-sqlite3": ""}


# -- the plan ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class CaseRecipe:
    """Everything that decides one case before it is generated (the cache key hashes it)."""

    case_id: str
    split: str
    kind: str  # overlay | delay | freeze | drift | clean
    index: int
    robot: str
    task: str
    mode: str  # closed-loop | offline | clean
    log_format: str  # mcap | ros1-bag | ros2-bag-sqlite3
    image_size: int
    raw_images: bool
    variant: str  # clean: plain | pause | jpeg | raw; disturbed: "-"
    nuisance: str | None  # noise | lighting | jpeg

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return dataclasses.asdict(self)

    def key(self) -> str:
        """Hash of the recipe and the generator version: the cache key."""
        text = json.dumps(
            {"recipe": self.to_dict(), "generator": GENERATOR_VERSION}, sort_keys=True
        )
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def log_name(self) -> str:
        """The final log's file (or rosbag2 directory) name; its stem is the audit slug."""
        return self.case_id + SUFFIX[self.log_format]


def _balanced(values: Sequence[Any], count: int, rng: np.random.Generator) -> list[Any]:
    """``count`` items cycling through ``values``, shuffled: balanced and decorrelated."""
    items = [values[i % len(values)] for i in range(count)]
    order = rng.permutation(count)
    return [items[int(i)] for i in order]


def _modes(
    kind: str, tasks: Sequence[str], nuisances: Sequence[str | None], rng: np.random.Generator
) -> list[str]:
    """How each case of a kind is made: half closed-loop, half offline, where free to choose.

    Drift exists only closed-loop; a freeze in a reach (about 20 steps) cannot be injected into
    the clean run with an onset of 15+ and 10 steps left; an overlay with a nuisance is offline
    (the nuisance goes under the overlay).
    """
    if kind == "clean":
        return ["clean"] * len(tasks)
    forced: dict[int, str] = {}
    for i, (task, nuisance) in enumerate(zip(tasks, nuisances, strict=True)):
        if kind == "drift" or (kind == "freeze" and task == "reach"):
            forced[i] = "closed-loop"
        elif kind == "overlay" and nuisance is not None:
            forced[i] = "offline"
    free = [i for i in range(len(tasks)) if i not in forced]
    offline = max(0, len(tasks) // 2 - sum(m == "offline" for m in forced.values()))
    order = [free[int(j)] for j in rng.permutation(len(free))]
    modes = dict(forced)
    for rank, i in enumerate(order):
        modes[i] = "offline" if rank < offline else "closed-loop"
    return [modes[i] for i in range(len(tasks))]


def plan_split(split: str) -> list[CaseRecipe]:
    """The fixed case list of ``split`` (same on every run and machine)."""
    plan = SPLITS[split]
    recipes: list[CaseRecipe] = []
    combos = [(robot, task) for task in TASKS for robot in ROBOTS]
    single_runs = 0  # cases that are one simulate run, over all kinds: they cycle the formats
    for kind_id, kind in enumerate(KINDS):
        count = plan.clean if kind == "clean" else plan.per_type
        rng = np.random.default_rng([plan.seed_base, kind_id, 0xFAC])
        with_nuisance = round(count / 3)
        nuisances = _balanced(
            [NUISANCES[(i + kind_id) % 3] for i in range(with_nuisance)]
            + [None] * (count - with_nuisance),
            count,
            rng,
        )
        tasks = [combos[(i + 2 * kind_id) % len(combos)][1] for i in range(count)]
        modes = _modes(kind, tasks, nuisances, rng)
        sizes = _balanced((128,) * 9 + (256,), count, rng)
        raws = _balanced((False,) * 9 + (True,), count, rng)
        variants = _balanced(CLEAN_VARIANTS, count, rng)
        for index in range(count):
            robot, task = combos[(index + 2 * kind_id) % len(combos)]
            nuisance = nuisances[index]
            if kind == "clean":
                mode, variant = "clean", variants[index]
                raw = variant == "raw"
            else:
                mode, variant, raw = modes[index], "-", raws[index]
            log_format = "mcap"
            if mode != "offline" and nuisance is None:
                log_format = FORMAT_CYCLE[single_runs % len(FORMAT_CYCLE)]
                single_runs += 1
            recipes.append(
                CaseRecipe(
                    case_id=f"{split}-{kind}-{index:03d}",
                    split=split,
                    kind=kind,
                    index=index,
                    robot=robot,
                    task=task,
                    mode=mode,
                    log_format=log_format,
                    image_size=int(sizes[index]),
                    raw_images=bool(raw),
                    variant=variant,
                    nuisance=nuisance,
                )
            )
    return recipes


# -- parameter draws ---------------------------------------------------------------------------


def sim_seed(recipe: CaseRecipe, attempt: int) -> int:
    """The simulator seed of ``attempt`` of ``recipe``."""
    plan = SPLITS[recipe.split]
    return plan.seed_base + 10_000 * KINDS.index(recipe.kind) + 10 * recipe.index + attempt


def _rng(recipe: CaseRecipe, attempt: int, stage: int) -> np.random.Generator:
    plan = SPLITS[recipe.split]
    return np.random.default_rng(
        [plan.seed_base, KINDS.index(recipe.kind), recipe.index, attempt, stage]
    )


def _uniform(rng: np.random.Generator, bounds: tuple[float, float], digits: int = 3) -> float:
    return round(float(rng.uniform(bounds[0], bounds[1])), digits)


def _integer(rng: np.random.Generator, low: int, high: int) -> int:
    """Uniform on the closed range [low, high]."""
    return int(rng.integers(low, high + 1))


def onset_range(bounds: tuple[int, int], limit: int) -> tuple[int, int] | None:
    """``bounds`` with its upper end cut to ``limit``; None when nothing is left."""
    low, high = bounds[0], min(bounds[1], limit)
    return None if high < low else (low, high)


def closed_loop_limit(task: str) -> int:
    """The latest onset a closed-loop case of ``task`` draws (the run still checks the tail)."""
    return TYPICAL_STEPS[task] - MIN_TAIL


@dataclass
class Draw:
    """The parameters of one attempt; ``onset`` may be drawn after the clean run (offline)."""

    seed: int
    params: dict[str, Any]
    onset_bounds: tuple[int, int] | None = None  # the documented range, not yet cut
    pause: tuple[int, int] | None = None
    jpeg_quality: int | None = DEFAULT_JPEG_QUALITY


def draw_attempt(recipe: CaseRecipe, attempt: int) -> Draw:
    """Everything of ``attempt`` that does not depend on the episode's length."""
    rng = _rng(recipe, attempt, 0)
    draw = Draw(seed=sim_seed(recipe, attempt), params={})
    kind = recipe.kind
    if kind == "overlay":
        pattern = OVERLAY_PATTERNS[_integer(rng, 0, len(OVERLAY_PATTERNS) - 1)]
        draw.params = {
            "pattern": pattern,
            "alpha": _uniform(rng, OVERLAY_ALPHA),
            "size": _uniform(rng, OVERLAY_SIZE),
            "x": _uniform(rng, OVERLAY_POSITION),
            "y": _uniform(rng, OVERLAY_POSITION),
            "cell": OVERLAY_CELLS[_integer(rng, 0, len(OVERLAY_CELLS) - 1)],
            "seed": _integer(rng, 0, 2**31 - 1),
        }
        draw.onset_bounds = OVERLAY_ONSET
    elif kind == "delay":
        draw.params = {
            "frames": _integer(rng, *DELAY_FRAMES),
            "stamps": ("honest", "restamped")[_integer(rng, 0, 1)],
        }
        draw.onset_bounds = (0, 0) if rng.uniform() < 0.5 else DELAY_LATE_ONSET
    elif kind == "freeze":
        draw.params = {
            "stamps": ("restamped", "honest")[_integer(rng, 0, 1)],
            "reencode": ("true", "false")[_integer(rng, 0, 1)],
        }
        draw.onset_bounds = FREEZE_ONSET
    elif kind == "drift":
        phases = ("approach", "any") if recipe.task == "reach" else ("approach", "transport", "any")
        draw.params = {
            "magnitude": _uniform(rng, DRIFT_MAGNITUDE),
            "phase": phases[_integer(rng, 0, len(phases) - 1)],
            "ramp": _integer(rng, *DRIFT_RAMP),
            "seed": _integer(rng, 0, 2**31 - 1),
        }
        draw.onset_bounds = DRIFT_ONSET
    else:
        start = _integer(rng, PAUSE_START[0], min(PAUSE_START[1], closed_loop_limit(recipe.task)))
        steps = _integer(rng, *PAUSE_STEPS)
        quality = _integer(rng, *HEAVY_JPEG_QUALITY)
        if recipe.variant == "pause":
            draw.pause = (start, steps)
        if recipe.variant == "jpeg":
            draw.jpeg_quality = quality
    if recipe.raw_images:
        draw.jpeg_quality = None
    if draw.onset_bounds is not None and recipe.mode == "closed-loop":
        bounds = onset_range(draw.onset_bounds, max(closed_loop_limit(recipe.task), 0))
        if bounds is None:  # the lower end is past the typical episode: draw it anyway
            bounds = (draw.onset_bounds[0], draw.onset_bounds[0])
        draw.params["onset"] = _integer(rng, *bounds)
    return draw


def draw_offline_onset(recipe: CaseRecipe, attempt: int, draw: Draw, steps: int) -> int | None:
    """An offline case's onset, from its range cut to the clean episode; None if it cannot fit."""
    assert draw.onset_bounds is not None
    bounds = onset_range(draw.onset_bounds, steps - MIN_TAIL)
    if bounds is None:
        return None
    return _integer(_rng(recipe, attempt, 1), *bounds)


def draw_nuisance(recipe: CaseRecipe, attempt: int, steps: int) -> str | None:
    """The nuisance spec of ``recipe`` for a log of ``steps`` steps (None: no nuisance)."""
    if recipe.nuisance is None:
        return None
    rng = _rng(recipe, attempt, 2)
    if recipe.nuisance == "noise":
        sigma = _uniform(rng, NOISE_SIGMA, 2)
        return f"noise:sigma={sigma},seed={_integer(rng, 0, 2**31 - 1)}"
    if recipe.nuisance == "lighting":
        start = _integer(rng, LIGHTING_START[0], max(LIGHTING_START[0], min(40, steps - 15)))
        ramp = _integer(rng, *LIGHTING_RAMP)
        sign = 1.0 if rng.uniform() < 0.5 else -1.0
        brightness = sign * _uniform(rng, LIGHTING_BRIGHTNESS, 1)
        contrast = _uniform(rng, LIGHTING_CONTRAST)
        return f"lighting:start={start},ramp={ramp},brightness={brightness},contrast={contrast}"
    return f"jpeg:quality={_integer(rng, *NUISANCE_JPEG_QUALITY)}"


def disturbance_spec(kind: str, params: dict[str, Any]) -> str:
    """``kind:key=value,...`` in a fixed key order."""
    return kind + ":" + ",".join(f"{key}={params[key]}" for key in sorted(params))


# -- generation ----------------------------------------------------------------------------------


class AttemptRejectedError(Exception):
    """This attempt's log does not show the disturbance inside the episode."""


def actfovea_executable() -> str:
    """The ``actfovea`` console script of this interpreter's environment."""
    beside = Path(sys.executable).with_name("actfovea")
    if beside.exists():
        return str(beside)
    found = shutil.which("actfovea")
    if found is None:
        msg = "cannot find the actfovea command (install the package into this environment)"
        raise RuntimeError(msg)
    return found


_OUTCOME = re.compile(r"\b(success|failure) after (\d+) steps")


def _run(argv: list[str], cwd: Path, commands: list[str]) -> str:
    """Run an ``actfovea`` command in ``cwd``; returns its stdout; raises on failure."""
    commands.append(" ".join(["actfovea", *argv]))
    done = subprocess.run(
        [actfovea_executable(), *argv], cwd=cwd, capture_output=True, text=True, check=False
    )
    if done.returncode != 0:
        msg = f"actfovea {' '.join(argv)} exited {done.returncode}: {done.stderr.strip()[-800:]}"
        raise RuntimeError(msg)
    return done.stdout


def _simulate(
    recipe: CaseRecipe,
    draw: Draw,
    output: str,
    *,
    disturb: str,
    log_format: str,
    cwd: Path,
    commands: list[str],
) -> tuple[int, bool]:
    argv = [
        "simulate",
        "--task",
        recipe.task,
        "--robot",
        recipe.robot,
        "--seed",
        str(draw.seed),
        "--image-size",
        str(recipe.image_size),
        "--disturb",
        disturb,
        "--format",
        log_format,
    ]
    if draw.jpeg_quality is None:
        argv.append("--raw-images")
    elif draw.jpeg_quality != DEFAULT_JPEG_QUALITY:
        argv += ["--jpeg-quality", str(draw.jpeg_quality)]
    if draw.pause is not None:
        argv += ["--pause", f"{draw.pause[0]}:{draw.pause[1]}"]
    argv += ["-o", output]
    stdout = _run(argv, cwd, commands)
    match = _OUTCOME.search(stdout)
    if match is None:
        msg = f"cannot read the step count from simulate's output: {stdout.strip()!r}"
        raise RuntimeError(msg)
    return int(match.group(2)), match.group(1) == "success"


def _nuisance(source: str, output: str, spec: str, cwd: Path, commands: list[str]) -> None:
    from actfovea_replay.disturb.nuisance import rewrite_log

    commands.append(
        f"python -m actfovea_replay.disturb.nuisance {source} --nuisance {spec} -o {output}"
    )
    rewrite_log(cwd / source, cwd / output, spec)


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def _final_files(logs: Path, case_id: str) -> list[Path]:
    return [p for p in logs.iterdir() if p.name == case_id or p.name.startswith(case_id + ".")]


def robot_travel_after(log: Path, onset: int) -> float:
    """The largest joint displacement (rad or m, any joint, fingers included) from the onset's
    joint state at any later step of ``log``."""
    from actfovea_replay.ingest.load import EpisodeSource, LoadOptions

    start: np.ndarray[Any, np.dtype[np.float64]] | None = None
    travel = 0.0
    with EpisodeSource(log, LoadOptions()) as source:
        for step in source.steps(keep_images=False):
            if step.index < onset or step.joint_state is None:
                continue
            positions = np.asarray(step.joint_state.positions, dtype=np.float64)
            if start is None:
                start = positions
            elif positions.shape == start.shape:
                travel = max(travel, float(np.max(np.abs(positions - start), initial=0.0)))
    return travel


def _check_observable(recipe: CaseRecipe, truth: dict[str, Any], log: Path) -> None:
    """Reject a freeze or delay in which nothing moves from the onset to the end of the log.

    The simulated scene changes only through the robot: while it stands still, a frozen or
    delayed frame is the live frame, so with fresh stamps the disturbed log is the clean one
    (and the policy was not disturbed either). Honest (old) stamps still show it.
    """
    if recipe.kind not in ("freeze", "delay"):
        return
    if truth.get("parameters", {}).get("stamps") == "honest":
        return  # the old header stamps show it
    onset = int(truth["onset_step"])
    travel = robot_travel_after(log, onset)
    if travel < NOOP_TRAVEL:
        msg = f"the robot does not move after onset {onset} (travel {travel:.2g}): a no-op"
        raise AttemptRejectedError(msg)


def _check_tail(recipe: CaseRecipe, steps: int, truth: dict[str, Any]) -> None:
    """Reject a log whose disturbance does not fall inside the episode with MIN_TAIL steps."""
    if recipe.kind == "drift":
        chunks = truth.get("chunk_steps") or []
        if len(chunks) < 2 or steps - chunks[0] < MIN_TAIL:
            msg = f"drift changed {len(chunks)} chunk(s) (first {chunks[:1]}) in {steps} steps"
            raise AttemptRejectedError(msg)
        return
    if recipe.kind == "clean":
        return
    onset = int(truth["onset_step"])
    changed = sum(len(v) for v in truth.get("frames", {}).values())
    if steps - onset < MIN_TAIL or changed == 0:
        msg = f"episode ended after {steps} steps; onset {onset} needs {MIN_TAIL} more"
        raise AttemptRejectedError(msg)


def _attempt(recipe: CaseRecipe, attempt: int, corpus: Path, commands: list[str]) -> dict[str, Any]:
    """Generate one attempt into ``logs/``: its result fields; raises AttemptRejectedError."""
    from actfovea_replay.disturb.truth import truth_sidecar_path

    work = f"work/{recipe.case_id}"
    _remove(corpus / work)  # left over by an interrupted run
    (corpus / work).mkdir(parents=True)
    final = f"logs/{recipe.log_name}"
    draw = draw_attempt(recipe, attempt)
    disturb: str | None = None
    nuisance: str | None = None
    if recipe.mode == "offline":
        base = f"{work}/base.mcap"
        steps, success = _simulate(
            recipe, draw, base, disturb="none", log_format="mcap", cwd=corpus, commands=commands
        )
        onset = draw_offline_onset(recipe, attempt, draw, steps)
        if onset is None:
            msg = f"clean episode of {steps} steps is too short for onset {draw.onset_bounds}"
            raise AttemptRejectedError(msg)
        draw.params["onset"] = onset
        disturb = disturbance_spec(recipe.kind, draw.params)
        nuisance = draw_nuisance(recipe, attempt, steps)
        source = base
        if nuisance is not None:
            source = f"{work}/nuisance.mcap"
            _nuisance(base, source, nuisance, corpus, commands)
        _run(["inject", source, "--disturb", disturb, "-o", final], corpus, commands)
    else:
        if recipe.kind != "clean":
            disturb = disturbance_spec(recipe.kind, draw.params)
        raw_output = final if recipe.nuisance is None else f"{work}/sim{SUFFIX[recipe.log_format]}"
        steps, success = _simulate(
            recipe,
            draw,
            raw_output,
            disturb=disturb or "none",
            log_format=recipe.log_format,
            cwd=corpus,
            commands=commands,
        )
        truth = json.loads(truth_sidecar_path(corpus / raw_output).read_text(encoding="utf-8"))
        _check_tail(recipe, steps, truth)
        if recipe.variant == "pause" and draw.pause is not None:
            first_still = math.ceil(draw.pause[0] / REPLAN_STEPS) * REPLAN_STEPS
            if steps <= first_still:
                msg = f"episode ended after {steps} steps, before the pause at {first_still}"
                raise AttemptRejectedError(msg)
        nuisance = draw_nuisance(recipe, attempt, steps)
        if nuisance is not None:
            _nuisance(raw_output, final, nuisance, corpus, commands)
    truth = json.loads(truth_sidecar_path(corpus / final).read_text(encoding="utf-8"))
    _check_tail(recipe, steps, truth)
    _check_observable(recipe, truth, corpus / final)
    return {
        "status": "ok",
        "log": final,
        "attempt": attempt,
        "sim_seed": draw.seed,
        "steps": steps,
        "success": success,
        "disturb": disturb or "none",
        "nuisance_spec": nuisance,
        "pause": list(draw.pause) if draw.pause is not None else None,
        "jpeg_quality": draw.jpeg_quality,
        "truth": truth,
    }


def generate_case(
    recipe: CaseRecipe, corpus: Path, *, rejected: Sequence[dict[str, Any]] = ()
) -> dict[str, Any]:
    """Generate ``recipe`` in ``corpus`` (``logs/``, cached in ``cases/<id>.json``); its result.

    Tries attempts 0, 1, ... until one fits (see :func:`_check_tail`); a case whose attempts
    all fail has status ``skipped``. ``rejected`` are attempts already rejected by an earlier run
    (deterministic, so they are not repeated). Writes the cache entry, removes its work folder.
    """
    started = time.perf_counter()
    logs = corpus / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    previous = list(rejected)
    rejected = previous
    result: dict[str, Any] = {"status": "skipped"}
    for attempt in range(len(previous), MAX_ATTEMPTS):
        for path in _final_files(logs, recipe.case_id):
            _remove(path)
        commands: list[str] = []
        try:
            result = _attempt(recipe, attempt, corpus, commands)
        except AttemptRejectedError as reason:
            rejected.append(
                {"attempt": attempt, "sim_seed": sim_seed(recipe, attempt), "reason": str(reason)}
            )
            continue
        finally:
            _remove(corpus / "work" / recipe.case_id)
        result["commands"] = commands
        break
    else:
        for path in _final_files(logs, recipe.case_id):
            _remove(path)
    result["rejected"] = rejected
    result["seconds"] = round(time.perf_counter() - started, 1)
    entry = {"key": recipe.key(), "recipe": recipe.to_dict(), "result": result}
    cache = corpus / "cases" / f"{recipe.case_id}.json"
    cache.parent.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps(entry, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return result


def cached_result(recipe: CaseRecipe, corpus: Path) -> dict[str, Any] | None:
    """The cached result of ``recipe`` if its key matches and its log is still there."""
    cache = corpus / "cases" / f"{recipe.case_id}.json"
    if not cache.is_file():
        return None
    try:
        entry = json.loads(cache.read_text(encoding="utf-8"))
    except json.JSONDecodeError:
        return None
    if entry.get("key") != recipe.key():
        return None
    result: dict[str, Any] = entry["result"]
    if result.get("status") == "ok" and not (corpus / result["log"]).exists():
        return None
    if result.get("status") == "skipped" and len(result.get("rejected", [])) < MAX_ATTEMPTS:
        return None  # skipped with fewer attempts than now allowed: try the remaining ones
    if result.get("status") == "error":
        return None
    return result


def _skipped_attempts(recipe: CaseRecipe, corpus: Path) -> list[dict[str, Any]]:
    """The rejected attempts of a cached ``skipped`` result with the same key (else none)."""
    cache = corpus / "cases" / f"{recipe.case_id}.json"
    try:
        entry = json.loads(cache.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return []
    result = entry.get("result", {})
    if entry.get("key") != recipe.key() or result.get("status") != "skipped":
        return []
    return list(result.get("rejected", []))


def _generate_job(args: tuple[CaseRecipe, str]) -> tuple[str, dict[str, Any]]:
    recipe, corpus = args
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        rejected = _skipped_attempts(recipe, Path(corpus))
        return recipe.case_id, generate_case(recipe, Path(corpus), rejected=rejected)
    except Exception as err:  # one broken case must not stop the others; it is reported
        return recipe.case_id, {"status": "error", "error": f"{type(err).__name__}: {err}"}


def mark_generated(folder: Path) -> None:
    """Create ``folder`` with a ``.gitignore`` of ``*``: generated bench data is never committed."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / ".gitignore").write_text("# generated corpus: never committed\n*\n", encoding="utf-8")


def generate_split(
    split: str,
    corpus: Path,
    *,
    jobs: int = 2,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Generate (or reuse) every case of ``split`` in ``corpus``; writes, returns the manifest."""
    recipes = plan_split(split)
    mark_generated(corpus)
    results: dict[str, dict[str, Any]] = {}
    todo: list[CaseRecipe] = []
    for recipe in recipes:
        cached = cached_result(recipe, corpus)
        if cached is None:
            todo.append(recipe)
        else:
            results[recipe.case_id] = cached
    log(f"corpus {corpus}: {len(recipes)} cases, {len(results)} cached, {len(todo)} to generate")
    started = time.perf_counter()
    if todo:
        # longest first (failing closed-loop runs go to the step limit), for a balanced pool
        todo.sort(key=lambda r: (r.mode == "offline", r.kind == "clean", -r.image_size))
        with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
            futures = [pool.submit(_generate_job, (r, str(corpus))) for r in todo]
            for done, future in enumerate(as_completed(futures), start=1):
                case_id, result = future.result()
                results[case_id] = result
                status = result["status"]
                extra = (
                    f"{result['steps']} steps, attempt {result['attempt']}"
                    if status == "ok"
                    else result.get("error", f"{len(result.get('rejected', []))} attempts failed")
                )
                seconds_taken = result.get("seconds", 0)
                log(f"[{done}/{len(todo)}] {case_id}: {status} ({extra}, {seconds_taken} s)")
    seconds = time.perf_counter() - started
    work = corpus / "work"
    if work.is_dir() and not any(work.iterdir()):
        work.rmdir()
    manifest = build_manifest(split, recipes, results)
    manifest["generated"] = len(todo)
    manifest["generation_seconds"] = round(seconds, 1)
    manifest["case_seconds_total"] = round(sum(r.get("seconds", 0.0) for r in results.values()), 1)
    text = json.dumps(manifest, indent=1, sort_keys=True) + "\n"
    (corpus / "cases.json").write_text(text, encoding="utf-8")
    return manifest


def build_manifest(
    split: str, recipes: Sequence[CaseRecipe], results: dict[str, dict[str, Any]]
) -> dict[str, Any]:
    """The ``cases.json`` document: one entry per case (plan + result), counts per kind."""
    cases = []
    counts: dict[str, dict[str, int]] = {}
    for recipe in recipes:
        result = results.get(recipe.case_id, {"status": "missing"})
        entry = {**recipe.to_dict(), **result}
        cases.append(entry)
        tally = counts.setdefault(recipe.kind, {})
        tally[result["status"]] = tally.get(result["status"], 0) + 1
    return {
        "split": split,
        "generator_version": GENERATOR_VERSION,
        "plan": dataclasses.asdict(SPLITS[split]),
        "min_tail": MIN_TAIL,
        "replan_steps": REPLAN_STEPS,
        "counts": counts,
        "cases": cases,
    }


def load_manifest(corpus: Path) -> dict[str, Any]:
    """``corpus/cases.json``."""
    document: dict[str, Any] = json.loads((corpus / "cases.json").read_text(encoding="utf-8"))
    return document


__all__ = [
    "KINDS",
    "SPLITS",
    "CaseRecipe",
    "build_manifest",
    "cached_result",
    "draw_attempt",
    "generate_case",
    "generate_split",
    "load_manifest",
    "plan_split",
]
