"""Front end: clouds and wheel odometry in, measurements for the factor graph out.

Modules (import them directly; this package imports nothing heavy so that ``calibtool.config`` can
import :mod:`calibtool.frontend.settings` cheaply):

- ``settings``: pydantic settings of every front-end step.
- ``motion``: pose interpolation, relative motions, motion pairs and their gating.
- ``kiss``: the KISS-ICP adapter (the only module importing ``kiss_icp``).
- ``keyframes``: keyframe selection by base motion.
- ``planes``: plane extraction with coefficient covariances, LiDAR sweep deskewing.
- ``floor``: finding the floor among plane observations.
- ``association``: clustering plane observations into world-frame landmarks.
- ``handeye``: planar-aware extrinsic initialization, and an OpenCV baseline.
"""
