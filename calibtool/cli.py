"""calibtool: calibrate the extrinsics of a wheeled robot's 3D sensors and its odometry bias from logs.

Examples:

  calibtool inspect run1.bag                 # what is in a log, and what a calibration still needs
  calibtool config dump > my_robot.yaml      # every config key with its default and unit
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from calibtool import __version__
from calibtool.errors import EXIT_DEGENERATE, EXIT_FAILED, EXIT_NO_GAIN, CalibtoolError, OutputError, one_line

app = typer.Typer(
    no_args_is_help=True,
    add_completion=False,
    help=__doc__,
    rich_markup_mode="rich",
    pretty_exceptions_enable=False,
)
config_app = typer.Typer(no_args_is_help=True, help="Show and check configuration files.")
app.add_typer(config_app, name="config")
grr_app = typer.Typer(no_args_is_help=True, help="Gauge R&R studies over repeated calibrations.")
app.add_typer(grr_app, name="grr")

T = TypeVar("T")
_STATE: dict[str, bool] = {"debug": False}

# Options shared by several commands.
JsonOpt = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON instead of tables.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")]
LogsArg = Annotated[
    list[Path],
    typer.Argument(
        help="Log files or rosbag2 directories (.bag, .db3, .mcap, rosbag2 dir).", show_default=False
    ),
]


def _stderr(msg: str) -> None:
    typer.echo(msg, err=True)


def _run(fn: Callable[[], T]) -> T:
    """Run a command body; map calibtool errors to one line on stderr and an exit code."""
    try:
        return fn()
    except CalibtoolError as err:
        if _STATE["debug"]:
            raise
        _stderr(f"error: {one_line(str(err))}")
        raise typer.Exit(err.exit_code) from None
    except KeyboardInterrupt:
        _stderr("interrupted")
        raise typer.Exit(130) from None
    except (typer.Exit, typer.Abort):
        raise
    except Exception as err:  # an internal bug: one line, and how to see the traceback
        if _STATE["debug"]:
            raise
        _stderr(
            f"internal error: {type(err).__name__}: {one_line(str(err))} "
            "(rerun with --debug for the traceback)"
        )
        raise typer.Exit(70) from None


class _Bar:
    """A rich progress bar fed by ``(step, index, total)`` or ``fraction`` callbacks; silent if quiet."""

    def __init__(self, label: str, quiet: bool) -> None:
        self._progress: Any = None
        self._task: Any = None
        if not quiet and sys.stderr.isatty():
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

            self._progress = Progress(
                TextColumn(label),
                BarColumn(),
                TextColumn("{task.description}"),
                TimeElapsedColumn(),
                transient=True,
            )

    def __enter__(self) -> _Bar:
        if self._progress is not None:
            self._progress.__enter__()
            self._task = self._progress.add_task("", total=1.0)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)

    def steps(self, step: str, index: int, total: int) -> None:
        if self._progress is not None:
            self._progress.update(self._task, completed=index / max(total, 1), description=step)

    def fraction(self, done: float, what: str = "") -> None:
        if self._progress is not None:
            self._progress.update(self._task, completed=done, description=what)


def _table(title: str, header: list[str], rows: list[list[str]]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=title, show_lines=False)

    def numeric(cell: str) -> bool:
        return cell.replace(".", "", 1).replace("-", "", 1).replace("e", "", 1).isdigit() or cell == "-"

    for i, h in enumerate(header):
        right = bool(rows) and all(numeric(r[i]) for r in rows)
        table.add_column(h, justify="right" if right else "left")
    for r in rows:
        table.add_row(*r)
    Console(width=160).print(table)


def _print_json(data: Any) -> None:
    typer.echo(json.dumps(data, indent=2, sort_keys=False, default=str))


def _version_callback(value: bool) -> None:
    if not value:
        return
    lines = [f"calibtool {__version__}"]
    from importlib import import_module
    from importlib.metadata import PackageNotFoundError, version

    for module, dist in (
        ("rosbags", "rosbags"),
        ("mcap", "mcap"),
        ("gtsam", "gtsam"),
        ("open3d", "open3d-cpu"),
        ("kiss_icp", "kiss-icp"),
        ("numpy", "numpy"),
    ):
        try:
            import_module(module)
            try:
                ver = version(dist)
            except PackageNotFoundError:
                ver = version(module)
            lines.append(f"  {module} {ver}")
        except Exception as err:  # report a broken native dependency instead of crashing
            lines.append(f"  {module}: NOT IMPORTABLE ({type(err).__name__}: {one_line(str(err))})")
    from calibtool.io.pointcloud2 import decoder_kind

    lines.append(f"  PointCloud2 decoder: {decoder_kind()}")
    typer.echo("\n".join(lines))
    raise typer.Exit(1 if any("NOT IMPORTABLE" in ln for ln in lines) else 0)


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            callback=_version_callback,
            is_eager=True,
            help="Show versions (and check that the native dependencies import).",
        ),
    ] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks of errors.")] = False,
) -> None:
    _STATE["debug"] = debug


@config_app.command("dump")
def config_dump(
    config: Annotated[
        Path | None, typer.Option("--config", "-c", help="Show this file's effective config.")
    ] = None,
) -> None:
    """Print every config key with its default (or a file's effective config) as YAML.

    Example: calibtool config dump > my_robot.yaml
    """
    from calibtool.config import describe_config, dump_config, load_config

    def body() -> None:
        typer.echo(describe_config() if config is None else dump_config(load_config(config)), nl=False)

    _run(body)


@config_app.command("check")
def config_check(config: Annotated[Path, typer.Argument(help="YAML config to validate.")]) -> None:
    """Validate a config file; exit non-zero with the offending key when it is wrong.

    Example: calibtool config check configs/jeeves.yaml
    """
    from calibtool.config import load_config

    def body() -> None:
        cfg = load_config(config)
        typer.echo(f"{config}: ok ({len(cfg.sensors)} sensors, odometry model {cfg.robot.odometry.model})")

    _run(body)


@app.command("inspect")
def inspect_cmd(
    logs: LogsArg,
    base_frame: Annotated[
        str, typer.Option(help="The robot's base frame the sensors must connect to.")
    ] = "base_link",
    merge: Annotated[
        bool, typer.Option("--merge", help="Read all LOGs as one log (e.g. split .bag files).")
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """What a log holds, and what a calibration would still need.

    Per topic: type, count, rate, time span, frame; clouds: points per frame and fields; odometry:
    distance driven and rotation; the TF tree; missing pieces ("no tf_static for frame ...").

    Examples:
      calibtool inspect sample_logs/jeeves_room_fig8
      calibtool inspect --json run1.bag run2.bag
    """
    from rich.console import Console

    from calibtool.pipeline.inspect import inspect_logs

    def body() -> None:
        groups = [logs] if merge else [[p] for p in logs]
        reports = [inspect_logs(g, base_frame=base_frame) for g in groups]
        if as_json:
            _print_json([r.to_dict() for r in reports] if len(reports) > 1 else reports[0].to_dict())
            return
        console = Console(width=160)
        for r in reports:
            console.print(
                f"[bold]{', '.join(r.paths)}[/bold]: {r.message_count} messages over {r.duration_s:.2f} s"
            )
            for title, (cols, rows) in (("topics", r.topic_table()), ("TF tree", r.tf_table())):
                _table(title, list(cols), [list(row) for row in rows])
            console.print(f"missing for a calibration (base frame {r.base_frame}):")
            for m in r.missing or ("nothing",):
                console.print(f"  - {m}")
            if r.floor:
                console.print(f"heights: {r.floor['statement']}", markup=False)
            for w in r.warnings:
                console.print(f"  [yellow]warning[/yellow]: {w}")

    _run(body)


@app.command("simulate")
def simulate_cmd(
    out: Annotated[Path, typer.Option("--out", "-o", help="Log to write (a rosbag2 directory, or LOG.bag).")],
    world: Annotated[str | None, typer.Option(help="World name (configs/sim/worlds) or YAML path.")] = None,
    robot: Annotated[str, typer.Option(help="Robot name (configs/sim/robots) or YAML path.")] = "jeeves",
    motion: Annotated[
        str | None,
        typer.Option(help="Motion name (configs/sim/motions), motion YAML or a PLAN.yaml from plan-next."),
    ] = None,
    scenario: Annotated[
        str | None, typer.Option(help="Scenario name or YAML (world, robot, motion, seed, duration) instead.")
    ] = None,
    fmt: Annotated[str | None, typer.Option("--format", help="mcap, db3 or bag.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of every random draw: same seed, same bytes.")] = 0,
    duration: Annotated[
        float | None, typer.Option(help="Recording length, s (default: the motion + 0.5 s).")
    ] = None,
    start_pose: Annotated[
        str | None,
        typer.Option(
            "--start-pose",
            metavar="X,Y,YAW",
            help="base_link's start in the world frame: x, y in m, yaw in rad (default: the world's).",
        ),
    ] = None,
    odom_tf_only: Annotated[
        bool,
        typer.Option(
            "--odom-tf-only",
            help="Wheel odometry as odom -> base_link (or base_footprint) on /tf only, no /odom topic.",
        ),
    ] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing log.")] = False,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Record a synthetic log with known ground truth (LOG.truth.yaml and LOG.trajectory.tum beside it).

    Examples:
      calibtool simulate --world room --motion room_fig8 --out /tmp/fig8 --seed 1
      calibtool simulate --scenario jeeves_corridor --out /tmp/corridor --format bag
      calibtool simulate --world room --motion run1/PLAN.yaml --start-pose 0.4,-0.2,1.57 --out /tmp/next
      calibtool simulate --world room --robot jeeves_laser2d --motion room_fig8 --odom-tf-only --out /tmp/scan
    """
    from calibtool.errors import SimulationError
    from calibtool.pipeline.simulate import parse_start_pose, simulate, simulate_scenario

    def body() -> None:
        pose = parse_start_pose(start_pose) if start_pose is not None else None
        with _Bar("simulate", quiet or as_json) as bar:
            if scenario is not None:
                if world is not None or motion is not None:
                    raise SimulationError("give either --scenario or --world/--motion, not both")
                if pose is not None:
                    raise SimulationError(
                        "--start-pose goes with --world/--motion; a scenario sets its own start_pose"
                    )
                summary = simulate_scenario(
                    scenario,
                    out,
                    fmt=fmt,  # type: ignore[arg-type]  # checked by simulate()
                    force=force,
                    progress=bar.fraction,
                    odom_tf_only=odom_tf_only,
                )
            else:
                if world is None or motion is None:
                    raise SimulationError(
                        "--world and --motion are required without --scenario "
                        "(e.g. --world room --motion room_fig8)"
                    )
                summary = simulate(
                    world,
                    robot,
                    motion,
                    out,
                    fmt=fmt or "mcap",  # type: ignore[arg-type]  # checked by simulate()
                    seed=seed,
                    force=force,
                    progress=bar.fraction,
                    duration_s=duration,
                    start_pose=pose,
                    odom_tf_only=odom_tf_only,
                )
        info = {
            "log": str(summary.log_path),
            "truth": str(summary.truth_path),
            "format": summary.fmt,
            "seed": summary.seed,
            "duration_s": summary.duration_s,
            "size_bytes": summary.size_bytes,
            "wall_time_s": summary.wall_time_s,
            "real_time_factor": summary.duration_s / summary.wall_time_s if summary.wall_time_s else None,
            "messages": summary.message_counts,
        }
        if as_json:
            _print_json(info)
        else:
            typer.echo(
                f"wrote {summary.log_path} ({summary.size_bytes / 1e6:.1f} MB, {summary.duration_s:.1f} s of "
                f"recording in {summary.wall_time_s:.1f} s) and {summary.truth_path}"
            )

    _run(body)


@app.command("solve")
def solve_cmd(
    logs: LogsArg,
    out: Annotated[Path, typer.Option("--out", "-o", help="Run directory to create.")],
    config: Annotated[
        Path | None, typer.Option("--config", "-c", help="YAML config (default: from the log).")
    ] = None,
    em: Annotated[
        bool,
        typer.Option(
            "--em/--no-em",
            help="EM refinement: re-associate the planes under the solution and re-solve until stable "
            "(on by default: without it a wrong association can hold a lever arm centimetres off).",
        ),
    ] = True,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing run directory.")] = False,
    no_html: Annotated[bool, typer.Option("--no-html", help="Skip report.html (faster).")] = False,
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs",
            "-j",
            min=1,
            help="Sensors measured and figures drawn at once, in processes (default: the cores).",
        ),
    ] = None,
    cache: Annotated[
        Path | None,
        typer.Option(
            "--cache",
            help="Front-end cache directory: a log measured there before with the same settings is not "
            "measured again (KISS-ICP, planes); for solving every log again after each new drive.",
        ),
    ] = None,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Calibrate every 3D sensor's extrinsic and the odometry bias from one or more logs.

    Without --config: the sensors are the log's PointCloud2 topics, the odometry its
    nav_msgs/Odometry topic, the initial guesses its /tf_static. Writes result.json,
    calibration.yaml, a URDF snippet, a ROS 2 launch file, TUM trajectories and report.html.

    Exit status: 0 ok (every parameter determined within its tolerance: deploy the run's files);
    6 degenerate (some parameter is not determined by the data: calibration.yaml, the URDF and the
    launch file hold it at its initial guess, marked as such; or only weakly: its estimate, marked
    weak); 7 failed (no calibration.yaml, URDF or launch file; result.json and
    report.html say why); 2-5 an error before a result (config, log, front end or solver, output).

    Examples:
      calibtool solve sample_logs/jeeves_room_fig8 --out runs/fig8
      calibtool solve day1.bag day2.bag --config configs/jeeves.yaml --out runs/both --em
      calibtool solve log_0 log_1 --cache runs/cache --out runs/two  # log_0 measured once
    """
    from calibtool.config import load_config
    from calibtool.pipeline.solve import solve_logs
    from calibtool.report import write_run_dir
    from calibtool.report.deploy import plan_deployment
    from calibtool.report.run_dir import check_target, run_json_dict
    from calibtool.result import format_quantity

    def body() -> str:
        cfg = load_config(config)
        check_target(out, force)  # refuse before minutes of work, not after
        with _Bar("solve", quiet or as_json) as bar:
            n_jobs = jobs if jobs is not None else (os.cpu_count() or 1)
            result = solve_logs(
                logs,
                cfg,
                em=em,
                command=["calibtool", *sys.argv[1:]],
                progress=bar.fraction,
                jobs=n_jobs,
                cache_dir=cache,
            )
            bar.fraction(1.0, "writing")
            write_run_dir(result, out, force=force, html=not no_html, jobs=n_jobs)
        dep = plan_deployment(result)
        if as_json:
            _print_json(run_json_dict(result, dep))
            return result.status.value
        rows = [
            [
                p.label,
                format_quantity(p.value, p.unit),
                format_quantity(p.sigma, p.unit),
                p.verdict.value if p.verdict is not None else "-",
            ]
            for p in result.parameters()
        ]
        _table(
            f"calibration ({result.status.value}) -> {out}", ["parameter", "value", "sigma", "verdict"], rows
        )
        for line in result.unobservable_directions:
            typer.echo(f"  not determined: {line}")
        for line in result.notes:
            typer.echo(f"  note: {line}")
        if result.floor is not None:
            typer.echo(f"  z: {result.floor.statement}")
        for name, m in result.map_consistency.items():
            typer.echo(
                f"  map: {name} scan-to-map residual median {format_quantity(m.before_median_m, 'm')} -> "
                f"{format_quantity(m.after_median_m, 'm')}, p90 {format_quantity(m.before_p90_m, 'm')} -> "
                f"{format_quantity(m.after_p90_m, 'm')} (before -> after calibration)"
            )
        typer.echo(dep.reason)
        return result.status.value

    status = _run(body)
    code = {"degenerate": EXIT_DEGENERATE, "failed": EXIT_FAILED}.get(status, 0)
    if code:
        raise typer.Exit(code)


@app.command("batch")
def batch_cmd(
    manifest: Annotated[
        str,
        typer.Argument(
            help="Manifest (.csv: robot,recorded,log[,config,group]; .yaml: jobs:), a directory of logs "
            "or a quoted glob ('logs/*.mcap').",
            show_default=False,
        ),
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Batch directory (created; reused on a rerun).")],
    config: Annotated[
        Path | None, typer.Option("--config", "-c", help="Config of the jobs whose row names none.")
    ] = None,
    jobs: Annotated[
        int | None,
        typer.Option("--jobs", "-j", min=1, help="Workers, one log each at a time (default: the cores)."),
    ] = None,
    dask: Annotated[
        bool, typer.Option("--dask", help="Run on a Dask LocalCluster of --jobs workers.")
    ] = False,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Run on an existing Dask cluster, e.g. tcp://head:8786.")
    ] = None,
    timeout_s: Annotated[
        float, typer.Option("--timeout-s", min=0.1, help="How long to wait for --scheduler to answer, s.")
    ] = 10.0,
    retries: Annotated[
        int, typer.Option("--retries", min=0, help="Times a job whose worker died is run again.")
    ] = 2,
    em: Annotated[bool, typer.Option("--em/--no-em", help="EM refinement in every solve (as solve).")] = True,
    force: Annotated[
        bool, typer.Option("--force", help="Redo jobs already finished with the same inputs.")
    ] = False,
    no_html: Annotated[bool, typer.Option("--no-html", help="Skip fleet.html.")] = False,
    run_html: Annotated[
        bool, typer.Option("--run-html", help="Write report.html in every run directory.")
    ] = False,
    grr_study: Annotated[
        Path | None,
        typer.Option(
            "--grr-study", help="Also write a Gauge R&R study file (part = robot, operator = group)."
        ),
    ] = None,
    cache: Annotated[
        Path | None,
        typer.Option(
            "--cache",
            help="Front-end cache directory the jobs share (as solve --cache): a log two jobs solve is "
            "measured once; on a cluster, a directory every worker sees.",
        ),
    ] = None,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Solve many logs (a fleet) as `calibtool solve` would, one run directory each, and report drift.

    Writes OUT/runs/<job>/, OUT/batch.json (every job's status, exit code, time, inputs),
    OUT/fleet.csv (one row per job, every parameter with sigma and verdict), OUT/fleet.json and
    OUT/fleet.html (per robot: parameter histories and flags: re-calibrate, record a better drive,
    failed). A rerun skips jobs finished with the same inputs and config. See docs/batch.md.

    Exit status: 0 every job gave a result; 7 some job failed (batch.json says why); 2 a bad
    manifest or option, no Dask, a scheduler not answering.

    Examples:
      calibtool batch fleet.csv --out fleet/ --jobs 2
      calibtool batch 'logs/*.mcap' --out fleet/ --dask
      calibtool batch fleet.yaml --out fleet/ --scheduler tcp://head:8786 --grr-study fleet/study.yaml
    """
    from calibtool.batch.backends import DaskBackend, ProcessPool
    from calibtool.batch.manifest import read_manifest
    from calibtool.batch.run import run_batch
    from calibtool.config import load_config
    from calibtool.errors import BatchError

    def body() -> int:
        if config is not None:
            load_config(config)  # refuse a bad config before any work
        job_list = read_manifest(manifest)
        for cfg in {j.config for j in job_list if j.config is not None}:
            load_config(cfg)
        if dask and scheduler:
            raise BatchError("give either --dask (a local cluster) or --scheduler ADDRESS, not both")
        n = jobs if jobs is not None else (os.cpu_count() or 1)
        backend: Any = (
            DaskBackend(n, retries, scheduler, timeout_s) if dask or scheduler else ProcessPool(n, retries)
        )
        with _Bar("batch", quiet or as_json) as bar, backend:

            def progress(c: Any) -> None:
                bar.fraction(
                    c.done / max(c.total, 1),
                    f"{c.done}/{c.total} done, {c.failed} failed, {c.running} running"
                    + (f", {c.skipped} skipped" if c.skipped else ""),
                )

            summary = run_batch(
                job_list,
                out,
                backend,
                config=config,
                em=em,
                html=not no_html,
                run_html=run_html,
                force=force,
                grr_study_path=grr_study,
                progress=progress,
                command=("calibtool", "batch", manifest),
                cache=cache,
            )
        c = summary.counts
        if as_json:
            _print_json(
                {
                    "out": str(out),
                    "counts": vars(c),
                    "flagged": summary.flagged,
                    "files": [str(f) for f in summary.files],
                    "jobs": summary.entries,
                }
            )
        else:
            rows = [
                [
                    e["name"],
                    e["status"] + (" (skipped)" if e["skipped"] else ""),
                    str(e["exit_code"]),
                    "-" if e["time_s"] is None else f"{e['time_s']:.1f}",
                    e["reason"] or "",
                ]
                for e in summary.entries
            ]
            _table(
                f"batch -> {out} ({backend.kind}, {backend.workers} workers)",
                ["job", "status", "exit", "time s", "reason"],
                rows,
            )
            typer.echo(
                f"{c.done} jobs: {c.done - c.failed} with a result, {c.failed} failed, {c.skipped} skipped "
                f"as finished; {summary.time_s:.1f} s"
            )
            typer.echo(f"flagged robots: {', '.join(summary.flagged) or 'none'} (see {out / 'fleet.json'})")
        return EXIT_FAILED if c.failed else 0

    code = _run(body)
    if code:
        raise typer.Exit(code)


@app.command("plan-next")
def plan_next_cmd(
    run: Annotated[Path, typer.Argument(help="Run directory of a `calibtool solve` (holds belief.npz).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="PLAN.yaml to write (plan.png beside it).")],
    config: Annotated[
        Path | None,
        typer.Option(
            "--config", "-c", help="YAML config whose planning section to use (default: the run's)."
        ),
    ] = None,
    horizon: Annotated[
        int | None, typer.Option("--horizon", help="Primitives per plan, 1-6 (planning.horizon).")
    ] = None,
    budget_s: Annotated[
        float | None, typer.Option("--budget-s", help="Longest drive to plan, s (planning.budget_s).")
    ] = None,
    cost: Annotated[
        str | None,
        typer.Option("--cost", help="worst (default), det (the proposal's determinant) or trace."),
    ] = None,
    no_plot: Annotated[bool, typer.Option("--no-plot", help="Skip plan.png.")] = False,
    jobs: Annotated[
        int | None, typer.Option("--jobs", "-j", help="Processes evaluating candidates (default: the cores).")
    ] = None,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Plan the next drive that most reduces the calibration's uncertainty, from a solved run.

    Searches sequences of diff-drive primitives (straights, spins, arcs, figure-eight,
    back-and-forth, squares) that stay in the mapped free space, predicts the belief each would
    give, and writes the best as PLAN.yaml: status plan / converged (every sigma within its
    tolerance: stop recording) / no_gain (nothing reachable helps; `bottleneck` says why), the
    motion as primitives and as a [t_s, v_mps, w_radps] schedule, and the predicted sigmas.
    `calibtool simulate --motion PLAN.yaml` drives it.

    Exit status: 0 a plan, 0 converged, 9 no_gain; 8 cannot plan (no belief, failed solve, no free
    space around the start); 5 the plan cannot be written there; 2 a bad config or option.

    Examples:
      calibtool plan-next runs/fig8 --out runs/fig8/PLAN.yaml
      calibtool plan-next runs/short --out plan.yaml --horizon 2 --budget-s 60 --cost det
    """
    if "numpy" not in sys.modules:  # the candidates' matrices are small: one BLAS thread per process
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")  # (several threads per worker process halve the speed)
    from calibtool.pipeline.plan import plan_next
    from calibtool.planning.plan_file import write_plan_file

    def body() -> str:
        if not out.parent.is_dir():  # before the search, not after it
            raise OutputError(
                f"output directory {out.parent} for {out.name} does not exist; create it first "
                "(plan-next writes the plan file and plan.png there)"
            )
        with _Bar("plan-next", quiet or as_json) as bar:
            outcome = plan_next(
                run,
                config=config,
                horizon=horizon,
                budget_s=budget_s,
                cost=cost,
                jobs=jobs if jobs is not None else (os.cpu_count() or 1),
                progress=bar.fraction,
            )
            write_plan_file(out, outcome.plan)
            if not no_plot:
                from calibtool.pipeline.plan import write_plan_png

                write_plan_png(outcome, out.with_name("plan.png"))
        plan = outcome.plan
        if as_json:
            _print_json(
                {**plan.model_dump(mode="json"), "time_s": outcome.time_s, "candidates": outcome.candidates}
            )
            return plan.status
        typer.echo(
            f"{plan.status}: {len(plan.steps)} primitive(s), {plan.duration_s:.1f} s, "
            f"{plan.distance_m:.2f} m -> {out} ({outcome.candidates} candidates in {outcome.time_s:.1f} s)"
        )
        now, then = plan.current.labels(), plan.predicted.labels()
        rows = [
            [k, f"{now[k] / tol:.2f}", f"{then[k] / tol:.2f}"]
            for k, tol in plan.tolerances.items()
            if k in now and now[k] / tol > 1.0
        ]
        if rows:
            _table(
                "sigma / tolerance of the parameters not yet within it", ["parameter", "now", "after"], rows
            )
        for step in plan.steps:
            typer.echo(f"  {step.end_s:6.1f} s  {step.primitive}")
        if plan.bottleneck is not None:
            typer.echo(f"  bottleneck: {plan.bottleneck.parameter}: {plan.bottleneck.reason}")
        return plan.status

    status = _run(body)
    if status == "no_gain":
        raise typer.Exit(EXIT_NO_GAIN)


@app.command("compare")
def compare_cmd(
    result: Annotated[Path, typer.Argument(help="result.json, calibration.yaml or a run directory.")],
    truth: Annotated[Path, typer.Argument(help="LOG.truth.yaml or a calibration.yaml to compare against.")],
    as_json: JsonOpt = False,
) -> None:
    """Per-parameter errors of a calibration against a reference, and whether each lies within 3 sigma.

    Example: calibtool compare runs/fig8 sample_logs/jeeves_room_fig8.truth.yaml
    """
    from calibtool.pipeline.compare import compare

    def body() -> None:
        cmp = compare(result, truth)
        if as_json:
            _print_json(cmp.to_dict())
        else:
            typer.echo(cmp.pretty_str())

    _run(body)


@grr_app.command("report")
def grr_report_cmd(
    study: Annotated[
        Path, typer.Argument(help="Long CSV (part,operator,trial,value) or a study file (YAML/CSV).")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="Report directory to create.")],
    alpha: Annotated[
        float, typer.Option(help="Pool the part x operator interaction when its p >= alpha.")
    ] = 0.05,
    keep_interaction: Annotated[
        bool, typer.Option("--keep-interaction", help="Never pool the interaction.")
    ] = False,
    k: Annotated[
        float, typer.Option("--k", help="Study-variation multiplier: 6 (Minitab) or 5.15 (old AIAG).")
    ] = 6.0,
    tolerance: Annotated[
        float | None,
        typer.Option(help="Tolerance width USL-LSL for a long CSV (study files carry their own)."),
    ] = None,
    one_sided: Annotated[
        float | None, typer.Option(help="A one-sided specification limit for a long CSV.")
    ] = None,
    ci: Annotated[str, typer.Option("--ci", help="Confidence intervals: mls or satterthwaite.")] = "mls",
    ci_level: Annotated[float, typer.Option(help="Confidence level of the intervals.")] = 0.90,
    design: Annotated[str, typer.Option(help="auto, crossed or nested.")] = "auto",
    force: Annotated[bool, typer.Option("--force", help="Replace an existing report directory.")] = False,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Gauge R&R (ANOVA and Average-and-Range) of every calibration parameter across trials.

    Examples:
      calibtool grr report measurements.csv --out grr/ --tolerance 8
      calibtool grr report study.yaml --out grr/ --force
    """
    from calibtool.pipeline.grr import grr_report

    def body() -> None:
        with _Bar("Gauge R&R", quiet or as_json) as bar:
            res = grr_report(
                study,
                out,
                alpha=alpha,
                keep_interaction=keep_interaction,
                k=k,
                tolerance=tolerance,
                one_sided=one_sided,
                ci_method=ci,
                ci_level=ci_level,
                design=design,
                force=force,
                progress=bar.steps,
            )
        if as_json:
            _print_json(res.summary_dict())
            return
        rows = [
            [name, f"{sv:.2f}", "-" if tol is None else f"{tol:.2f}", str(ndc), str(verdict)]
            for name, sv, tol, ndc, verdict in res.summary_table()
        ]
        _table(
            f"Gauge R&R -> {out}", ["parameter", "%StudyVar GRR", "%Tolerance GRR", "ndc", "verdict"], rows
        )

    _run(body)


def main() -> None:
    """Console-script entry point."""
    app(prog_name="calibtool")


if __name__ == "__main__":  # pragma: no cover
    main()
