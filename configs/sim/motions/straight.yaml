# Straight lines only (forward 4 m, back 4 m): degenerate on purpose. Rotation offsets and lever arms
# of the sensors are unobservable from this motion; only the wheel scale and, from the floor, z, roll
# and pitch can be estimated.
name: straight
description: forward 4 m and back, nothing else
limits: {v_max_mps: 0.5, w_max_radps: 1.0, a_max_mps2: 0.5, alpha_max_radps2: 1.5}
primitives:
  - wait: {duration_s: 1.0}
  - back_and_forth: {distance_m: 4.0, repeats: 1}
