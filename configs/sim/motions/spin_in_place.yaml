# Turning in place only: left and right full turns. One curvature: yaw stays tied to the lever arm.
name: spin_in_place
description: one full turn left, one full turn right
limits: {v_max_mps: 0.5, w_max_radps: 0.8, a_max_mps2: 0.5, alpha_max_radps2: 1.0}
primitives:
  - wait: {duration_s: 0.5}
  - spin: {angle_rad: 6.283185307179586}
  - spin: {angle_rad: -6.283185307179586}
