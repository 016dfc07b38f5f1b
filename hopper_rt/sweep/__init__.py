"""Parameter studies: many lockstep sim runs from one spec file (``hopper-rt sweep``).

:func:`load_spec` reads and validates the spec (:mod:`~hopper_rt.sweep.spec`), each point
becomes a self-contained task (:mod:`~hopper_rt.sweep.task`) that an executor runs
locally or on a Dask cluster (:mod:`hopper_rt.executor`), and :func:`run_sweep` keeps the
rows (:mod:`~hopper_rt.sweep.results`) and draws the plot (:mod:`~hopper_rt.sweep.plot`).
"""

from hopper_rt.sweep.runner import SweepOutcome, run_sweep
from hopper_rt.sweep.spec import SweepPoint, SweepSpec, SweepSpecError, load_spec

__all__ = ["SweepOutcome", "SweepPoint", "SweepSpec", "SweepSpecError", "load_spec",
           "run_sweep"]
