"""ROS artefacts of a calibration: a URDF/xacro joint snippet and a ROS 2 static-transform launch file.

Both give ``T_parent_sensor`` (REP-103) of every sensor: the URDF with ``origin xyz rpy`` (URDF
fixed-axis roll, pitch, yaw, radians), the launch file with ``tf2_ros static_transform_publisher``
new-style arguments and a quaternion. Numbers are written with ``repr`` so they read back exactly.
A sensor parameter held at its initial guess or judged weak (:mod:`calibtool.report.deploy`) is
named in a comment beside that sensor's joint or node.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from xml.sax.saxutils import quoteattr

from calibtool import __version__
from calibtool.geometry import xyz_quat_from_T, xyz_rpy_from_T
from calibtool.result import CalibrationResult, SensorEstimate, format_quantity, param_unit


def number_text(value: float) -> str:
    """Shortest text that reads back as exactly ``value`` (``repr`` of a Python float)."""
    return repr(float(value))


def _xml_comment(text: str) -> str:
    return "<!-- " + text.replace("--", "- -") + " -->"


def _sigma_note(s: SensorEstimate) -> str:
    if s.sigma is None:
        return "no covariance"
    return "sigma " + ", ".join(f"{k} {format_quantity(v, param_unit(k))}" for k, v in s.sigma.items())


def _clock_note(s: SensorEstimate) -> list[str]:
    """The sensor's clock offset, which no transform carries (empty when it was not estimated)."""
    if "time_offset_s" not in s.param_names:
        return []
    by = format_quantity(abs(s.time_offset_s), "s", 1)
    way = "late" if s.time_offset_s < 0 else "early"
    return [
        f"clock offset {format_quantity(s.time_offset_s, 's', 1)}: its stamps run {by} {way} against the "
        "odometry; a transform cannot carry that: correct the driver's stamps (a time offset parameter)"
    ]


Marks = Mapping[str, Sequence[str]]


def _joint_note(s: SensorEstimate) -> list[str]:
    """Why the written joint is not ``parent_frame -> frame_id`` (empty when it is)."""
    note = s.joint_note
    return [] if note is None else [note]


def _marks(name: str, held: Marks, weak: Marks) -> list[str]:
    """Comment texts for the held and weak parameters of sensor ``name`` (none when it has neither)."""
    out = []
    if held.get(name):
        out.append(
            f"{', '.join(held[name])} held at the initial guess: not determined by the data of this run"
        )
    if weak.get(name):
        out.append(f"{', '.join(weak[name])} weak: the estimate, determined to more than one tolerance")
    return out


def urdf_xacro_text(result: CalibrationResult, held: Marks | None = None, weak: Marks | None = None) -> str:
    """A ``sensors.urdf.xacro`` snippet: one fixed joint per sensor, ``parent_frame`` to ``frame_id``.

    Include it in a robot description whose links already exist (``<xacro:include>``), or copy each
    joint's ``<origin>`` over the existing joint to that sensor frame. held / weak: parameter names
    per sensor, written as XML comments before the joint.
    """
    lines = [
        '<?xml version="1.0"?>',
        _xml_comment(
            f"Sensor extrinsics estimated by calibtool {__version__} (status: {result.status.value}). "
            "origin = T_parent_sensor, REP-103; rpy are URDF fixed-axis angles in radians."
        ),
        '<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="calibtool_sensors">',
    ]
    for s in result.sensors.values():
        t, rpy_rad = xyz_rpy_from_T(s.T_joint)
        xyz = " ".join(number_text(v) for v in t)
        rpy = " ".join(number_text(v) for v in rpy_rad)
        parent, child = s.joint
        lines += [
            "  " + _xml_comment(f"sensor {s.name} ({s.type.value}, {s.topic}): {_sigma_note(s)}"),
            *("  " + _xml_comment(f"sensor {s.name}: {m}") for m in _joint_note(s)),
            *("  " + _xml_comment(f"sensor {s.name}: {m}") for m in _marks(s.name, held or {}, weak or {})),
            *("  " + _xml_comment(f"sensor {s.name}: {m}") for m in _clock_note(s)),
            f'  <joint name={quoteattr(child + "_joint")} type="fixed">',
            f"    <parent link={quoteattr(parent)}/>",
            f"    <child link={quoteattr(child)}/>",
            f'    <origin xyz="{xyz}" rpy="{rpy}"/>',
            "  </joint>",
        ]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def _node_name(sensor: str) -> str:
    return "calibtool_tf_" + re.sub(r"[^A-Za-z0-9_]", "_", sensor)


def _node_lines(s: SensorEstimate, marks: Sequence[str]) -> list[str]:
    t, q = xyz_quat_from_T(s.T_joint)
    values = [*t, *q]
    keys = ("--x", "--y", "--z", "--qx", "--qy", "--qz", "--qw")
    args = [f"{k!r}, {number_text(v)!r}," for k, v in zip(keys, values, strict=True)]
    parent, child = s.joint
    args += [f"'--frame-id', {parent!r},", f"'--child-frame-id', {child!r},"]
    return [
        f"            # {s.name} ({s.type.value}, {s.topic!r})",
        f"            # {_sigma_note(s)}",
        *(f"            # {m}" for m in marks),
        "            Node(",
        "                package='tf2_ros',",
        "                executable='static_transform_publisher',",
        f"                name={_node_name(s.name)!r},",
        "                arguments=[",
        *(f"                    {a}" for a in args),
        "                ],",
        "            ),",
    ]


def launch_py_text(result: CalibrationResult, held: Marks | None = None, weak: Marks | None = None) -> str:
    """A ROS 2 Python launch file with one ``static_transform_publisher`` Node per sensor.

    held / weak: parameter names per sensor, written as comments above its Node.
    """
    lines = [
        f'"""Static transforms of the sensors calibrated by calibtool {__version__} '
        f"(status: {result.status.value}).",
        "",
        "Each publishes T_parent_sensor (REP-103); quaternions are x, y, z, w.",
        "Run: ros2 launch static_transforms.launch.py",
        '"""',
        "",
        "from launch import LaunchDescription",
        "from launch_ros.actions import Node",
        "",
        "",
        "def generate_launch_description() -> LaunchDescription:",
        "    return LaunchDescription(",
        "        [",
    ]
    for s in result.sensors.values():
        lines += _node_lines(s, [*_joint_note(s), *_marks(s.name, held or {}, weak or {}), *_clock_note(s)])
    lines += ["        ]", "    )"]
    return "\n".join(lines) + "\n"
