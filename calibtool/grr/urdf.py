"""Sensor poses from a URDF: fixed joints composed from the base frame (xml.etree, no ROS needed).

Every ``<joint type="fixed">`` gives ``T_parent_child`` from its ``<origin xyz rpy>`` (zeros when
absent; ``R = Rz(yaw) Ry(pitch) Rx(roll)``). Chains of fixed joints are composed, in either
direction, so a frame is found whether it hangs below the base frame or the base frame hangs below
a common parent. Frames behind a moving joint are unreachable on purpose.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections import deque
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calibtool.errors import GrrError, one_line
from calibtool.geometry import T_from_xyz_rpy, inv_T


def _floats(text: str | None, what: str, path: Path) -> NDArray[np.float64]:
    if text is None:
        return np.zeros(3)
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError as err:
        raise GrrError(f"URDF {path}: {what} '{text}' must be 3 numbers separated by spaces") from err
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise GrrError(f"URDF {path}: {what} '{text}' must be 3 finite numbers separated by spaces")
    return values


def _parse(path: Path) -> ET.Element:
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as err:
        raise GrrError(
            one_line(f"URDF {path} is not well-formed XML: {err}; fix the file or run xacro")
        ) from err
    except OSError as err:
        raise GrrError(f"cannot read URDF {path}: {err.strerror}") from err
    if root.tag != "robot":
        raise GrrError(f"URDF {path}: root element is <{root.tag}>, expected <robot>")
    return root


def _fixed_edges(root: ET.Element, path: Path) -> dict[str, list[tuple[str, NDArray[np.float64]]]]:
    edges: dict[str, list[tuple[str, NDArray[np.float64]]]] = {}
    for joint in root.iter("joint"):
        if joint.get("type") != "fixed":
            continue
        name = joint.get("name", "?")
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None or not parent.get("link") or not child.get("link"):
            raise GrrError(f"URDF {path}: fixed joint '{name}' needs <parent link=...> and <child link=...>")
        origin = joint.find("origin")
        xyz = _floats(None if origin is None else origin.get("xyz"), f"joint '{name}' origin xyz", path)
        rpy = _floats(None if origin is None else origin.get("rpy"), f"joint '{name}' origin rpy", path)
        T = T_from_xyz_rpy(xyz, rpy)
        p_link, c_link = str(parent.get("link")), str(child.get("link"))
        edges.setdefault(p_link, []).append((c_link, T))
        edges.setdefault(c_link, []).append((p_link, inv_T(T)))
    return edges


def fixed_frames(path: Path, base_frame: str = "base_link") -> dict[str, NDArray[np.float64]]:
    """``T_base_frame`` (4, 4) for every link joined to ``base_frame`` by fixed joints (base excluded)."""
    root = _parse(path)
    edges = _fixed_edges(root, path)
    links = {link.get("name") for link in root.iter("link")}
    if base_frame not in links and base_frame not in edges:
        raise GrrError(
            f"URDF {path} has no link '{base_frame}'; set base_frame in the study file "
            f"(links: {', '.join(sorted(str(v) for v in links)[:10])})"
        )
    found: dict[str, NDArray[np.float64]] = {base_frame: np.eye(4)}
    queue = deque([base_frame])
    while queue:
        frame = queue.popleft()
        for other, T in edges.get(frame, []):
            if other not in found:
                found[other] = found[frame] @ T
                queue.append(other)
    del found[base_frame]
    return found
