"""``python -m calibtool``: the same command line as the ``calibtool`` script."""

from calibtool.cli import main

main()
