"""Belief-space planning of the next calibration drive (``calibtool plan-next``)."""
