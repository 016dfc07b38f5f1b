"""A backend that plays back a recorded log's sensors: the "rig" of a dry run.

``hopper-rt run --driver replay-rig --driver-option log=RUN.mcap --fast`` runs the whole
session (controller, safety checks, log, summary) on the raw samples a run recorded,
tick by tick, with no hardware and no simulator. The commands go nowhere: the leg hops as
it hopped then, whatever the controller asks now, so the run shows what the controller
would have commanded and that everything around it works, not how it would track.

This is the skeleton of a backend outside hopper-rt (``docs/backends.md``): one module,
one entry point in ``pyproject.toml``, and the contract kit's checks in its tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from drivers.base import Backend, RawSample, ValveCommand
from drivers.errors import DriverError
from hopper_rt.config.fields import flag, text

#: Longest recording this backend holds in memory: one sample is ~120 bytes here.
MAX_SAMPLES = 3_600_000  # an hour at 1 kHz
_SEQ_WRAP = 1 << 32


@dataclass(frozen=True)
class ReplayRigSettings:
    """The ``[backends.replay-rig]`` table; ``--driver-option KEY=VALUE`` sets a key too.
    Validated as every config table is: a wrong type or an unknown key is one line."""

    log: str = text("the recorded MCAP log to play back", default="")
    repeat: bool = flag("start again from the first sample when the log ends (time and "
                        "sequence go on counting); false: the end is a fault",
                        default=False)


class ReplayRig(Backend):
    """Plays the ``/sensors/raw`` samples of a recorded log, one per ``read()``.

    Parameters
    ----------
    config : Config
        The resolved configuration (unused: the log's samples are already raw codes in
        the rig's scaling; a backend that converts units takes ``config.rig.scaling``).
    settings : ReplayRigSettings
        Its own table: the log (``hopper-rt run`` writes one per run), and whether to
        play it again at its end (default: the end of the log is a fault, and the run
        ends in the safe state as on a rig whose board went quiet).
    """

    name = "replay-rig"
    # Played back, not a plant moving on its own: a late tick only pauses it, and a
    # lockstep (--fast) run needs nothing more than its samples.
    plant_on_wall_clock = False
    settings_type = ReplayRigSettings

    @classmethod
    def lockstep_options(cls) -> dict:
        return {}

    def __init__(self, config, *, settings: ReplayRigSettings) -> None:
        super().__init__()
        if not settings.log:
            raise DriverError("replay-rig: name the recorded log: --driver-option log=RUN.mcap "
                              "or log in [backends.replay-rig]")
        self.log_path = Path(settings.log)
        self.repeat = settings.repeat
        self.commands = 0  # commands written, the safe ones at the end included
        self._samples: list[RawSample] = []
        self._next = 0
        self._laps = 0

    # lifecycle hooks -----------------------------------------------------------------
    def _configure(self) -> None:
        from hopper_rt.mcaplog import read_messages  # the reader bounds what it decodes

        samples = []
        for _topic, _t_ns, m in read_messages(self.log_path, topics=("/sensors/raw",)):
            samples.append(RawSample(m["board_time_us"], m["seq"], m["hip_counts"],
                                     m["knee_counts"], m["stringpot_counts"],
                                     m["accel_counts"], m.get("status", 0)))
            if len(samples) > MAX_SAMPLES:
                raise DriverError(f"replay-rig: {self.log_path}: more than {MAX_SAMPLES} "
                                  "samples; cut the log (hopper-rt log recover) or "
                                  "record a shorter one")
        if len(samples) < 2:
            raise DriverError(f"replay-rig: {self.log_path}: {len(samples)} sensor "
                              "sample(s) on /sensors/raw; it needs a recorded run")
        self._samples = samples

    def _activate(self) -> None:
        self._next = 0

    def _read(self) -> RawSample:
        if self._next == len(self._samples):
            if not self.repeat:
                raise DriverError(f"replay-rig: the log's {len(self._samples)} samples "
                                  "ended (--driver-option repeat=true plays it again)")
            self._next, self._laps = 0, self._laps + 1
        s = self._samples[self._next]
        self._next += 1
        if self._laps == 0:
            return s
        # A lap later: time and sequence go on from where the last lap ended.
        first, last = self._samples[0], self._samples[-1]
        period_us = (last.board_time_us - first.board_time_us) / (len(self._samples) - 1)
        lap_us = last.board_time_us - first.board_time_us + max(1, math.floor(period_us))
        return RawSample(s.board_time_us + self._laps * lap_us,
                         (s.seq + self._laps * len(self._samples)) % _SEQ_WRAP,
                         s.hip_counts, s.knee_counts, s.stringpot_counts, s.accel_counts,
                         s.status)

    def _write(self, command: ValveCommand) -> None:
        self.commands += 1  # nowhere to send it: the recording does not listen
