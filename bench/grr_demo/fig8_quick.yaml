# Short figure-eight for the quick Gauge R&R demo (the test): a quarter spin, then a figure-eight of
# radius 0.5 m. About 15 s.
name: grr_fig8_quick
description: spin 90 deg, figure-eight of radius 0.5 m
limits: {v_max_mps: 0.5, w_max_radps: 1.0, a_max_mps2: 0.5, alpha_max_radps2: 1.5}
primitives:
  - wait: {duration_s: 0.5}
  - spin: {angle_rad: 1.5707963267948966}
  - figure_eight: {radius_m: 0.5, loops: 1}
