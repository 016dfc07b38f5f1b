"""hopper-rt: adaptive height control of a hydraulic hopping leg.

Implements "Adaptive height controller for an agile hopping robot": the Section 3 analytic
controller and 1-D models (:mod:`hopper_rt.section3`), configuration
(:mod:`hopper_rt.config`) and the ``hopper-rt`` command line (:mod:`hopper_rt.cli`).
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("hopper-rt")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"
