"""calibtool.pipeline."""
