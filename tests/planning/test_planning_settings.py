"""The planning section of the config: defaults, a file with only `planning:`, strict keys."""

from __future__ import annotations

import pytest

from calibtool.config import config_from_dict, describe_config
from calibtool.errors import ConfigError


def test_a_file_with_only_planning_is_valid() -> None:
    cfg = config_from_dict({"planning": {"footprint_radius_m": 0.4, "limits": {"v_max_mps": 0.3}}})
    assert cfg.planning.footprint_radius_m == 0.4
    assert cfg.planning.limits.v_max_mps == 0.3 and cfg.planning.limits.w_max_radps > 0
    assert cfg.solver == config_from_dict({}).solver


def test_config_dump_shows_planning() -> None:
    text = describe_config()
    for key in ("planning:", "footprint_radius_m", "clearance_m", "horizon", "budget_s", "cost", "v_max_mps"):
        assert key in text


@pytest.mark.parametrize(
    ("data", "needle"),
    [
        ({"planning": {"horizn": 2}}, "unknown key 'planning.horizn'"),
        ({"planning": {"cost": "fastest"}}, "planning.cost"),
        ({"planning": {"limits": {"v_max_mps": 0}}}, "planning.limits.v_max_mps"),
        ({"planning": {"grid_resolution_m": 0.5}}, "coarser than footprint_radius_m"),
    ],
)
def test_bad_planning_keys_are_one_line_errors(data: dict, needle: str) -> None:
    with pytest.raises(ConfigError) as err:
        config_from_dict(data)
    assert needle in str(err.value) and "\n" not in str(err.value)
