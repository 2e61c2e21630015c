# Straight 1.5 m, then turn around in place, about 9 s: two such chunks drive there and back.
name: chunk_straight_spin
description: straight 1.5 m, spin 180 deg
limits: {v_max_mps: 0.5, w_max_radps: 0.8, a_max_mps2: 0.5, alpha_max_radps2: 1.0}
primitives:
  - straight: {distance_m: 1.5}
  - spin: {angle_rad: 3.141592653589793}
