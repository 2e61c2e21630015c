"""build_provenance: streaming hashes and sizes, directories listed file by file, versions."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from calibtool.errors import LogError
from calibtool.result import build_provenance


def test_hashes_sizes_and_versions(tmp_path: Path) -> None:
    big = tmp_path / "big.mcap"
    content = np.random.default_rng(0).bytes(2_500_000)  # spans three 1 MiB chunks
    big.write_bytes(content)
    bag_dir = tmp_path / "bag2"
    bag_dir.mkdir()
    (bag_dir / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    (bag_dir / "bag2_0.db3").write_bytes(b"\x00" * 10)

    prov = build_provenance(
        [big, bag_dir],
        seed=42,
        command=["calibtool", "solve", "my log.mcap"],
        extra_versions={"kiss-icp": "9.9"},
    )

    first = prov["inputs"][0]
    assert first == {
        "path": str(big.resolve()),
        "size_bytes": 2_500_000,
        "sha256": hashlib.sha256(content).hexdigest(),
    }
    assert [Path(i["path"]).name for i in prov["inputs"][1:]] == ["bag2_0.db3", "metadata.yaml"]
    assert prov["inputs"][1]["sha256"] == hashlib.sha256(b"\x00" * 10).hexdigest()
    assert prov["seed"] == 42 and prov["command"] == "calibtool solve 'my log.mcap'"
    assert prov["dependencies"]["numpy"] == np.__version__
    assert prov["dependencies"]["kiss-icp"] == "9.9"
    assert {"rosbags", "mcap", "gtsam", "scipy", "pydantic"} <= set(prov["dependencies"])
    assert {"open3d", "open3d-cpu"} & set(prov["dependencies"])
    assert prov["calibtool"] == "0.1.0"


def test_missing_input_is_a_log_error(tmp_path: Path) -> None:
    with pytest.raises(LogError, match=r"missing\.bag not found"):
        build_provenance([tmp_path / "missing.bag"], seed=None, command="x")
