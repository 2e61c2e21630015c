# A timed velocity schedule: rows [t_s, v_mps, w_radps], piecewise linear between rows.
# Accelerate, weave left and right at constant speed, stop.
name: slalom_schedule
description: schedule example, a gentle slalom
limits: {v_max_mps: 0.5, w_max_radps: 0.8, a_max_mps2: 0.5, alpha_max_radps2: 1.0}
schedule:
  - [0.0, 0.0, 0.0]
  - [1.0, 0.3, 0.0]
  - [1.6, 0.3, 0.5]
  - [3.6, 0.3, 0.5]
  - [4.8, 0.3, -0.5]
  - [6.8, 0.3, -0.5]
  - [7.4, 0.3, 0.0]
  - [8.4, 0.0, 0.0]
