"""python -m hopper_rt: the command line."""

from hopper_rt.cli import main

main()
