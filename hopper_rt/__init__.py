"""hopper-rt: adaptive height control of a hydraulic hopping leg.

Implements "Adaptive height controller for an agile hopping robot": the Section 3 analytic
controller and 1-D models (:mod:`hopper_rt.section3`), configuration
(:mod:`hopper_rt.config`) and the ``hopper-rt`` command line (:mod:`hopper_rt.cli`).
"""

# The one place the version is written: pyproject.toml reads it from here (setuptools'
# dynamic attr), so an import needs no importlib.metadata (tens of ms a command).
__version__ = "0.1.0"
