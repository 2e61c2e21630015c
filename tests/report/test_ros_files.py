"""sensors.urdf.xacro and static_transforms.launch.py reproduce every deployable T_base_sensor."""

from __future__ import annotations

import ast
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from calibtool.geometry import T_from_xyz_quat, T_from_xyz_rpy
from calibtool.report.deploy import plan_deployment
from calibtool.result import CalibrationResult


def test_urdf_joints_reproduce_transforms(written: tuple[CalibrationResult, Path]) -> None:
    result, run = written
    deployed = plan_deployment(result).result
    assert deployed is not None
    root = ET.parse(run / "sensors.urdf.xacro").getroot()
    joints = {j.find("child").get("link"): j for j in root.findall("joint")}
    assert len(joints) == len(result.sensors)
    for s in deployed.sensors.values():
        joint = joints[s.frame_id]
        assert joint.get("type") == "fixed"
        assert joint.find("parent").get("link") == "base_link"
        origin = joint.find("origin")
        xyz = [float(v) for v in origin.get("xyz").split()]
        rpy = [float(v) for v in origin.get("rpy").split()]
        assert np.allclose(T_from_xyz_rpy(xyz, rpy), s.T_base_sensor, rtol=0, atol=1e-9)


def _launch_arguments(path: Path) -> list[list[str]]:
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "Node":
            kw = {k.arg: ast.literal_eval(k.value) for k in node.keywords}
            assert (kw["package"], kw["executable"]) == ("tf2_ros", "static_transform_publisher")
            out.append(kw["arguments"])
    return out


def test_launch_file_reproduces_transforms(written: tuple[CalibrationResult, Path]) -> None:
    result, run = written
    calls = _launch_arguments(run / "static_transforms.launch.py")
    assert len(calls) == len(result.sensors)
    by_child = {}
    for args in calls:
        assert all(isinstance(a, str) for a in args)
        pairs = dict(zip(args[::2], args[1::2], strict=True))
        assert set(pairs) == {
            "--x",
            "--y",
            "--z",
            "--qx",
            "--qy",
            "--qz",
            "--qw",
            "--frame-id",
            "--child-frame-id",
        }
        by_child[pairs["--child-frame-id"]] = pairs
    deployed = plan_deployment(result).result
    assert deployed is not None
    for s in deployed.sensors.values():
        p = by_child[s.frame_id]
        assert p["--frame-id"] == "base_link"
        t = [float(p[k]) for k in ("--x", "--y", "--z")]
        q = [float(p[k]) for k in ("--qx", "--qy", "--qz", "--qw")]
        assert np.allclose(T_from_xyz_quat(t, q), s.T_base_sensor, rtol=0, atol=1e-9)


def test_a_clock_offset_is_named_beside_its_joint_and_node(result: CalibrationResult) -> None:
    from dataclasses import replace

    from calibtool.report.ros_files import launch_py_text, urdf_xacro_text

    lidar = result.sensors["lidar"]
    assert lidar.covariance is not None and lidar.covariance.shape == (6, 6)
    assert "clock offset" not in urdf_xacro_text(result)  # an older result: no offset estimated
    cov = np.zeros((7, 7))
    cov[:6, :6], cov[6, 6] = lidar.covariance, 0.0013**2
    late = replace(lidar, covariance=cov, time_offset_s=-0.035)
    shown = replace(result, sensors={**result.sensors, "lidar": late})
    line = "lidar: clock offset -35.0 ms: its stamps run 35.0 ms late against the odometry"
    assert line in urdf_xacro_text(shown)
    assert "clock offset -35.0 ms: its stamps run 35.0 ms late" in launch_py_text(shown)
    ET.fromstring(urdf_xacro_text(shown))  # still well-formed
