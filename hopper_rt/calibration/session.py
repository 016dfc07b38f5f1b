"""One calibration point's session (backend, controller, loop, log: advanced hop by hop)
and the controller configurations its stages run."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable
from pathlib import Path

from drivers import backend_class, open_backend
from drivers.capabilities import SimulatedPlant, provides
from hopper_rt import __version__
from hopper_rt.calibration.errors import CalibrationInterrupted
from hopper_rt.calibration.settings import CalibrationSettings
from hopper_rt.config import dump_config
from hopper_rt.config.schema import Config
from hopper_rt.controller import HopperController
from hopper_rt.demand import DemandSchedule
from hopper_rt.derived import replay_records
from hopper_rt.loop import ControlLoop, Sink
from hopper_rt.records import HopRecord
from hopper_rt.run import MAX_HOP_S

# --- controller configurations -----------------------------------------------------------


def _with(cfg: Config, *, hop: dict, lookup: dict) -> Config:
    c = cfg.controller
    return dataclasses.replace(cfg, controller=dataclasses.replace(
        c, hop=dataclasses.replace(c.hop, **hop), lookup=dataclasses.replace(c.lookup, **lookup)))


def open_loop_config(cfg: Config, v_c: float) -> Config:
    """``cfg`` with the hop controller made an open-loop source of ``V_c = v_c``.

    The paper law (whatever ``controller.hop.law`` says) with a constant lookup
    ``[0, v_c]``, ``K_P = K_I = 0``, no adaptation, no speed offset,
    ``V_c`` limits at the DAC range, so every hop's command is exactly ``v_c``.
    """
    return _with(cfg, hop={
        "law": "paper", "kp_v_per_s": 0.0, "ki_v_per_s": 0.0, "i_limit_v": 0.0, "adapt_kp": False,
        "kp_min_v_per_s": 0.0, "kp_step": 0.0, "v_c_min_v": -10.0, "v_c_max_v": 10.0,
    }, lookup={"coefficients": (0.0, float(v_c)), "speed_offset_v": 0.0,
               "speed_offset_v_per_m_s": 0.0})


def offset_search_config(cfg: Config, feedforward_v: float, ki_v_per_s: float,
                         kp_v_per_s: float = 0.0, i_limit_v: float = 4.0) -> Config:
    """``cfg`` with the hop controller made the offset search loop.

    The paper law (whatever ``controller.hop.law`` says) with a constant feed-forward
    ``[0, feedforward_v]``, the given ``K_P`` (fixed) and ``K_I``,
    the integral allowed ``±i_limit_v``, no speed offset; the configured ``V_c`` limits
    stay (the loop is closed, the rig's limits apply).
    """
    return _with(cfg, hop={
        "law": "paper", "kp_v_per_s": float(kp_v_per_s), "ki_v_per_s": float(ki_v_per_s),
        "i_limit_v": float(i_limit_v), "adapt_kp": False,
        "kp_min_v_per_s": min(float(kp_v_per_s), cfg.controller.hop.kp_min_v_per_s),
        "kp_max_v_per_s": max(float(kp_v_per_s), cfg.controller.hop.kp_max_v_per_s),
    }, lookup={"coefficients": (0.0, float(feedforward_v)), "speed_offset_v": 0.0,
               "speed_offset_v_per_m_s": 0.0})


# --- one session: backend + controller + loop, advanced hop by hop -----------------------


class PointFault(Exception):
    """A point ended in the safe state before it was done."""


class _Truth:
    """``after_tick``: the sim's ground truth to the log."""

    def __init__(self, backend, writer) -> None:
        self.truth, self.writer = backend.truth, writer

    def __call__(self, out, t_ns: int) -> None:
        self.writer.log("/sim/truth", t_ns, self.truth())


class HopSession:
    """One backend, :class:`HopperController` and :class:`ControlLoop` for one point.

    A context manager: the log writer (if any) starts first, the backend is configured
    and activated, and on exit closed (valves nulled and disarmed), the log last.
    :meth:`hops` advances the same loop by whole hops.

    Parameters
    ----------
    cfg : Config
        The configuration of this point (see :func:`open_loop_config`).
    settings : CalibrationSettings
        Driver, clock, seed, ground, logs.
    demand_s : float
        The constant demanded period.
    belt_speed_m_s : float
        Treadmill speed (set on the sim; the controller is told it on any driver).
    log_name : str
        File name of the point's MCAP log, when ``settings.log_dir`` is set.
    warn : callable, optional
        Told each real-time privilege the loop did not get.
    """

    def __init__(self, cfg: Config, settings: CalibrationSettings, demand_s: float,
                 belt_speed_m_s: float = 0.0, log_name: str = "calibrate.mcap",
                 warn: Callable[[str], None] | None = None) -> None:
        self.cfg, self.settings = cfg, settings
        self.demand_s, self.belt = float(demand_s), float(belt_speed_m_s)
        self.log_name, self.warn = log_name, warn
        self.records: list[HopRecord] = []
        self._stack = contextlib.ExitStack()
        self._calls = 0

    def __enter__(self) -> HopSession:
        s, cfg = self.settings, self.cfg
        seed = cfg.run.seed if s.seed is None else s.seed
        cls = backend_class(s.driver)
        simulated = provides(cls, SimulatedPlant)
        try:
            sink = Sink()
            writer = None
            demand = DemandSchedule((self.demand_s,), 1, 0, f"{self.demand_s}")
            self.controller = HopperController(cfg, demand, belt_speed_m_s=self.belt)
            if s.log_dir is not None:
                from hopper_rt.mcaplog import LogWriter, run_topics

                Path(s.log_dir).mkdir(parents=True, exist_ok=True)
                writer = LogWriter(
                    Path(s.log_dir) / self.log_name,
                    {"hopper-rt": {"version": __version__, "driver": s.driver,
                                   "seed": str(seed), "command": "calibrate",
                                   "clock": "lockstep" if s.lockstep else "realtime",
                                   "demand": f"{self.demand_s}", "events": ""},
                     "config": {"toml": dump_config(cfg)},
                     **replay_records(self.controller)},
                    run_topics(cls.topics), chunk_size=cfg.log.chunk_size_bytes,
                    flush_interval_s=cfg.log.flush_interval_s)
                writer.start()
                self._stack.callback(writer.close)
                sink = writer
            options = dict(s.driver_options)
            if simulated:
                options.update(seed=seed, ground=s.ground, belt_speed_m_s=self.belt)
            backend = self._stack.enter_context(open_backend(s.driver, cfg, **options))
            after = None
            if writer is not None and simulated and cfg.log.truth:
                after = _Truth(backend, writer)
            self.backend = backend
            self.loop = ControlLoop(backend, self.controller, cfg.loop, sink,
                                    realtime=not s.lockstep, after_tick=after)
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self._stack.close()

    def hops(self, n: int = 1) -> list[HopRecord]:
        """Run the loop until ``n`` more touchdowns; their records.

        Raises
        ------
        CalibrationInterrupted
            A stop signal ended the loop.
        PointFault
            The loop faulted, or no touchdown came within ``MAX_HOP_S`` per hop.
        """
        rate = self.cfg.loop.rate_hz
        result = self.loop.run(max_ticks=round(n * MAX_HOP_S * rate) + 1, max_hops=n - 1,
                               warn=self.warn if self._calls == 0 else None,
                               safe_stop=False)  # resumed: the session's close() nulls
        self._calls += 1
        self.records.extend(result.hop_records)
        if result.signal is not None:
            raise CalibrationInterrupted(f"calibration stopped: {result.fault}", result.signal)
        if result.fault is not None:
            raise PointFault(result.fault)
        if len(result.hop_records) < n:
            raise PointFault(f"no touchdown within {MAX_HOP_S:g} s: the leg stopped hopping")
        return result.hop_records
