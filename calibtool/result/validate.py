"""Checked reading of plain data (parsed JSON or YAML), with one-line errors naming the file and the key."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, NoReturn

import numpy as np
from numpy.typing import NDArray

from calibtool.errors import CalibtoolError, one_line
from calibtool.geometry import T_from_xyz_quat, T_from_xyz_rpy

FORMATS_DOC = "docs/formats.md"

_MISSING: Any = object()


def _describe(value: Any) -> str:
    if value is _MISSING:
        return "nothing"
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


class Doc:
    """Accessors over plain data read from one file; every failure raises a one-line CalibtoolError."""

    def __init__(self, source: str, layout: str) -> None:
        self.source = source
        self.layout = layout

    def fail(self, where: str, expected: str, found: Any) -> NoReturn:
        raise CalibtoolError(
            one_line(
                f"{self.source}: '{where or '<top level>'}' must be {expected}, found {_describe(found)}; "
                f"write the {self.layout} layout of {FORMATS_DOC}"
            )
        )

    def get(self, d: Mapping[str, Any], key: str, where: str, default: Any = _MISSING) -> Any:
        if key in d:
            return d[key]
        if default is not _MISSING:
            return default
        self.fail(f"{where}.{key}" if where else key, "present", _MISSING)

    def mapping(self, value: Any, where: str) -> dict[str, Any]:
        if not isinstance(value, Mapping):
            self.fail(where, "a mapping", value)
        return dict(value)

    def sequence(self, d: Mapping[str, Any], key: str) -> list[Any]:
        value = d.get(key, [])
        if not isinstance(value, list):
            self.fail(key, "a list", value)
        return value

    def text(self, value: Any, where: str) -> str:
        if not isinstance(value, str) or not value:
            self.fail(where, "a non-empty string", value)
        return value

    def number(self, value: Any, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            self.fail(where, "a finite number", value)
        return float(value)

    def array(self, value: Any, shape: tuple[int, ...], where: str) -> NDArray[np.float64]:
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != shape or not np.all(np.isfinite(arr)):
            self.fail(where, f"{'x'.join(map(str, shape))} finite numbers", value)
        return arr

    def params(self, d: Mapping[str, Any], where: str) -> dict[str, float]:
        params = self.mapping(self.get(d, "params", where), f"{where}.params")
        return {str(k): self.number(v, f"{where}.params.{k}") for k, v in params.items()}

    def pose(self, d: Mapping[str, Any], where: str) -> NDArray[np.float64]:
        """``T_base_sensor`` if given, else translation with quaternion or rpy (both: must agree)."""
        # The 4x4 matrix (result.json) is exact; rpy and quaternion are derived, rounded views of it.
        if "T_base_sensor" in d:
            return self.array(d["T_base_sensor"], (4, 4), f"{where}.T_base_sensor")
        t = self.array(self.get(d, "translation_m", where), (3,), f"{where}.translation_m")
        rpy = d.get("rotation_rpy_rad")
        quat = d.get("quaternion_xyzw")
        if quat is None:
            if rpy is None:
                self.fail(f"{where}.rotation_rpy_rad", "present (or quaternion_xyzw)", _MISSING)
            return T_from_xyz_rpy(t, self.array(rpy, (3,), f"{where}.rotation_rpy_rad"))
        q = self.array(quat, (4,), f"{where}.quaternion_xyzw")
        if not 0.5 < np.linalg.norm(q) < 2.0:
            self.fail(f"{where}.quaternion_xyzw", "a unit quaternion [x, y, z, w]", quat)
        T = T_from_xyz_quat(t, q)
        if rpy is not None:
            R_rpy = T_from_xyz_rpy(t, self.array(rpy, (3,), f"{where}.rotation_rpy_rad"))[:3, :3]
            if not np.allclose(R_rpy, T[:3, :3], atol=1e-6):
                self.fail(f"{where}.rotation_rpy_rad", "the rotation of quaternion_xyzw (or removed)", rpy)
        return T

    def covariance(
        self, d: Mapping[str, Any], names: Sequence[str], where: str
    ) -> NDArray[np.float64] | None:
        """``covariance`` (n, n), else a diagonal one from ``sigma``, else None."""
        n = len(names)
        if d.get("covariance") is not None:
            return self.array(d["covariance"], (n, n), f"{where}.covariance")
        sigma = d.get("sigma")
        if sigma is None:
            return None
        s = self.mapping(sigma, f"{where}.sigma")
        return np.diag(
            [self.number(self.get(s, k, f"{where}.sigma"), f"{where}.sigma.{k}") ** 2 for k in names]
        )

    def build(self, cls: Any, where: str, **kwargs: Any) -> Any:
        try:
            return cls(**kwargs)
        except ValueError as err:
            raise CalibtoolError(one_line(f"{self.source}: '{where}' is invalid: {err}")) from err
