"""Build one rosbags typestore per source, channel by channel, so one bad channel costs only itself.

rosbags' ``AnyReader`` parses every definition of a file at once and refuses the whole file when
one fails (a ROS 2 service-event schema with ``---``, a custom type whose dependencies are not
stored, a conflicting definition). Here each definition is parsed on its own; a channel whose type
cannot be resolved is left out with a warning naming it, and the rest stay readable. Channels
without a stored definition use a default typestore (``Stores.ROS2_HUMBLE`` for ROS 2,
``Stores.ROS1_NOETIC`` for ROS 1).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, TypesysError, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from calibtool.errors import LogError
from calibtool.io.source import CDR, Channel, describe

DEFAULT_STORES: dict[str, Stores] = {CDR: Stores.ROS2_HUMBLE, "ros1": Stores.ROS1_NOETIC}

_CANONICAL = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/(msg|action)/[A-Za-z][A-Za-z0-9_]*$")
_SHORT = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/[A-Za-z][A-Za-z0-9_]*$")
_IDL_SEPARATOR = "=" * 80 + "\n"

SERVICE_REASON = "it is a ROS 2 service (request --- response) channel, not a message topic"

#: rosbags parse trees by type name: (constants, fields) each.
Typesdict = dict[str, Any]


@dataclass(frozen=True)
class TypeSupport:
    """A typestore able to deserialize the channels in ``msgtypes`` (channel key -> type name)."""

    typestore: Typestore
    msgtypes: dict[int, str]
    warnings: tuple[str, ...] = field(default=())


def canonical_msgtype(name: str) -> str | None:
    """``pkg/msg/Name`` for ``pkg/msg/Name`` or ``pkg/Name``; None for names that are neither."""
    if _CANONICAL.match(name):
        return name
    if _SHORT.match(name):
        pkg, typ = name.split("/")
        return f"{pkg}/msg/{typ}"
    return None


def parse_definition(channel: Channel, msgtype: str) -> Typesdict:
    """Parse one channel's stored definition into rosbags' types dictionary (may raise TypesysError)."""
    text = channel.definition
    if channel.definition_format == "idl":
        if text.startswith(f"{_IDL_SEPARATOR}IDL: "):
            typs: Typesdict = {}
            for block in text.split(_IDL_SEPARATOR)[1:]:
                typs.update(get_types_from_idl(block.split("\n", 1)[1]))
            return typs
        return dict(get_types_from_idl(text))
    return dict(get_types_from_msg(text, msgtype))


def build_type_support(channels: Sequence[Channel], source_name: str) -> TypeSupport:
    """A typestore for ``channels`` of one source, leaving out (with a warning) those it cannot read."""
    warnings: list[str] = []
    merged: Typesdict = {}
    parsed: dict[int, str] = {}
    cache: dict[tuple[str, str, str], Typesdict | str] = {}
    for ch in channels:
        msgtype = canonical_msgtype(ch.msgtype)
        if _is_service(ch):
            warnings.append(_skip(ch, source_name, SERVICE_REASON))
            continue
        if not ch.msgtype:
            warnings.append(_skip(ch, source_name, "it has no schema, so its message type is unknown"))
            continue
        if msgtype is None:
            warnings.append(_skip(ch, source_name, f"its type name {ch.msgtype!r} is not pkg/msg/Name"))
            continue
        if not ch.definition_format:
            parsed[ch.key] = msgtype
            continue
        typs = _parse_cached(ch, msgtype, cache)
        if isinstance(typs, str):
            warnings.append(_skip(ch, source_name, typs))
            continue
        conflict = _first_conflict(merged, typs)
        if conflict:
            warnings.append(
                _skip(ch, source_name, f"its definition of {conflict} differs from another channel's")
            )
            continue
        merged.update(typs)
        parsed[ch.key] = msgtype

    base = get_typestore(Stores.EMPTY)
    defaults = _defaults(channels)
    msgtypes: dict[int, str] = {}
    by_key = {ch.key: ch for ch in channels}
    for key, msgtype in parsed.items():
        ch = by_key[key]
        default = defaults[ch.encoding]
        missing = _resolve(msgtype, merged, base.fielddefs, default.fielddefs if default else {})
        if missing:
            where = f"neither {source_name} nor the default typestore {DEFAULT_STORES[ch.encoding].name}"
            what = "has no definition" if missing == [msgtype] else f"needs {', '.join(missing)}"
            warnings.append(_skip(ch, source_name, f"its type {msgtype} {what}, which {where} defines"))
            continue
        msgtypes[key] = msgtype
    typestore = get_typestore(Stores.EMPTY)
    new = {k: v for k, v in merged.items() if k not in base.fielddefs}
    if new:
        try:
            typestore.register(new)
        except (TypesysError, SyntaxError, KeyError, ValueError) as err:
            raise LogError(
                f"{source_name}: expected message definitions rosbags can load, found {describe(err)}; "
                "fix: read the log's topics one by one, or report the definition that fails"
            ) from err
    warnings.extend(_check_digests(channels, msgtypes, typestore, source_name))
    return TypeSupport(typestore, msgtypes, tuple(warnings))


def _is_service(ch: Channel) -> bool:
    """A ROS 2 service channel (``pkg/srv/Name_Event`` with a request ``---`` response schema)."""
    return "/srv/" in ch.msgtype or "\n---\n" in f"\n{ch.definition}\n"


def _skip(ch: Channel, source_name: str, why: str) -> str:
    return f"skipped channel {ch.topic} ({ch.msgtype}) of {source_name}: {why}"


def _parse_cached(
    ch: Channel, msgtype: str, cache: dict[tuple[str, str, str], Typesdict | str]
) -> Typesdict | str:
    """Parsed types of a channel's definition, or the reason it cannot be parsed."""
    key = (msgtype, ch.definition_format, ch.definition)
    if key not in cache:
        try:
            cache[key] = parse_definition(ch, msgtype)
        except (TypesysError, ValueError, KeyError, IndexError, AssertionError) as err:
            cache[key] = f"its message definition cannot be parsed ({describe(err)})"
    return cache[key]


def _fields_signature(entry: Any) -> list[tuple[str, Any]]:
    _, fields = entry
    return [(name.lower(), desc) for name, desc in fields]


def _first_conflict(merged: Typesdict, typs: Typesdict) -> str | None:
    for name, entry in typs.items():
        have = merged.get(name)
        if have is not None and _fields_signature(have) != _fields_signature(entry):
            return name
    return None


def _defaults(channels: Iterable[Channel]) -> dict[str, Typestore | None]:
    """Default typestores per encoding, loaded only for encodings present."""
    encodings = {ch.encoding for ch in channels}
    return {enc: get_typestore(store) if enc in encodings else None for enc, store in DEFAULT_STORES.items()}


def _referenced(entry: Any) -> Iterable[str]:
    """Type names referenced by the fields of one parsed type."""
    for _, (nodetype, spec) in entry[1]:
        if nodetype == Nodetype.NAME:
            yield spec
        elif nodetype in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            (subtype, subspec), _ = spec
            if subtype == Nodetype.NAME:
                yield subspec


def _resolve(root: str, merged: Typesdict, base: Mapping[str, Any], default: Mapping[str, Any]) -> list[str]:
    """Make ``root`` and its dependencies available in ``merged`` (taking missing ones from
    ``default``); returns the type names that cannot be found anywhere (empty when resolved)."""
    missing: list[str] = []
    todo, seen = [root], set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        entry = merged.get(name) or base.get(name)
        if entry is None and name in default:
            entry = default[name]
            merged[name] = entry
        if entry is None:
            missing.append(name)
            continue
        todo.extend(_referenced(entry))
    return missing


def _check_digests(
    channels: Sequence[Channel], msgtypes: dict[int, str], typestore: Typestore, source_name: str
) -> list[str]:
    """Warn when a ROS 1 connection's md5 does not match the definition it stores."""
    warnings: list[str] = []
    checked: set[str] = set()
    for ch in channels:
        msgtype = msgtypes.get(ch.key)
        if msgtype is None or ch.encoding != "ros1" or not ch.digest or msgtype in checked:
            continue
        checked.add(msgtype)
        try:
            have = typestore.generate_msgdef(msgtype)[1]
        except (TypesysError, KeyError, ValueError) as err:
            warnings.append(f"{source_name}: cannot check md5 of {msgtype} ({describe(err)})")
            continue
        if have != ch.digest:
            warnings.append(
                f"{source_name}: {msgtype} md5 {ch.digest} does not match its definition ({have})"
            )
    return warnings
