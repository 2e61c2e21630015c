# Straight lines only, about 16 s: forward 1.5 m, back, forward, back. Never turns (degenerate on
# its own: the lever arms, yaws and angular scale stay undetermined).
name: chunk_back_and_forth
description: forward and back 1.5 m, twice
limits: {v_max_mps: 0.5, w_max_radps: 0.8, a_max_mps2: 0.5, alpha_max_radps2: 1.0}
primitives:
  - straight: {distance_m: 1.5}
  - straight: {distance_m: -1.5}
  - straight: {distance_m: 1.5}
  - straight: {distance_m: -1.5}
