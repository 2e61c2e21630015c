# Rich excitation for a room: a full spin, a figure-eight (two curvatures, both turn directions) and a
# half spin back. About 35 s.
name: room_fig8
description: spin 360 deg, figure-eight of radius 0.9 m, spin -180 deg
limits: {v_max_mps: 0.5, w_max_radps: 1.0, a_max_mps2: 0.5, alpha_max_radps2: 1.5}
primitives:
  - wait: {duration_s: 0.5}
  - spin: {angle_rad: 6.283185307179586}
  - figure_eight: {radius_m: 0.9, loops: 1}
  - spin: {angle_rad: -3.141592653589793}
