# A short first drive: 1 m straight ahead. Leaves the lever arms, the yaws and the angular scale
# undetermined (bench/bench_planning.py starts every closed loop with it).
name: straight_1m
description: wait 0.5 s, straight 1 m
limits: {v_max_mps: 0.5, w_max_radps: 0.8, a_max_mps2: 0.5, alpha_max_radps2: 1.0}
primitives:
  - wait: {duration_s: 0.5}
  - straight: {distance_m: 1.0}
