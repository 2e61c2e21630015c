"""Synthetic recordings with ground truth: worlds, robot, motion, sensors, odometry.

Modules: :mod:`~calibtool.sim.specs` (scenario models), :mod:`~calibtool.sim.loading` (YAML files),
:mod:`~calibtool.sim.world` (ray casting), :mod:`~calibtool.sim.motion` (trajectories),
:mod:`~calibtool.sim.odometry` (encoders, biased odometry), :mod:`~calibtool.sim.sensors` (LiDAR,
depth cameras, 2D laser scanners), :mod:`~calibtool.sim.extrinsics` (true and nominal mounts),
:mod:`~calibtool.sim.engine` (one run), :mod:`~calibtool.sim.truth` (``LOG.truth.yaml``).
The use case is :func:`calibtool.pipeline.simulate.simulate`.
"""
