# Figure-eight calibration drive for the Gauge R&R demo (bench/grr_demo.py): a half spin, then a
# figure-eight of radius 0.75 m (both turn directions, two curvatures). About 24 s.
name: grr_fig8
description: spin 180 deg, figure-eight of radius 0.75 m
limits: {v_max_mps: 0.5, w_max_radps: 1.0, a_max_mps2: 0.5, alpha_max_radps2: 1.5}
primitives:
  - wait: {duration_s: 0.5}
  - spin: {angle_rad: 3.141592653589793}
  - figure_eight: {radius_m: 0.75, loops: 1}
