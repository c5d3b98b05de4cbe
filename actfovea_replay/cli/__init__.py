"""The ``actfovea`` console script: parses arguments, calls commands, maps errors to exit codes.

Results go to stdout, diagnostics (one line each, ``ERROR:`` / ``WARNING:``) to stderr.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import click

from actfovea_replay import __version__
from actfovea_replay.atomic import prepare_output_folder
from actfovea_replay.config import ActFoveaConfig
from actfovea_replay.errors import (
    ActFoveaError,
    ExitCode,
    UsageError,
    combine_exit_codes,
    printable,
)
from actfovea_replay.ingest.load import LoadOptions

F = TypeVar("F", bound=Callable[..., Any])


def echo_error(text: str) -> None:
    """One diagnostic line on stderr."""
    click.echo(printable(" ".join(text.split())), err=True)


def expanded_logs(logs: tuple[Path, ...]) -> tuple[Path, ...]:
    """The LOG arguments with each folder of logs replaced by the logs below it, and each
    dataset by its episodes (``--episodes``: some of them); exits 1 for a folder that holds
    none."""
    from actfovea_replay.ingest.datasets import parse_episodes
    from actfovea_replay.ingest.readers import expand_log_paths

    text = _meta().get("episodes")
    episodes = parse_episodes(text) if isinstance(text, str) else None
    return tuple(expand_log_paths(logs, episodes=episodes))


def _meta() -> dict[str, Any]:
    context = click.get_current_context(silent=True)
    return context.meta if context is not None else {}


def _store(ctx: click.Context, param: click.Parameter, value: object) -> object:
    """Keep a dataset option (--robot, --preset, --episodes) for :func:`make_load_options`
    and :func:`expanded_logs`, so the commands' signatures stay as they are."""
    if value is not None and param.name is not None:
        ctx.meta[param.name] = value
    return value


def input_options(function: F) -> F:
    """The options every command that reads logs shares."""
    decorators = [
        click.option(
            "--topics",
            "topics_file",
            type=click.Path(dir_okay=False, path_type=Path),
            help="Topic map YAML (default: <stem>.topics.yaml beside the log, else detection).",
        ),
        click.option(
            "--policy-config",
            "policy_file",
            type=click.Path(dir_okay=False, path_type=Path),
            help="Policy metadata YAML (default: <stem>.policy.yaml, else the log's record).",
        ),
        click.option(
            "--urdf",
            "urdf_file",
            type=click.Path(dir_okay=False, path_type=Path),
            help="Robot URDF (default: the log's /robot_description).",
        ),
        click.option(
            "--robot",
            "robot",
            expose_value=False,
            callback=_store,
            metavar="NAME",
            help="A bundled robot (panda, ur5e) when the log or dataset has no URDF (--urdf wins).",
        ),
        click.option(
            "--preset",
            "preset",
            expose_value=False,
            callback=_store,
            metavar="NAME",
            help="Roles of a dataset's features: libero, libero-hdf5, joint-position "
            "(default: <dataset>.roles.yaml, else detection).",
        ),
        click.option(
            "--episodes",
            "episodes",
            expose_value=False,
            callback=_store,
            metavar="LIST",
            help="Only these episodes of each dataset, e.g. 3,7-9 (default: all).",
        ),
        click.option(
            "--package-path",
            "package_paths",
            multiple=True,
            metavar="DIR",
            type=click.Path(file_okay=False, path_type=Path),
            help="Search root for the URDF's package:// meshes (repeatable; DIR/<pkg>/..., "
            "DIR/share/<pkg>/... or DIR/...; default: ROS_PACKAGE_PATH, AMENT_PREFIX_PATH).",
        ),
        click.option(
            "--config",
            "config_file",
            type=click.Path(dir_okay=False, path_type=Path),
            help="actfovea config YAML/JSON (schemas/config.schema.json).",
        ),
    ]
    for decorator in reversed(decorators):
        function = decorator(function)
    return function


def output_option(help_text: str) -> Callable[[F], F]:
    """The ``-o/--output DIR`` option of the commands that write a folder."""
    return click.option(
        "-o",
        "--output",
        "output_dir",
        required=True,
        metavar="DIR",
        type=click.Path(path_type=Path),
        help=help_text,
    )


def progress_option(function: F) -> F:
    """``--progress/--no-progress``: a bar per log on stderr (default: only on a terminal)."""
    return click.option(
        "--progress/--no-progress",
        default=None,
        help="Progress bar per log on stderr (default: only when stderr is a terminal).",
    )(function)


def audit_dir_option(*, help_text: str, required: bool = False) -> Callable[[F], F]:
    """``--audit DIR``: the root folder of an audit run (``actfovea audit -o DIR``)."""
    return click.option(
        "--audit",
        "audit_dir",
        required=required,
        metavar="DIR",
        type=click.Path(file_okay=False, path_type=Path),
        help=help_text,
    )


def _require_file(flag: str, path: Path | None) -> None:
    if path is not None and not path.is_file():
        raise click.UsageError(f"{flag} {path.name}: no such file")


def load_config_option(config_file: Path | None) -> ActFoveaConfig:
    """The ``--config FILE`` of a command (the defaults without one); a missing file is a usage
    error."""
    _require_file("--config", config_file)
    return ActFoveaConfig.load(config_file) if config_file is not None else ActFoveaConfig()


def make_load_options(
    topics_file: Path | None,
    policy_file: Path | None,
    urdf_file: Path | None,
    config_file: Path | None,
    package_paths: tuple[Path, ...] = (),
) -> LoadOptions:
    """Resolve the shared options; a named file or folder that does not exist is a usage
    error. Without ``--package-path`` the meshes are looked for where ROS_PACKAGE_PATH and
    AMENT_PREFIX_PATH say (the ROS convention)."""
    from actfovea_replay.ingest.meshes import search_roots

    for flag, path in (
        ("--topics", topics_file),
        ("--policy-config", policy_file),
        ("--urdf", urdf_file),
    ):
        _require_file(flag, path)
    for folder in package_paths:
        if not folder.is_dir():
            raise click.UsageError(f"--package-path {folder.name}: no such folder")
    config = load_config_option(config_file)
    meta = _meta()
    robot, preset = meta.get("robot"), meta.get("preset")
    if robot is not None:
        from actfovea_replay.assets import available_robots

        if robot not in available_robots():
            raise click.UsageError(
                f"--robot {robot}: unknown robot; bundled: {', '.join(available_robots())}"
            )
    if preset is not None:
        from actfovea_replay.ingest.datasets import PRESETS

        if preset not in PRESETS:
            raise click.UsageError(
                f"--preset {preset}: unknown preset; known: {', '.join(sorted(PRESETS))}"
            )
    return LoadOptions(
        topics_file=topics_file,
        policy_file=policy_file,
        urdf_file=urdf_file,
        config=config,
        package_roots=search_roots(package_paths, os.environ),
        robot=robot,
        preset=preset,
    )


class _Commands(click.Group):
    """The command group, and the one place that maps errors to exit codes: an error of ours
    ends a command as one ``ERROR:`` line and its exit code, and so does an ``OSError`` no
    boundary expected (as a usage error), never a traceback. Commands just raise."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except ActFoveaError as err:
            echo_error(f"ERROR: {err.one_line()}")
            sys.exit(int(err.exit_code))
        except OSError as err:
            # A file that could not be opened, read or written where no boundary expected it.
            name = Path(os.fsdecode(err.filename)).name if err.filename else None
            error = UsageError(f"{err.strerror or type(err).__name__}", file=name)
            echo_error(f"ERROR: {error.one_line()}")
            sys.exit(int(error.exit_code))


@click.group(cls=_Commands, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="actfovea")
def main() -> None:
    """Offline audit and counterfactual replay of VLA rollouts (ActFovea).

    Exit codes: 0 ok; 1 error (nothing usable, or a log in a batch failed); 2 usage error;
    3 finished with degraded input; 4 a --fail-on or regression check tripped.
    """


@main.command()
@click.argument("logs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print JSON (ns as strings) instead of text.")
@click.option("--steps", "with_steps", is_flag=True, help="Include the per-step table.")
@input_options
def info(
    logs: tuple[Path, ...],
    as_json: bool,
    with_steps: bool,
    topics_file: Path | None,
    policy_file: Path | None,
    urdf_file: Path | None,
    package_paths: tuple[Path, ...],
    config_file: Path | None,
) -> None:
    """Describe each LOG: format, steps, topics and roles, clocks, cameras, robot, policy.

    LOG is an MCAP file, a ROS 1 .bag file, a rosbag2 directory, or a folder: every log below it.
    """
    from tqdm import tqdm

    from actfovea_replay.commands.info import format_info, info_one, info_to_dict

    logs = expanded_logs(logs)

    options = make_load_options(topics_file, policy_file, urdf_file, config_file, package_paths)
    codes: list[ExitCode] = []
    reports: list[dict[str, Any]] = []
    failed: list[dict[str, str]] = []
    texts: list[str] = []
    progress = tqdm(
        logs, desc="info", unit="log", disable=None if len(logs) > 1 else True, file=sys.stderr
    )
    for path in progress:
        try:
            result = info_one(path, options, with_steps=with_steps)
        except ActFoveaError as err:
            echo_error(f"ERROR: {err.one_line()}")
            failed.append({"file": path.name, "error": err.one_line()})
            codes.append(err.exit_code)
            continue
        for problem in result.problems:
            echo_error(f"WARNING: {problem.one_line()}")
        codes.append(result.exit_code)
        if as_json:
            reports.append(info_to_dict(result))
        else:
            texts.append(format_info(result))
    if as_json:
        document = {
            "tool": "actfovea info",
            "version": __version__,
            "config": options.config.to_dict(),
            "logs": reports,
            "failed": failed,
        }
        click.echo(json.dumps(document, indent=2, sort_keys=True))
    else:
        if texts:
            click.echo("\n\n".join(texts))
        if failed and len(logs) > 1:
            names = ", ".join(f["file"] for f in failed)
            echo_error(f"ERROR: {len(failed)} of {len(logs)} log(s) failed: {names}")
    sys.exit(int(combine_exit_codes(codes)))


class _StepProgressBar:
    """``AuditProgress`` as a tqdm bar per log (or eval run) on stderr (``enabled=None``: only
    on a TTY)."""

    def __init__(self, enabled: bool | None) -> None:
        self.disable = None if enabled is None else not enabled
        self.bar: Any = None

    def begin(self, log_name: str, expected_steps: int | None, unit: str = "step") -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=expected_steps,
            desc=log_name,
            unit=unit,
            file=sys.stderr,
            disable=self.disable,
            leave=False,
        )

    def advance(self) -> None:
        if self.bar is not None:
            self.bar.update(1)

    def end(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


@main.command()
@click.argument("logs", nargs=-1, required=True, metavar="LOG...", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    "output",
    required=True,
    metavar="DATASET",
    type=click.Path(path_type=Path),
    help="The dataset to write: a new folder (lerobot) or a new .hdf5 file (hdf5).",
)
@click.option(
    "--to", "to", type=click.Choice(["lerobot", "hdf5"]), default="lerobot", show_default=True
)
@click.option(
    "--no-calibration",
    "no_calibration",
    is_flag=True,
    help="Leave the cameras' intrinsics and extrinsics out, as real datasets do.",
)
@click.option(
    "--codec",
    type=click.Choice(["h264", "av1", "mpeg4"]),
    default="h264",
    show_default=True,
    help="Video codec of a LeRobot dataset (libx264, libsvtav1, mpeg4: what FFmpeg has).",
)
@click.option(
    "--lerobot-version",
    "lerobot_version",
    type=click.Choice(["3.0", "2.1"]),
    default="3.0",
    show_default=True,
    help="LeRobot codebase_version to write.",
)
@click.option(
    "--images",
    type=click.Choice(["video", "parquet"]),
    default="video",
    show_default=True,
    help="LeRobot images as MP4 video or as PNG bytes in the table.",
)
@input_options
def convert(
    logs: tuple[Path, ...],
    output: Path,
    to: str,
    no_calibration: bool,
    codec: str,
    lerobot_version: str,
    images: str,
    topics_file: Path | None,
    policy_file: Path | None,
    urdf_file: Path | None,
    package_paths: tuple[Path, ...],
    config_file: Path | None,
) -> None:
    """Write each LOG as one episode of a dataset (LeRobot v3.0 with MP4, or HDF5).

    Beside the data go the roles sidecar, the URDF and (unless --no-calibration) the cameras'
    calibration, so `actfovea audit DATASET` reads it back. The logs are never modified.
    """
    from actfovea_replay.commands.convert import convert_logs

    options = make_load_options(topics_file, policy_file, urdf_file, config_file, package_paths)
    result = convert_logs(
        expanded_logs(logs),
        output,
        options,
        to=to,
        calibration=not no_calibration,
        codec=codec,
        version=f"v{lerobot_version}",
        images=images,
    )
    for note in result.notes:
        echo_error(f"WARNING: {note}")
    click.echo(f"{output.name}: {result.episodes} episode(s), {result.steps} step(s) ({to})")


@main.command()
@click.argument("logs", nargs=-1, required=True, metavar="LOG...", type=click.Path(path_type=Path))
@output_option("Output folder: DIR/<slug>/report.json, steps.parquet; DIR/summary.json, .parquet.")
@click.option(
    "--fail-on",
    "fail_on_text",
    default=None,
    metavar="TYPES|any",
    help="Exit 4 when a finding of these types exists (comma list of overlay, delay, freeze, "
    "drift; or any).",
)
@progress_option
@click.option(
    "--html",
    "with_html",
    is_flag=True,
    help="Also write a static page per log (DIR/<slug>/report.html) and DIR/index.html.",
)
@click.option(
    "--jobs",
    "-j",
    type=click.IntRange(min=1),
    default=None,
    help="Logs audited at once (worker processes; with --engine ray, the CPUs of a local "
    "cluster). Default: one per core on a multi-log run, else 1.",
)
@click.option(
    "--engine",
    type=click.Choice(["local", "ray"]),
    default="local",
    show_default=True,
    help="local: this machine (serial or a process pool); ray: one Ray task per log ([ray]).",
)
@click.option(
    "--address",
    metavar="RAY_ADDRESS",
    default=None,
    help="With --engine ray: a running cluster (e.g. ray://head:10001, or auto); default: "
    "start a local one.",
)
@click.option(
    "--force",
    is_flag=True,
    help="Audit every log again, even one whose report exists with the same content and "
    "config hashes (such logs are reused otherwise, so an interrupted batch resumes).",
)
@input_options
def audit(
    logs: tuple[Path, ...],
    output_dir: Path,
    fail_on_text: str | None,
    progress: bool | None,
    with_html: bool,
    jobs: int | None,
    engine: str,
    address: str | None,
    force: bool,
    topics_file: Path | None,
    policy_file: Path | None,
    urdf_file: Path | None,
    package_paths: tuple[Path, ...],
    config_file: Path | None,
) -> None:
    """Run the ActFovea monitor over each LOG and write its report folder under DIR.

    LOG is an MCAP file, a ROS 1 .bag file, a rosbag2 directory, or a folder: every log below it
    (a rerun over the same folder reuses the reports already written). Per log:
    DIR/<slug>/report.json (schemas/report.schema.json) and DIR/<slug>/steps.parquet; per run:
    DIR/summary.json and DIR/summary.parquet. Prints one line per log: verdict and findings.
    """
    from actfovea_replay.commands.audit import audit_logs, format_run, parse_fail_on
    from actfovea_replay.report.results import LogResult

    logs = expanded_logs(logs)
    fail_on = parse_fail_on(fail_on_text) if fail_on_text is not None else frozenset()
    options = make_load_options(topics_file, policy_file, urdf_file, config_file, package_paths)

    def report(result: LogResult) -> None:
        if result.error is not None:
            echo_error(f"ERROR: {result.error.one_line()}")
            return
        if result.reused:
            echo_error(
                f"note: {result.slug}: its report has the same content and config hashes; "
                "reused (--force audits it again)"
            )
        if result.outcome is not None:
            for problem in result.outcome.problems:
                echo_error(f"WARNING: {problem.one_line()}")

    from actfovea_replay.commands.engines import make_engine

    if address is not None and engine != "ray":
        raise click.UsageError("--address needs --engine ray")
    distinct = len(set(logs))
    workers = (
        jobs if jobs is not None else (min(os.cpu_count() or 1, distinct) if distinct > 1 else 1)
    )
    run = audit_logs(
        logs,
        output_dir,
        options,
        fail_on=fail_on,
        progress=_StepProgressBar(progress),
        on_result=report,
        engine=make_engine(
            engine, jobs=workers, address=address, progress=_StepProgressBar(progress)
        ),
        force=force,
    )
    for repeated in run.duplicates:
        echo_error(f"WARNING: {repeated.name}: given more than once; audited once")
    if with_html:
        from actfovea_replay.viz.html_report import write_html_reports

        write_html_reports(
            output_dir, [(result.path, result.slug) for result in run.results], options
        )
    click.echo(format_run(run))
    failed = [result for result in run.results if result.error is not None]
    if failed and len(run.results) > 1:
        names = ", ".join(result.slug for result in failed)
        echo_error(f"ERROR: {len(failed)} of {len(run.results)} log(s) failed: {names}")
    sys.exit(int(run.exit_code))


@main.command()
@click.argument("logs", nargs=-1, required=True, metavar="LOG...", type=click.Path(path_type=Path))
@output_option("Output folder: DIR/<slug>/replay.json and DIR/<slug>/decisions.parquet.")
@click.option(
    "--policy",
    "policy_spec",
    default="recorded",
    show_default=True,
    metavar="recorded|stub|openpi://HOST:PORT",
    help="Who answers the candidates: the log's own chunks (raw only), the simulator's stub, "
    "or an openpi policy server (pi0).",
)
@input_options
def replay(
    logs: tuple[Path, ...],
    output_dir: Path,
    policy_spec: str,
    topics_file: Path | None,
    policy_file: Path | None,
    urdf_file: Path | None,
    package_paths: tuple[Path, ...],
    config_file: Path | None,
) -> None:
    """Re-run monitor, router, candidate bank, verifier and executor over each LOG (open loop).

    Writes what the safeguard would have done: per query the threat, the candidates tried and
    their scores V_k, the chosen one, the execution mode and horizon; per log when safe failure
    would have fired, and the actions and motion after detection with and without it.
    """
    from actfovea_replay.commands.replay import (
        ReplayResult,
        format_results,
        policy_factory,
        replay_logs,
    )

    logs = expanded_logs(logs)
    factory = policy_factory(policy_spec)
    options = make_load_options(topics_file, policy_file, urdf_file, config_file, package_paths)

    def report(result: ReplayResult) -> None:
        if result.error is not None:
            echo_error(f"ERROR: {result.error.one_line()}")

    results, code = replay_logs(logs, output_dir, options, factory, on_result=report)
    click.echo(format_results(results))
    sys.exit(int(code))


@main.command()
@click.argument("log", metavar="LOG", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    "rrd",
    metavar="OUT.rrd",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the recording here (default: <slug>.rrd unless --spawn or --serve-web).",
)
@click.option("--spawn", is_flag=True, help="Stream to a native Rerun viewer (spawned).")
@click.option("--serve-web", is_flag=True, help="Serve a Rerun web viewer; Ctrl-C stops it.")
@click.option("--web-port", type=click.IntRange(1, 65535), help="Port of the web viewer.")
@audit_dir_option(
    help_text="Root folder of an audit run (`actfovea audit -o DIR`; a replay into the same "
    "DIR adds its decisions). Without it, the log is audited now."
)
@input_options
def view(
    log: Path,
    rrd: Path | None,
    spawn: bool,
    serve_web: bool,
    web_port: int | None,
    audit_dir: Path | None,
    topics_file: Path | None,
    policy_file: Path | None,
    urdf_file: Path | None,
    package_paths: tuple[Path, ...],
    config_file: Path | None,
) -> None:
    """Open LOG's risk timelines, foveae, findings and decisions in Rerun.

    Per camera the image with the preserve mask, contact centre, motion corridor, observed centre
    and overlay boxes; the risk R_t, each camera's consistency components, the lag and the
    verifier scores as time series; router state and findings on a state timeline; the tcp path,
    predicted chunk paths and camera frusta in 3D. Timelines: `step` and `log_time`. The
    recording id is the log's content hash.
    """
    from actfovea_replay.atomic import check_output_file
    from actfovea_replay.commands.view import view_log
    from actfovea_replay.report.slugs import slug_for

    if spawn and serve_web:
        raise click.UsageError("--spawn and --serve-web are exclusive")
    if rrd is None and not (spawn or serve_web):
        rrd = Path(f"{slug_for([log])[0]}.rrd")
    options = make_load_options(topics_file, policy_file, urdf_file, config_file, package_paths)
    if rrd is not None:
        check_output_file(log, rrd, inputs=options.input_files())
    result = view_log(
        log,
        options,
        audit_dir=audit_dir,
        rrd=rrd,
        spawn=spawn,
        serve_web=serve_web,
        web_port=web_port,
    )
    target = str(rrd) if rrd is not None else "the viewer"
    click.echo(
        f"{printable(log.name)}: {result.steps} steps, {result.findings} finding(s) -> {target} "
        f"(recording id {result.recording_id[:16]}...)"
    )
    if result.url is not None:
        click.echo(f"serving the web viewer for {result.url}; Ctrl-C to stop")
        _wait_for_interrupt()


@main.command()
@click.argument("log", metavar="LOG", type=click.Path(path_type=Path))
@audit_dir_option(
    required=True,
    help_text="Root folder of an audit run (`actfovea audit -o DIR`) that holds this log's report.",
)
@click.option(
    "-o",
    "--output",
    "output",
    required=True,
    metavar="ANNOTATED.mcap",
    type=click.Path(dir_okay=False, path_type=Path),
    help="The sidecar MCAP to write.",
)
@input_options
def export(
    log: Path,
    audit_dir: Path,
    output: Path,
    topics_file: Path | None,
    policy_file: Path | None,
    urdf_file: Path | None,
    package_paths: tuple[Path, ...],
    config_file: Path | None,
) -> None:
    """Write a sidecar MCAP of LOG's audit for Foxglove and other MCAP tools.

    Findings as events (/actfovea/events, and one MCAP metadata record each), per-camera image
    annotations (contact centre, corridor, observed centre, overlay boxes) as
    foxglove.ImageAnnotations on /actfovea/<view>/annotations, and the per-step risk on
    /actfovea/risk, all JSON-encoded. Open it in Foxglove together with LOG.
    """
    from actfovea_replay.commands.view import find_audit_folder
    from actfovea_replay.viz.foxglove_export import export_annotated_mcap
    from actfovea_replay.viz.scene import AuditResults

    options = make_load_options(topics_file, policy_file, urdf_file, config_file, package_paths)
    results = AuditResults.load(find_audit_folder(audit_dir, log))
    summary = export_annotated_mcap(results, log, options, output)
    for warning in summary.warnings:
        echo_error(f"WARNING: {log.name}: {warning}")
    click.echo(
        f"{printable(log.name)}: {summary.steps} steps, {summary.events} finding event(s), "
        f"{summary.total_messages} messages -> {output}"
    )


@main.command()
@click.argument("expectations_file", metavar="EXPECTATIONS", type=click.Path(path_type=Path))
@click.option(
    "--logs",
    "logs_dir",
    metavar="DIR",
    type=click.Path(file_okay=False, path_type=Path),
    help="Folder the entries' paths and globs are relative to (default: the file's folder).",
)
@click.option(
    "--junit",
    "junit_file",
    metavar="OUT.xml",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write JUnit XML (one testcase per log) for CI.",
)
@click.option(
    "-o",
    "--output",
    "output_dir",
    metavar="DIR",
    type=click.Path(file_okay=False, path_type=Path),
    help="Keep the audits (DIR/<slug>/report.json, ...) and DIR/regress.json here.",
)
@click.option(
    "--update-golden",
    is_flag=True,
    help="Rewrite the golden files after a deliberate change, and print what changed.",
)
@progress_option
@input_options
def regress(
    expectations_file: Path,
    logs_dir: Path | None,
    junit_file: Path | None,
    output_dir: Path | None,
    update_golden: bool,
    progress: bool | None,
    topics_file: Path | None,
    policy_file: Path | None,
    urdf_file: Path | None,
    package_paths: tuple[Path, ...],
    config_file: Path | None,
) -> None:
    """Audit every log EXPECTATIONS names and check what must hold for it.

    EXPECTATIONS (YAML or JSON, schemas/expectations.schema.json) lists logs or globs with their
    required findings (type, onset window, confidence), forbidden types, clean runs, the most
    false-alarm steps allowed and golden report/steps files. Prints a pass/fail table with the
    reason for each failure. Exit 0 when all pass, 4 when an expectation fails, 1 when a log
    cannot be audited, 2 for a usage error.
    """
    from actfovea_replay.commands.regress import (
        RegressOptions,
        format_run,
        junit_xml,
        run_regress,
    )
    from actfovea_replay.regress.expectations import load_expectations

    if not expectations_file.is_file():
        raise UsageError("no such expectations file", file=expectations_file.name)
    options = make_load_options(topics_file, policy_file, urdf_file, config_file, package_paths)
    expectations = load_expectations(expectations_file)
    if junit_file is not None:
        prepare_output_folder(junit_file.parent)  # before the audits
    run = run_regress(
        expectations,
        options,
        RegressOptions(
            logs_dir=logs_dir,
            output_dir=output_dir,
            update_golden=update_golden,
            progress=_StepProgressBar(progress),
        ),
    )
    if junit_file is not None:
        from actfovea_replay.atomic import write_text_atomically

        write_text_atomically(junit_file, junit_xml(run))
    if output_dir is not None:
        from actfovea_replay.atomic import write_text_atomically
        from actfovea_replay.report.files import json_text

        write_text_atomically(output_dir / "regress.json", json_text(run.to_dict()))
    for line in run.golden_updates:
        click.echo(f"golden {line}")
    click.echo(format_run(run))
    sys.exit(int(run.exit_code))


@main.command()
@click.argument("logs", nargs=-1, required=True, metavar="LOG...", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    "output",
    required=True,
    metavar="EXPECTATIONS.yaml",
    type=click.Path(dir_okay=False, path_type=Path),
    help="The expectations file to write (paths in it are relative to its folder).",
)
@click.option(
    "--onset-early",
    default=3,
    show_default=True,
    type=click.IntRange(min=0),
    help="Steps before the true onset a finding may start.",
)
@click.option(
    "--onset-late",
    default=10,
    show_default=True,
    type=click.IntRange(min=0),
    help="Steps after the true onset a finding may start.",
)
@click.option(
    "--golden",
    "golden_dir",
    metavar="SUBDIR",
    help="Also compare with golden report/steps files in SUBDIR (beside the file); create them "
    "with `regress --update-golden`.",
)
def expectations(
    logs: tuple[Path, ...],
    output: Path,
    onset_early: int,
    onset_late: int,
    golden_dir: str | None,
) -> None:
    """Write regression expectations from each LOG's recorded ground truth.

    The truth is the simulator's `<log>.truth.json` sidecar or the MCAP metadata record
    `actfovea.ground_truth`. A clean run must stay clean; a disturbed one must show a finding of
    its type starting within [onset - early, onset + late] steps and no other type. Logs without
    a ground truth are skipped with a warning.
    """
    from actfovea_replay.atomic import write_text_atomically
    from actfovea_replay.commands.regress import expectations_from_logs

    logs = expanded_logs(logs)
    base = output.parent if str(output.parent) else Path()
    built, skipped = expectations_from_logs(
        list(logs),
        base_dir=base,
        early_steps=onset_early,
        late_steps=onset_late,
        golden_dir=golden_dir,
    )
    for log in skipped:
        echo_error(f"WARNING: {log.name}: no ground truth (no .truth.json, no record); skipped")
    if not built.entries:
        raise UsageError("none of the logs has a ground truth", file=output.name)
    write_text_atomically(output, built.to_yaml())
    click.echo(f"{len(built.entries)} expectation(s) -> {output}")


@main.command()
@click.option(
    "--truth",
    "truth_paths",
    multiple=True,
    required=True,
    metavar="PATH",
    type=click.Path(path_type=Path),
    help="A <log>.truth.json, a log with a ground truth, or a folder searched for truth files "
    "(repeatable).",
)
@audit_dir_option(
    required=True, help_text="Root folder of an audit of those logs (`actfovea audit -o DIR`)."
)
@click.option(
    "--json",
    "json_file",
    metavar="OUT.json",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Also write every figure as JSON.",
)
@click.option(
    "--markdown",
    "markdown_file",
    metavar="OUT.md",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Also write the tables as Markdown.",
)
@click.option(
    "--no-references",
    is_flag=True,
    help="Score ActFovea only (the references decode every frame of every log again).",
)
@input_options
def metrics(
    truth_paths: tuple[Path, ...],
    audit_dir: Path,
    json_file: Path | None,
    markdown_file: Path | None,
    no_references: bool,
    topics_file: Path | None,
    policy_file: Path | None,
    urdf_file: Path | None,
    package_paths: tuple[Path, ...],
    config_file: Path | None,
) -> None:
    """Detection metrics of an audit over a labelled corpus, next to simple references.

    Per disturbance type and overall: episode-level TPR, FPR, precision and F1; per-step
    precision and recall; detection latency (steps and ms: mean, median, p95); AUROC of R_t for
    disturbed against clean steps; a confusion matrix of predicted against true type. The same
    table scores a header-stamp age check, ffmpeg-style frame-difference freeze detection (its
    defaults, and tuned) and the paper's timestamp-only hold.
    """
    from actfovea_replay.atomic import write_text_atomically
    from actfovea_replay.regress.corpus_metrics import (
        collect_cases,
        corpus_metrics,
        format_metrics,
    )
    from actfovea_replay.report.files import json_text

    options = make_load_options(topics_file, policy_file, urdf_file, config_file, package_paths)
    cases = collect_cases(list(truth_paths), audit_dir, options)
    report = corpus_metrics(cases, options, references=not no_references)
    text = format_metrics(report)
    if json_file is not None:
        write_text_atomically(json_file, json_text(report.to_dict()))
    if markdown_file is not None:
        write_text_atomically(markdown_file, text + "\n")
    click.echo(text)


def _wait_for_interrupt() -> None:
    import time

    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        return


@main.command(name="eval")
@click.option("--task", default="pick_place", show_default=True, help="reach, pick or pick_place.")
@click.option("--robot", default="panda", show_default=True, help="panda or ur5e.")
@click.option("--episodes", default=5, show_default=True, type=click.IntRange(min=1))
@click.option("--seed", default=0, show_default=True, type=int, help="First episode seed.")
@click.option(
    "--disturb",
    "disturb_list",
    default="clean,overlay,delay,drift,freeze",
    show_default=True,
    help="Comma list of clean, overlay, delay, drift, freeze (each with its default parameters).",
)
@click.option(
    "--methods",
    "method_list",
    default="base,actfovea,clip-smooth,short-horizon,timestamp-hold",
    show_default=True,
    help="Comma list of base, actfovea, clip-smooth, short-horizon, timestamp-hold.",
)
@click.option(
    "--ablate",
    "ablate_list",
    default="",
    help="Comma list of safeguard components to switch off, one run each (threat-typing, "
    "recovery-bank, candidate-expansion, action-verification, hold-safe-fail).",
)
@click.option(
    "--fovea",
    "fovea_list",
    default="dynamic",
    show_default=True,
    help="Comma list of foveated regions to compare: dynamic (ActFovea's), contact-only, "
    "static; each other than dynamic adds a run of the safeguard.",
)
@click.option("--jobs", default=1, show_default=True, type=click.IntRange(min=1))
@output_option("Output folder: tables.md, success.csv, success.png, episodes.csv, eval.json.")
@click.option(
    "--config",
    "config_file",
    default=None,
    type=click.Path(dir_okay=False, path_type=Path),
    help="actfovea config YAML/JSON (schemas/config.schema.json).",
)
def eval_command(
    task: str,
    robot: str,
    episodes: int,
    seed: int,
    disturb_list: str,
    method_list: str,
    ablate_list: str,
    fovea_list: str,
    jobs: int,
    output_dir: Path,
    config_file: Path | None,
) -> None:
    """Closed-loop experiments in the simulator with the policy stub: every method on the same
    seeds under each disturbance; prints the success, Gain/NRR and freeze tables."""
    from actfovea_replay.commands.eval import grid, markdown, run_grid, write_outputs
    from actfovea_replay.safeguard.core import ABLATIONS, FOVEA_VARIANTS

    ablations = [a.strip() for a in ablate_list.split(",") if a.strip()]
    unknown = [a for a in ablations if a not in ABLATIONS]
    if unknown:
        raise UsageError(f"unknown --ablate {unknown[0]!r}: expected {', '.join(ABLATIONS)}")
    foveae = [f.strip() for f in fovea_list.split(",") if f.strip()]
    unknown = [f for f in foveae if f not in FOVEA_VARIANTS]
    if unknown:
        raise UsageError(f"unknown --fovea {unknown[0]!r}: expected {', '.join(FOVEA_VARIANTS)}")
    config = load_config_option(config_file)
    prepare_output_folder(output_dir)  # before the episodes, not after an hour of them
    specs = grid(
        task=task,
        robot=robot,
        seeds=list(range(seed, seed + episodes)),
        disturbances=[d.strip() for d in disturb_list.split(",") if d.strip()],
        methods=[m.strip() for m in method_list.split(",") if m.strip()]
        + [f"actfovea-without-{a}" for a in ablations]
        + [f"actfovea-fovea-{f}" for f in foveae if f != "dynamic"],
    )
    progress = _StepProgressBar(None)
    progress.begin("eval", len(specs), unit="episode")
    try:
        results = run_grid(specs, config, jobs=jobs, on_result=lambda _: progress.advance())
    finally:
        progress.end()
    write_outputs(results, config, output_dir)
    click.echo(markdown(results), nl=False)


def _parse_disturb(spec: str) -> Any:
    from actfovea_replay.disturb import parse_disturbance

    return parse_disturbance(spec)
    return None


@main.command()
@click.option("--task", default="pick_place", show_default=True, help="reach, pick or pick_place.")
@click.option("--robot", default="panda", show_default=True, help="panda or ur5e.")
@click.option("--seed", default=0, show_default=True, type=int, help="Episode seed (first of N).")
@click.option("--episodes", default=1, show_default=True, type=click.IntRange(min=1))
@click.option(
    "--disturb",
    default="none",
    show_default=True,
    help="none, or overlay|delay|freeze|drift[:key=value,...] (docs/simulation.md).",
)
@click.option("--image-size", default=128, show_default=True, type=int)
@click.option("--horizon", default=10, show_default=True, type=click.IntRange(min=1))
@click.option("--replan-steps", default=5, show_default=True, type=click.IntRange(min=1))
@click.option("--raw-images", is_flag=True, help="Record sensor_msgs/Image rgb8 instead of JPEG.")
@click.option("--jpeg-quality", default=90, show_default=True, type=click.IntRange(1, 100))
@click.option(
    "--pause",
    default=None,
    metavar="START:STEPS",
    help="Make the policy hold still for STEPS steps from step START (a legitimate pause).",
)
@click.option(
    "--format",
    "log_format",
    type=click.Choice(["mcap", "ros2-bag-sqlite3", "ros2-bag-mcap", "ros1-bag"]),
    default=None,
    help="Log format (default: from the output name: .mcap, .bag, else a rosbag2 directory).",
)
@click.option("-o", "--output", required=True, type=click.Path(path_type=Path), help="Output log.")
def simulate(
    task: str,
    robot: str,
    seed: int,
    episodes: int,
    disturb: str,
    image_size: int,
    horizon: int,
    replan_steps: int,
    raw_images: bool,
    jpeg_quality: int,
    pause: str | None,
    log_format: str | None,
    output: Path,
) -> None:
    """Run closed-loop episodes in the MuJoCo tabletop and record each as a robot log.

    With --episodes N > 1, episode i (seed S+i) is written as <stem>_seed<S+i><suffix>.
    """
    from tqdm import tqdm

    from actfovea_replay.commands.simulate import SimulateOptions, simulate_episode
    from actfovea_replay.ingest.readers.base import LogFormat

    config = _parse_disturb(disturb)
    chosen = LogFormat(log_format) if log_format else _format_from_name(output)
    prepare_output_folder(output.parent)
    for index in range(episodes):
        episode_seed = seed + index
        path = output
        if episodes > 1:
            path = output.with_name(f"{output.stem}_seed{episode_seed}{output.suffix}")
        options = SimulateOptions(
            task=task,
            robot=robot,
            seed=episode_seed,
            image_size=image_size,
            disturbance=config,
            horizon=horizon,
            replan_steps=replan_steps,
            compressed=not raw_images,
            jpeg_quality=jpeg_quality,
            log_format=chosen,
            pause=_parse_pause(pause),
        )
        with tqdm(desc=path.name, unit="step", disable=None, file=sys.stderr, leave=False) as bar:

            def advance(_: int, bar: Any = bar) -> None:
                bar.update(1)

            outcome = simulate_episode(path, options, on_step=advance)
        verdict = "success" if outcome.success else "failure"
        click.echo(
            f"{outcome.log}: {task} {robot} seed {episode_seed} "
            f"[{outcome.ground_truth.spec or 'none'}] {verdict} after {outcome.steps} steps"
        )


def _parse_pause(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    start, _, steps = text.partition(":")
    try:
        return int(start), int(steps)
    except ValueError:
        raise click.BadParameter(
            f"expected START:STEPS, got {text!r}", param_hint="--pause"
        ) from None


def _format_from_name(path: Path) -> Any:
    from actfovea_replay.ingest.readers.base import LogFormat

    if path.suffix == ".mcap":
        return LogFormat.MCAP
    if path.suffix == ".bag":
        return LogFormat.ROS1
    return LogFormat.ROS2_SQLITE3


@main.command()
@click.argument("log", type=click.Path(path_type=Path))
@click.option(
    "--disturb", required=True, help="overlay|delay|freeze[:key=value,...] (drift needs simulate)."
)
@click.option(
    "-o", "--output", required=True, type=click.Path(path_type=Path), help="Output .mcap."
)
@input_options
def inject(
    log: Path,
    disturb: str,
    output: Path,
    topics_file: Path | None,
    policy_file: Path | None,
    urdf_file: Path | None,
    package_paths: tuple[Path, ...],
    config_file: Path | None,
) -> None:
    """Apply a disturbance offline to LOG's camera streams; write OUTPUT and its truth sidecar.

    The input is never modified. Everything but the disturbed frames is copied unchanged.
    """
    from actfovea_replay.commands.inject import inject_log

    options = make_load_options(topics_file, policy_file, urdf_file, config_file, package_paths)
    truth = inject_log(log, output, disturb, options=options)
    changed = truth.changed_frame_count
    click.echo(
        f"{printable(output.name)}: {truth.spec or 'none'} changed {changed} frame(s) of "
        f"{printable(log.name)}"
    )
