"""Reading hopper-rt logs back and re-running the controller on them (``hopper-rt replay``).

:func:`replay` feeds a fresh controller, rebuilt from a log's metadata (optionally with a
config override or a calibration), the recorded sensor samples and compares its commands
with the recorded ones bit for bit; :func:`open_run_log` opens and checks a log.
"""

from replay.engine import CAVEAT, ReplayReport, replay
from replay.log import RunLog, open_run_log

__all__ = ["CAVEAT", "ReplayReport", "RunLog", "open_run_log", "replay"]
