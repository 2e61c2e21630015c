# A figure-eight of radius 0.6 m, then 0.5 m back, about 19 s: what plan-next asked for in the
# sparse hall. A 4 Hz LiDAR turns about 11 degrees over each of its sweeps on the lobes.
name: tight_figure_eight
description: figure-eight of radius 0.6 m, then 0.5 m straight back
limits: {v_max_mps: 0.5, w_max_radps: 0.8, a_max_mps2: 0.5, alpha_max_radps2: 1.0}
primitives:
  - figure_eight: {radius_m: 0.6, loops: 1}
  - straight: {distance_m: -0.5}
