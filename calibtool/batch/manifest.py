"""The batch manifest: which logs to solve, of which robot, recorded when (docs/batch.md).

Three forms, told apart by the argument:

* a CSV file (``.csv``): header ``robot,recorded,log`` and optionally ``config,group``; ``log``
  holds one log or several separated by ``;`` (solved together as one job);
* a YAML file (``.yaml`` / ``.yml``): ``jobs:``, a list of mappings with the same keys (``log`` a
  path or a list of paths);
* a directory of logs or a glob (``logs/*.mcap``): one job per log, the robot its parent
  directory's name, recorded at the log's modification time (UTC).

Paths in a manifest are relative to the manifest's directory. ``recorded`` is an ISO date
(``2024-05-01``) or date and time (``2024-05-01T14:30:00``, an offset is converted to UTC).
Every problem is one line: file, row, what was expected, what was found, how to fix it.
"""

from __future__ import annotations

import csv
import glob
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import date, datetime, timezone
from pathlib import Path
from typing import Any

from calibtool.errors import BatchError
from calibtool.files import load_yaml

REQUIRED = ("robot", "recorded", "log")
OPTIONAL = ("config", "group")
LOG_SUFFIXES = (".bag", ".db3", ".mcap")
_ROBOT_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_GLOB_CHARS = set("*?[")


@dataclass(frozen=True)
class Job:
    """One solve of a batch: ``logs`` of ``robot`` recorded at ``recorded`` (naive UTC).

    name: unique in the batch, the name of its run directory. config: the YAML config of the solve,
    None for the batch's. group: the Gauge R&R operator (method or session) of the trial, or None.
    source: where the job was given, e.g. ``fleet.csv row 3`` (for messages).
    """

    name: str
    robot: str
    recorded: datetime
    logs: tuple[Path, ...]
    config: Path | None
    group: str | None
    source: str

    @property
    def recorded_iso(self) -> str:
        """``recorded`` as ISO text (seconds)."""
        return self.recorded.isoformat(timespec="seconds")


@dataclass(frozen=True)
class _Entry:
    robot: str
    recorded: datetime
    logs: tuple[Path, ...]
    config: Path | None
    group: str | None
    source: str


def _fail(where: str, field: str, expected: str, found: Any, fix: str) -> BatchError:
    return BatchError(f"{where}: {field}: expected {expected}, found {found!r}; {fix}")


def parse_recorded(value: Any, where: str) -> datetime:
    """``value`` (ISO text, a date or a datetime) as a naive UTC datetime."""
    if isinstance(value, datetime):
        dt = value
    elif isinstance(value, date):
        dt = datetime(value.year, value.month, value.day)
    else:
        text = str(value).strip() if value is not None else ""
        try:
            dt = datetime.fromisoformat(text.replace("Z", "+00:00"))
        except ValueError:
            raise _fail(
                where,
                "recorded",
                "an ISO date or date and time (2024-05-01 or 2024-05-01T14:30:00)",
                value,
                "write the recording date in ISO form",
            ) from None
    if dt.tzinfo is not None:
        dt = dt.astimezone(timezone.utc).replace(tzinfo=None)
    return dt


def _robot(value: Any, where: str) -> str:
    text = "" if value is None else str(value).strip()
    if not _ROBOT_RE.match(text):
        raise _fail(
            where,
            "robot",
            "a name of letters, digits, '_', '-' or '.'",
            value,
            "give every row the robot's name (e.g. jeeves-03)",
        )
    return text


def _path(base: Path, value: Any, where: str, field: str) -> Path:
    text = "" if value is None else str(value).strip()
    if not text:
        raise _fail(where, field, "a path", value, f"fill in the {field} column")
    p = Path(text)
    p = p if p.is_absolute() else base / p
    if not p.exists():
        raise _fail(
            where,
            field,
            "an existing path (relative to the manifest)",
            text,
            f"fix the path; it is resolved against {base}",
        )
    return p


def _logs(base: Path, value: Any, where: str) -> tuple[Path, ...]:
    if isinstance(value, (list, tuple)):
        items = [str(v) for v in value]
    elif isinstance(value, str):
        items = value.split(";")
    else:
        raise _fail(where, "log", "a path or a list of paths", value, "give the log file(s) of the job")
    items = [i.strip() for i in items if i.strip()]
    if not items:
        raise _fail(where, "log", "one or more log paths (several separated by ';')", value, "fill in log")
    return tuple(_path(base, i, where, "log") for i in items)


def _group(value: Any, where: str) -> str | None:
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    if not isinstance(value, (str, int)):
        raise _fail(where, "group", "a text label", value, "name the study's operator (method or session)")
    return str(value).strip()


def _entry(base: Path, row: Mapping[str, Any], where: str) -> _Entry:
    config = row.get("config")
    has_config = config is not None and str(config).strip() != ""
    return _Entry(
        robot=_robot(row.get("robot"), where),
        recorded=parse_recorded(row.get("recorded"), where),
        logs=_logs(base, row.get("log"), where),
        config=_path(base, config, where, "config") if has_config else None,
        group=_group(row.get("group"), where),
        source=where,
    )


def _read_csv(path: Path) -> list[_Entry]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as err:
        raise BatchError(f"manifest {path} is not UTF-8 text; save it as UTF-8 CSV") from err
    except OSError as err:
        raise BatchError(f"cannot read manifest {path}: {err.strerror or err}") from err
    reader = csv.reader(text.splitlines())
    header = next(reader, None)
    if header is None:
        raise BatchError(f"manifest {path} is empty; expected a header robot,recorded,log[,config,group]")
    columns = [h.strip() for h in header]
    missing = [c for c in REQUIRED if c not in columns]
    unknown = [c for c in columns if c not in REQUIRED + OPTIONAL]
    if missing or unknown or len(set(columns)) != len(columns):
        raise BatchError(
            f"{path.name} row 1: expected the header robot,recorded,log with optional config,group, "
            f"found {','.join(columns)!r}; "
            + (
                f"add {', '.join(missing)}"
                if missing
                else f"remove or rename {', '.join(unknown) or 'the repeat'}"
            )
        )
    out = []
    for values in reader:
        if not any(v.strip() for v in values):
            continue
        where = f"{path.name} row {reader.line_num}"
        if len(values) != len(columns):
            raise BatchError(
                f"{where}: expected {len(columns)} comma-separated values ({','.join(columns)}), "
                f"found {len(values)}; quote a value holding a comma"
            )
        out.append(_entry(path.parent, dict(zip(columns, values, strict=True)), where))
    return out


def _read_yaml(path: Path) -> list[_Entry]:
    data = load_yaml(path, "manifest", BatchError)
    if not isinstance(data, Mapping) or set(data) != {"jobs"} or not isinstance(data["jobs"], list):
        found = sorted(data) if isinstance(data, Mapping) else type(data).__name__
        raise BatchError(
            f"{path.name}: expected one key 'jobs' holding a list of mappings, found {found}; "
            "see docs/batch.md for the layout"
        )
    out = []
    for k, item in enumerate(data["jobs"], start=1):
        where = f"{path.name} jobs[{k}]"
        if not isinstance(item, Mapping):
            raise BatchError(f"{where}: expected a mapping (robot, recorded, log), found {item!r}")
        unknown = sorted(set(map(str, item)) - set(REQUIRED + OPTIONAL))
        if unknown:
            raise BatchError(
                f"{where}: unknown key {', '.join(unknown)}; the keys are robot, recorded, log, config, group"
            )
        out.append(_entry(path.parent, item, where))
    return out


def is_log(path: Path) -> bool:
    """A log file (``.bag``, ``.db3``, ``.mcap``) or a rosbag2 directory (holds metadata.yaml)."""
    if path.is_dir():
        return (path / "metadata.yaml").is_file()
    return path.is_file() and path.suffix.lower() in LOG_SUFFIXES


def _from_logs(paths: Sequence[Path], what: str) -> list[_Entry]:
    logs = [p for p in paths if is_log(p)]
    if not logs:
        raise BatchError(
            f"{what} holds no logs; expected .bag, .db3 or .mcap files or rosbag2 directories, "
            "or pass a manifest (.csv / .yaml)"
        )
    out = []
    for p in logs:
        when = datetime.fromtimestamp(p.stat().st_mtime, tz=timezone.utc).replace(tzinfo=None, microsecond=0)
        robot = p.resolve().parent.name
        out.append(_Entry(_robot(robot, str(p)), when, (p,), None, None, str(p)))
    return out


def _stamp(dt: datetime) -> str:
    return dt.strftime("%Y%m%d" if dt.time() == datetime.min.time() else "%Y%m%dT%H%M%S")


def _named(entries: list[_Entry]) -> list[Job]:
    jobs: list[Job] = []
    names: set[str] = set()
    seen: dict[tuple[str, datetime, tuple[Path, ...]], str] = {}
    for e in entries:
        key = (e.robot, e.recorded, tuple(p.resolve() for p in e.logs))
        if key in seen:
            raise BatchError(
                f"{e.source}: expected each robot, recorded, log once, found a repeat of {seen[key]}; "
                "remove the duplicate row"
            )
        seen[key] = e.source
        stem = e.logs[0].name.split(".")[0] or "log"
        base = f"{e.robot}_{_stamp(e.recorded)}_{stem}"
        name, k = base, 2
        while name in names:
            name, k = f"{base}_{k}", k + 1
        names.add(name)
        jobs.append(Job(name, e.robot, e.recorded, e.logs, e.config, e.group, e.source))
    return jobs


def read_manifest(arg: Path | str) -> list[Job]:
    """The jobs of a manifest (CSV / YAML), a directory of logs or a glob; see the module doc."""
    text = str(arg)
    path = Path(text)
    if _GLOB_CHARS & set(text) and not path.exists():
        return _named(_from_logs([Path(p) for p in sorted(glob.glob(text))], f"glob {text}"))
    if path.is_dir():
        if is_log(path):
            raise BatchError(
                f"{path} is a single rosbag2 log; expected a manifest, a directory of logs or a glob; "
                f"pass its parent directory or a manifest naming it"
            )
        return _named(_from_logs(sorted(path.iterdir()), f"directory {path}"))
    if not path.is_file():
        raise BatchError(
            f"manifest {path} not found; pass a .csv / .yaml manifest, a directory of logs or a glob"
        )
    suffix = path.suffix.lower()
    if suffix == ".csv":
        entries = _read_csv(path)
    elif suffix in (".yaml", ".yml"):
        entries = _read_yaml(path)
    else:
        raise BatchError(
            f"manifest {path}: expected a .csv or .yaml file, a directory of logs or a glob, "
            f"found a {suffix or 'suffix-less'} file; rename it or list it in a manifest"
        )
    if not entries:
        raise BatchError(f"manifest {path} lists no jobs; add rows robot,recorded,log")
    return _named(entries)
