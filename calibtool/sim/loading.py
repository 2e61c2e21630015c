"""Find and read simulation YAML files (worlds, robots, motions, scenarios).

An argument is either a *name*, looked up as ``configs/sim/<kind>s/<name>.yaml`` in the calibtool
source tree, or a *path* to a YAML file (anything containing a path separator or ending in
``.yaml``/``.yml``, or an existing file). A file with ``extends: <name or path>`` is its base file
deep-merged with the rest of it (as overrides are: ``null`` removes a key, e.g. a sensor). Every
problem is a :class:`SimulationError` naming the file, the key and the fix.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ValidationError

from calibtool.errors import SimulationError, one_line
from calibtool.files import load_yaml
from calibtool.sim.specs import MotionSpec, RobotSpec, ScenarioSpec, WorldSpec

Kind = Literal["world", "robot", "motion", "scenario"]
M = TypeVar("M", bound=BaseModel)

#: configs/sim of the source tree (the repository root holds ``configs/`` beside ``calibtool/``).
SIM_CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs" / "sim"
_MODELS: dict[str, type[BaseModel]] = {
    "world": WorldSpec,
    "robot": RobotSpec,
    "motion": MotionSpec,
    "scenario": ScenarioSpec,
}


def config_dir(kind: Kind) -> Path:
    """Directory of the built-in files of one kind (``configs/sim/worlds`` etc.)."""
    return SIM_CONFIG_DIR / f"{kind}s"


def known_names(kind: Kind) -> list[str]:
    """Names of the built-in files of one kind, sorted."""
    d = config_dir(kind)
    return sorted(p.stem for p in d.glob("*.yaml")) if d.is_dir() else []


def _looks_like_path(ref: str) -> bool:
    return "/" in ref or "\\" in ref or ref.endswith((".yaml", ".yml")) or Path(ref).is_file()


def resolve(kind: Kind, ref: str | Path, base_dir: Path | None = None) -> Path:
    """Path of the YAML file a name or path refers to (relative paths from ``base_dir`` if given)."""
    if isinstance(ref, Path) or _looks_like_path(str(ref)):
        p = Path(ref)
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        if not p.is_file():
            raise SimulationError(
                f"{kind} file {p} not found; pass an existing YAML file or a built-in {kind} name"
            )
        return p
    p = config_dir(kind) / f"{ref}.yaml"
    if not p.is_file():
        names = known_names(kind)
        listed = ", ".join(names) if names else f"none ({config_dir(kind)} is missing)"
        raise SimulationError(
            one_line(f"unknown {kind} {ref!r}; built-in {kind}s: {listed}; or pass a path to a YAML file")
        )
    return p


def read_yaml(path: Path, kind: str) -> dict[str, Any]:
    """Safe-load a YAML mapping."""
    data = load_yaml(path, f"{kind} file", SimulationError)
    if not isinstance(data, dict):
        raise SimulationError(
            f"{kind} file {path} must hold a YAML mapping at top level, found {type(data).__name__}"
        )
    return data


_UNION_TAGS = frozenset({"lidar", "rgbd", "laser2d", "box", "cylinder", "plane"})


def _clean_loc(loc: tuple[Any, ...]) -> list[str]:
    """Error location without pydantic's union tags (``sensors.re05.lidar.x`` -> ``sensors.re05.x``)."""
    parts: list[str] = []
    for p in (str(x) for x in loc):
        if p.startswith("function-") or (parts and parts[-1] == p):
            continue  # callable-discriminator marker, or primitive tag repeated as its field
        parts.append(p)
    return [
        p
        for i, p in enumerate(parts)
        if not (i >= 2 and parts[i - 2] in ("sensors", "objects") and p in _UNION_TAGS)
    ]


def format_validation_error(err: ValidationError, kind: str, source: str) -> str:
    """One line naming every offending key of a scenario file."""
    parts = []
    for e in err.errors():
        loc_parts = _clean_loc(e["loc"])
        loc = ".".join(loc_parts)
        msg = str(e["msg"]).removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            parts.append(f"unknown key '{loc}'")
        elif not loc or msg.startswith(loc + "["):
            parts.append(msg)
        else:
            parts.append(f"'{loc}': {msg}")
    doc = "configs/sim/motions/README.md" if kind == "motion" else "configs/sim/README.md"
    return one_line(f"invalid {kind} {source}: " + "; ".join(parts) + f" (see {doc})")


def validate(kind: Kind, data: dict[str, Any], source: str) -> Any:
    """Validate plain data as a model of ``kind``, raising :class:`SimulationError`."""
    model = _MODELS[kind]
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise SimulationError(format_validation_error(err, kind, source)) from err


def deep_merge(base: dict[str, Any], override: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``override`` merged in, recursively for mappings (neither is modified).

    A ``None`` (YAML ``null``) value removes the key: a sensor is dropped, a field returns to its default.
    """
    out = copy.deepcopy(base)
    for key, value in override.items():
        if value is None:
            out.pop(key, None)
        elif isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _read_extended(kind: Kind, path: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    """A file's mapping with its ``extends:`` base (a name or a path relative to the file) merged under it.

    The base's ``name`` and ``description`` are not inherited; bases may extend bases, not in a cycle.
    """
    data = read_yaml(path, kind)
    if "extends" not in data:
        return data
    ref = data.pop("extends")
    if not isinstance(ref, str) or not ref:
        raise SimulationError(
            f"'extends' in {kind} file {path} must be a {kind} name or a YAML path, got {ref!r}"
        )
    here = path.resolve()
    base_path = resolve(kind, ref, path.parent)
    if base_path.resolve() in (*chain, here):
        raise SimulationError(
            one_line(
                f"{kind} file {path} extends {ref!r}, which extends it back (a cycle); remove one 'extends'"
            )
        )
    base = _read_extended(kind, base_path, (*chain, here))
    base.pop("name", None)
    base.pop("description", None)
    return deep_merge(base, data)


def _load(kind: Kind, ref: Any, base_dir: Path | None, overrides: dict[str, Any] | None) -> tuple[Any, str]:
    model = _MODELS[kind]
    if isinstance(ref, model):
        if overrides:
            data = deep_merge(ref.model_dump(mode="json"), overrides)
            return validate(kind, data, f"{getattr(ref, 'name', '') or kind} (with overrides)"), str(
                getattr(ref, "name", kind)
            )
        return ref, str(getattr(ref, "name", kind))
    if isinstance(ref, dict):
        data = deep_merge(ref, overrides or {})
        return validate(kind, data, f"<{kind} mapping>"), str(data.get("name", kind))
    if not isinstance(ref, (str, Path)):
        raise SimulationError(
            f"{kind} must be a name, a path or a {model.__name__}, got {type(ref).__name__}"
        )
    path = resolve(kind, ref, base_dir)
    data = _read_extended(kind, path, ())
    data.setdefault("name", path.stem)
    if overrides:
        data = deep_merge(data, overrides)
    return validate(kind, data, str(path)), str(ref)


def load_world(
    ref: str | Path | WorldSpec | dict[str, Any],
    base_dir: Path | None = None,
    overrides: dict[str, Any] | None = None,
) -> WorldSpec:
    """A world by name, path, mapping or model, with ``overrides`` deep-merged before validation."""
    return _load("world", ref, base_dir, overrides)[0]  # type: ignore[no-any-return]


def load_robot(
    ref: str | Path | RobotSpec | dict[str, Any],
    overrides: dict[str, Any] | None = None,
    base_dir: Path | None = None,
) -> RobotSpec:
    """A robot by name, path, mapping or model, with ``overrides`` deep-merged before validation."""
    return _load("robot", ref, base_dir, overrides)[0]  # type: ignore[no-any-return]


def load_motion(ref: str | Path | MotionSpec | dict[str, Any], base_dir: Path | None = None) -> MotionSpec:
    """A motion program by name, path, mapping or model."""
    return _load("motion", ref, base_dir, None)[0]  # type: ignore[no-any-return]


def load_scenario(ref: str | Path | ScenarioSpec | dict[str, Any]) -> tuple[ScenarioSpec, Path | None]:
    """A scenario and the directory its relative references resolve from (None for models and mappings)."""
    if isinstance(ref, ScenarioSpec | dict):
        return _load("scenario", ref, None, None)[0], None
    path = resolve("scenario", ref)
    return _load("scenario", path, None, None)[0], path.parent
