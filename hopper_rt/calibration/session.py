"""One calibration point's session (backend, controller, loop, log: advanced hop by hop)
and the controller configurations its stages run."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

from drivers import backend_class
from hopper_rt import __version__
from hopper_rt.calibration.errors import CalibrationInterrupted
from hopper_rt.calibration.settings import CalibrationSettings
from hopper_rt.config import dump_config
from hopper_rt.config.schema import Config
from hopper_rt.control.controller import HopperController
from hopper_rt.control.law import HopLaw
from hopper_rt.demand import DemandSchedule
from hopper_rt.derived import replay_records
from hopper_rt.mcaplog.errors import LogError
from hopper_rt.records import HopRecord
from hopper_rt.run import MAX_HOP_S
from hopper_rt.session import BackendPlan, NoLog, Session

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
    law : HopLaw, optional
        The hop law (the transient stage's dithering one); default the config's.
    """

    def __init__(self, cfg: Config, settings: CalibrationSettings, demand_s: float,
                 belt_speed_m_s: float = 0.0, log_name: str = "calibrate.mcap",
                 warn: Callable[[str], None] | None = None, law: HopLaw | None = None) -> None:
        self.cfg, self.settings = cfg, settings
        self.demand_s, self.belt = float(demand_s), float(belt_speed_m_s)
        self.log_name, self.warn, self.law = log_name, warn, law
        self.records: list[HopRecord] = []
        self._session: Session | None = None
        self._calls = 0

    def __enter__(self) -> HopSession:
        s, cfg = self.settings, self.cfg
        seed = cfg.run.seed if s.seed is None else s.seed
        plan = BackendPlan(s.driver, dict(s.driver_options), seed, s.ground, self.belt,
                           lockstep=s.lockstep)
        demand = DemandSchedule((self.demand_s,), 1, 0, f"{self.demand_s}")
        self.controller = HopperController(cfg, demand, belt_speed_m_s=self.belt,
                                           law=self.law)
        writer = NoLog()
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
                run_topics(backend_class(s.driver).topics),
                chunk_size=cfg.log.chunk_size_bytes, flush_interval_s=cfg.log.flush_interval_s)
        session = Session(cfg, plan, self.controller, writer,
                          log_truth=s.log_dir is not None and cfg.log.truth)
        self._session = session.__enter__()  # on failure it has closed what it opened
        self.backend, self.loop = session.backend, session.loop
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._session is None:
            return
        self._session.__exit__(exc_type, exc, tb)
        end = self._session.end
        if exc is None and end.close_error is not None:  # an error of the block wins
            raise end.close_error
        if exc is None and end.log_fault is not None:
            raise LogError(end.log_fault)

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
