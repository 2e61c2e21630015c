"""Batch SCLAM back end in GTSAM (the only package importing gtsam); see solver/solve.py."""
