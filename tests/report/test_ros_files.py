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


def _chained_and_base_stamped(result: CalibrationResult) -> CalibrationResult:
    """The result's lidar hung two links below the base, and a camera stamped in base_link itself."""
    from dataclasses import replace

    lidar, camera = result.sensors["lidar"], next(s for n, s in result.sensors.items() if n != "lidar")
    T_mast_lidar = T_from_xyz_rpy([0.05, 0.0, 0.3], [0.0, 0.1, 0.0])
    chained = replace(
        lidar,
        frame_id="velodyne",
        mount_joint=("base_link", "mast"),
        T_mountchild_sensor=T_mast_lidar,
    )
    in_base = replace(camera, frame_id="base_link", mount_joint=("base_link", f"{camera.name}_link"))
    return replace(result, sensors={**result.sensors, "lidar": chained, camera.name: in_base})


def test_a_chain_writes_its_editable_joint_and_a_base_stamped_sensor_a_frame_of_its_own(
    result: CalibrationResult,
) -> None:
    from calibtool.report.ros_files import launch_py_text, urdf_xacro_text

    shown = _chained_and_base_stamped(result)
    lidar = shown.sensors["lidar"]
    camera = next(s for n, s in shown.sensors.items() if n != "lidar")
    text = urdf_xacro_text(shown)
    root = ET.fromstring(text)
    joints = {(j.find("parent").get("link"), j.find("child").get("link")): j for j in root.findall("joint")}
    assert ("base_link", "mast") in joints and ("base_link", f"{camera.name}_link") in joints
    assert all(parent != child for parent, child in joints)  # never base_link -> base_link
    assert not any(child == "velodyne" for _, child in joints)  # the rest of the chain stays as recorded
    origin = joints[("base_link", "mast")].find("origin")
    xyz = [float(v) for v in origin.get("xyz").split()]
    rpy = [float(v) for v in origin.get("rpy").split()]
    # the joint moves the chain so that base -> velodyne is the calibrated extrinsic
    T_mast_lidar = lidar.T_mountchild_sensor
    np.testing.assert_allclose(T_from_xyz_rpy(xyz, rpy) @ T_mast_lidar, lidar.T_base_sensor, atol=1e-9)
    assert (
        "through base_link -> mast, the joint to edit" in text
        and "mast -> velodyne stays as recorded" in text
    )
    assert f"the outputs name the sensor's frame {camera.name}_link" in text
    calls = [dict(zip(a[::2], a[1::2], strict=True)) for a in _launch_arguments_text(launch_py_text(shown))]
    pairs = {(c["--frame-id"], c["--child-frame-id"]) for c in calls}
    assert ("base_link", "mast") in pairs and ("base_link", f"{camera.name}_link") in pairs


def _launch_arguments_text(text: str) -> list[list[str]]:
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "Node":
            out.append(ast.literal_eval(next(k.value for k in node.keywords if k.arg == "arguments")))
    return out


def test_the_written_joint_survives_result_json(result: CalibrationResult) -> None:
    from calibtool.result import result_from_json_dict, result_to_json_dict

    shown = _chained_and_base_stamped(result)
    back = result_from_json_dict(result_to_json_dict(shown))
    for name, s in shown.sensors.items():
        b = back.sensors[name]
        assert b.joint == s.joint and b.joint_note == s.joint_note
        np.testing.assert_allclose(b.T_joint, s.T_joint, atol=1e-12)
    assert "mount_joint" not in result_to_json_dict(result)["sensors"]["lidar"]  # the common case: unchanged
