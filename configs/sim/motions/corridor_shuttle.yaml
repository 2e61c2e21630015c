# What fits a 2 m corridor: drive down it, turn around in place, drive back part of the way.
name: corridor_shuttle
description: straight 6 m, spin 180 deg, straight 3 m
limits: {v_max_mps: 0.5, w_max_radps: 1.0, a_max_mps2: 0.5, alpha_max_radps2: 1.5}
primitives:
  - wait: {duration_s: 1.0}
  - straight: {distance_m: 6.0}
  - spin: {angle_rad: 3.141592653589793}
  - straight: {distance_m: 3.0}
