# One figure-eight of radius 0.9 m (a left circle, then a right one), about 24 s; ends where it
# started. Needs 3.6 m across plus the footprint: in the 2 m corridor only a smaller one fits.
name: chunk_figure_eight
description: figure-eight of radius 0.9 m, once
limits: {v_max_mps: 0.5, w_max_radps: 0.8, a_max_mps2: 0.5, alpha_max_radps2: 1.0}
primitives:
  - figure_eight: {radius_m: 0.9, loops: 1}
