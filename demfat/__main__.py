"""`python -m demfat` runs the command-line interface."""

from demfat.cli import main

main()
