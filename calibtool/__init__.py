"""calibtool: extrinsic and odometry calibration of 3D sensors on wheeled robots, from recorded logs."""

__version__ = "0.1.0"
