"""The ``planning`` section of the configuration (``calibtool plan-next``); pydantic only."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from calibtool.strict import Strict

PositiveFloat = Annotated[float, Field(gt=0)]
CostName = Literal["worst", "det", "trace"]
COST_NAMES: tuple[str, ...] = ("worst", "det", "trace")


class PlanningLimits(Strict):
    """Velocity and acceleration limits of base_link (absolute values), the motion file's keys."""

    v_max_mps: PositiveFloat = Field(default=0.5, description="largest forward / backward speed, m/s")
    w_max_radps: PositiveFloat = Field(default=0.8, description="largest turn rate, rad/s")
    a_max_mps2: PositiveFloat = Field(default=0.5, description="largest linear acceleration, m/s^2")
    alpha_max_radps2: PositiveFloat = Field(default=1.0, description="largest angular acceleration, rad/s^2")


class PlanningConfig(Strict):
    """How ``plan-next`` searches for the next drive."""

    footprint_radius_m: PositiveFloat = Field(default=0.35, description="radius of a circle around the robot")
    clearance_m: Annotated[float, Field(ge=0)] = Field(
        default=0.15,
        description="free space kept between the footprint and any obstacle or unknown cell (covers the "
        "grid's 5 cm cells, surfaces seen at grazing angles and the odometry's drift)",
    )
    limits: PlanningLimits = PlanningLimits()
    horizon: Annotated[int, Field(ge=1, le=6)] = Field(
        default=2, description="primitives per plan (look-ahead L)"
    )
    budget_s: PositiveFloat = Field(default=120.0, description="longest plan to drive, seconds")
    cost: CostName = Field(
        default="worst",
        description="worst: largest tolerance-normalized sigma; det: log-determinant of the "
        "tolerance-normalized covariance (the original proposal); trace: its mean variance",
    )
    time_weight_per_s: Annotated[float, Field(ge=0)] = Field(
        default=0.002, description="cost added per second of driving (in units of the cost)"
    )
    overhead_s: Annotated[float, Field(ge=0)] = Field(
        default=5.0,
        description="seconds each new recording costs besides driving (start, save, solve), added to "
        "a drive's duration when scoring information per second",
    )
    beam_width: Annotated[int, Field(ge=1, le=64)] = Field(default=4, description="prefixes kept per step")
    stop_sigma_ratio: Annotated[float, Field(gt=0, le=1)] = Field(
        default=1.0,
        description="converged when every sigma is within this fraction of its tolerance (the search "
        "aims there too); below 1 leaves a margin for the true error, which a sigma at its tolerance "
        "exceeds about one time in three per parameter",
    )
    grid_resolution_m: PositiveFloat = Field(default=0.05, description="cell size of the occupancy grid")
    transits: Annotated[int, Field(ge=0, le=16)] = Field(
        default=6,
        description="drives from the start to a goal in front of a mapped wall (half a depth camera's "
        "range off it), searched beside the primitives, for a camera that sees only the floor where "
        "it stands; 0: none",
    )

    @model_validator(mode="after")
    def _clearance(self) -> PlanningConfig:
        if self.grid_resolution_m > self.footprint_radius_m:
            raise ValueError(
                f"grid_resolution_m {self.grid_resolution_m} is coarser than footprint_radius_m "
                f"{self.footprint_radius_m}; use cells smaller than the robot"
            )
        return self
