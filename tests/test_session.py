"""One session for every command (issue 26, item 3): the log, the backend and the loop
start in the safe order and stop in reverse; the scenario schedule is one rule for run and
replay; the hop law is chosen when the controller is built."""

from __future__ import annotations

from typing import ClassVar

import pytest

from drivers.errors import DriverError
from drivers.mock import MockBackend
from hopper_rt.config import load_config
from hopper_rt.control.controller import HopperController
from hopper_rt.demand import DemandSchedule, ScenarioEvent
from hopper_rt.loop import Sink
from hopper_rt.mcaplog import LogStats
from hopper_rt.records import FLIGHT, STANCE, StateRecord
from hopper_rt.scenario import ScenarioSchedule
from hopper_rt.session import BackendPlan, Session

CONFIG = load_config()
DEMAND = DemandSchedule((0.47,), 1, 0, "0.47")


def _state(phase: int) -> StateRecord:
    from dataclasses import fields

    values = {f.name: 0.0 for f in fields(StateRecord)}
    values.update(phase=phase)
    return StateRecord(**values)


def test_an_event_applies_in_the_flight_before_its_hop_and_in_hop_order():
    schedule = ScenarioSchedule([ScenarioEvent(5, "belt", 0.3), ScenarioEvent(3, "ground",
                                                                              "soft")])
    flight, stance = _state(FLIGHT), _state(STANCE)
    assert schedule.pop_due(2, flight) is None  # hop 3 not reached
    assert schedule.pop_due(3, stance) is None  # reached, but the foot is loaded
    assert schedule.pop_due(3, None) is None  # a tick with no state
    assert schedule.pop_due(3, flight) == ScenarioEvent(3, "ground", "soft")
    assert schedule.pop_due(9, flight) == ScenarioEvent(5, "belt", 0.3)
    assert schedule.pop_due(9, flight) is None and schedule.pending == []


class _Journal(Sink):
    """A log writer that records what the session does with it, in order."""

    path = "journal"
    stats = None

    def __init__(self, said: list) -> None:
        self.said, self.events = said, []

    def start(self):
        self.said.append("log started")
        return self

    def log(self, topic, t_ns, record) -> None:
        if topic == "/events":
            self.events.append(record.text)

    def close(self, timeout_s: float = 0.0) -> LogStats:
        self.said.append("log closed")
        return LogStats("journal", ended="closed")


class _Watched(MockBackend):
    said: ClassVar[list] = []  # the test's own list, set by monkeypatch
    fail_on: ClassVar[str | None] = None

    def _configure(self) -> None:
        self.said.append("backend configured")
        if self.fail_on == "configure":
            raise OSError("no such device")

    def _close(self) -> None:
        self.said.append(f"backend closed, last command {self.last_command}")


def _session(monkeypatch, fail_on=None) -> tuple[Session, list, _Journal]:
    import drivers

    said: list = []
    monkeypatch.setattr(_Watched, "said", said)
    monkeypatch.setattr(_Watched, "fail_on", fail_on)
    monkeypatch.setitem(drivers.BACKENDS, "watched", f"{__name__}:_Watched")
    writer = _Journal(said)
    controller = HopperController(CONFIG, DEMAND)
    return Session(CONFIG, BackendPlan("watched"), controller, writer), said, writer


def test_the_log_starts_first_and_closes_last_after_the_safe_command(monkeypatch):
    session, said, _ = _session(monkeypatch)
    with session:
        said.append("ticking")
        session.loop.run(max_ticks=5)
    assert said == ["log started", "backend configured", "ticking",
                    "backend closed, last command ValveCommand(hip_v=0.0, knee_v=0.0, "
                    "armed=False)", "log closed"]
    assert session.end.safe_state == "valves nulled and disarmed"


def test_a_backend_that_does_not_start_is_said_in_the_log_and_the_log_closed(monkeypatch):
    session, said, writer = _session(monkeypatch, fail_on="configure")
    with pytest.raises(DriverError, match="no such device"), session:
        pass  # never reached
    assert said[0] == "log started" and said[-1] == "log closed"
    assert writer.events == ["the watched backend did not start: mock: OSError: no such "
                             "device"]


class _Constant:
    """A hop law of the test's own: a constant V_c and a lookup of its own."""

    name = "constant"
    model_record = None
    events = ()

    def __init__(self) -> None:
        from hopper_rt.control.lookup import SteadyStateLookup

        self.lookup = SteadyStateLookup((0.0, 0.0, 0.0, 3.0), 0.30, 0.60)
        self.hops = 0

    def derived(self) -> dict[str, float]:
        return {"constant.v_c": 3.0}


def test_the_hop_law_is_chosen_when_the_controller_is_built():
    """Before: the calibration's transient stage swapped ``hop_controller`` after the
    controller was built, and the envelope, the first V_c and the log's derived record
    stayed the config law's."""
    law = _Constant()
    controller = HopperController(CONFIG, DEMAND, law=law)
    assert controller.hop_controller is law and controller.lookup is law.lookup
    assert controller.envelope == law.lookup.envelope(CONFIG.controller.hop.v_c_min_v,
                                                      CONFIG.controller.hop.v_c_max_v)
    assert controller.derived_constants()["constant.v_c"] == 3.0


def test_the_transient_stage_logs_its_own_law_from_the_start(tmp_path):
    from hopper_rt.calibration.session import HopSession, open_loop_config
    from hopper_rt.calibration.settings import CalibrationSettings
    from hopper_rt.calibration.transient import DitherLaw
    from hopper_rt.control.controller import make_lookup
    from hopper_rt.derived import DERIVED_METADATA
    from hopper_rt.mcaplog import log_info

    settings = CalibrationSettings(log_dir=tmp_path)
    law = DitherLaw(make_lookup(CONFIG), (0.40, 0.55), 4.0, (-10.0, 10.0), seed=1)
    with HopSession(open_loop_config(CONFIG, 0.0), settings, 0.47, log_name="t.mcap",
                    law=law) as session:
        records = session.hops(3)
    assert [r.law for r in records] == ["dither"] * 3
    derived = log_info(tmp_path / "t.mcap").metadata[DERIVED_METADATA]
    assert derived["dither.amplitude_v"] == (4.0).hex()
