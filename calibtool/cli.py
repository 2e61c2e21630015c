"""calibtool: calibrate the extrinsics of a wheeled robot's 3D sensors and its odometry bias from logs.

Examples:

  calibtool inspect run1.bag                 # what is in a log, and what a calibration still needs
  calibtool config dump > my_robot.yaml      # every config key with its default and unit
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from calibtool import __version__
from calibtool.errors import CalibtoolError, one_line

app = typer.Typer(
    no_args_is_help=True,
    add_completion=False,
    help=__doc__,
    rich_markup_mode="rich",
    pretty_exceptions_enable=False,
)
config_app = typer.Typer(no_args_is_help=True, help="Show and check configuration files.")
app.add_typer(config_app, name="config")

T = TypeVar("T")
_STATE: dict[str, bool] = {"debug": False}

# Options shared by several commands.
JsonOpt = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON instead of tables.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")]
LogsArg = Annotated[
    list[Path],
    typer.Argument(help="Log files or rosbag2 directories (.bag, .db3, .mcap, rosbag2 dir).", show_default=False),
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
        _stderr(f"internal error: {type(err).__name__}: {one_line(str(err))} (rerun with --debug for the traceback)")
        raise typer.Exit(70) from None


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
    typer.echo("\n".join(lines))
    raise typer.Exit(1 if any("NOT IMPORTABLE" in ln for ln in lines) else 0)


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version_callback, is_eager=True,
                     help="Show versions (and check that the native dependencies import)."),
    ] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks of errors.")] = False,
) -> None:
    _STATE["debug"] = debug


@config_app.command("dump")
def config_dump(
    config: Annotated[Path | None, typer.Option("--config", "-c", help="Show this file's effective config.")] = None,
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


def main() -> None:
    """Console-script entry point."""
    app(prog_name="calibtool")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
