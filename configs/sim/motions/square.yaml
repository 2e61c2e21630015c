# A 1.2 m square, turning in place at the corners (straight + spin: two curvatures).
name: square
description: 1.2 m square with spins at the corners
limits: {v_max_mps: 0.5, w_max_radps: 0.8, a_max_mps2: 0.5, alpha_max_radps2: 1.0}
primitives:
  - straight: {distance_m: 1.2}
  - spin: {angle_rad: 1.5707963267948966}
  - straight: {distance_m: 1.2}
  - spin: {angle_rad: 1.5707963267948966}
  - straight: {distance_m: 1.2}
  - spin: {angle_rad: 1.5707963267948966}
  - straight: {distance_m: 1.2}
  - spin: {angle_rad: 1.5707963267948966}
