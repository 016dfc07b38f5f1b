"""Every backend of the package passes the contract kit (``drivers.testing``): mock, sim,
serial over ``loop://`` against a scripted board, and serial against the board emulator
in its own process. The kit itself fails a backend that breaks a rule."""

from __future__ import annotations

import dataclasses

import pytest

from drivers.capabilities import CAPABILITY_TOPICS, LinkHealth
from drivers.mock import MockBackend
from drivers.testing import CONTRACT, ContractViolation, check_all, check_contract
from hopper_rt.config import load_config
from hopper_rt.config.fields import number
from hopper_rt.mcaplog.topics import BACKEND_TOPICS

CONFIG = load_config()
RULES = list(CONTRACT)


@pytest.mark.parametrize("rule", RULES)
def test_the_mock_backend_keeps_the_contract(rule):
    check_contract(lambda: MockBackend(CONFIG), rule)


@pytest.mark.parametrize("rule", RULES)
def test_the_sim_backend_keeps_the_contract(rule):
    from drivers.sim.backend import SimBackend

    check_contract(lambda: SimBackend(CONFIG, seed=3), rule)


@pytest.mark.parametrize("rule", RULES)
def test_the_serial_backend_over_loop_keeps_the_contract(rule, monkeypatch):
    pytest.importorskip("serial")
    from test_serial_link import LoopBoard

    from drivers.serial.backend import SerialBackend

    LoopBoard(monkeypatch)
    # The stale-sample rule compares wall-clock ages with 4 ms, which a busy machine's
    # scheduler exceeds between two lines of a test: off here (test_serial_link tests it).
    check_contract(lambda: SerialBackend(CONFIG, port="loop://", stale_age_s=0.0), rule)


@pytest.fixture(scope="module")
def emulator(tmp_path_factory):
    pytest.importorskip("serial")
    from hopper_rt.bench.faults import emulator_config, emulator_process

    cfg = emulator_config()
    # A lockstep board silent for 3 s is gone; no busy machine stalls a process as long.
    cfg = dataclasses.replace(cfg, serial=dataclasses.replace(
        cfg.serial, link_timeout_s=3.0, emulator_timing=False))
    with emulator_process(cfg, tmp_path_factory.mktemp("board"), lockstep=True) as port:
        yield cfg, str(port)


@pytest.mark.parametrize("rule", RULES)
def test_the_serial_backend_against_the_emulator_keeps_the_contract(rule, emulator):
    from drivers.serial.backend import SerialBackend

    cfg, port = emulator
    check_contract(lambda: SerialBackend(cfg, port=port, lockstep=True), rule)


def test_the_capabilities_topics_are_the_logs_backend_topics():
    assert sorted(CAPABILITY_TOPICS.values()) == sorted(BACKEND_TOPICS)


# --- the kit fails what breaks a rule -----------------------------------------------------


class _Unsafe(MockBackend):
    """Forgets the safe command on close (as a backend overriding close() might)."""

    name = "unsafe"

    def close(self) -> None:
        from drivers.base import State

        self.state = State.CLOSED


class _FrozenClock(MockBackend):
    name = "frozen"

    def _read(self):
        return dataclasses.replace(super()._read(), board_time_us=7)


class _ClaimsALink(MockBackend):
    name = "claims"
    provides = (LinkHealth,)
    topics = ("/loop/link",)


class _StrayTopic(MockBackend):
    name = "stray"
    topics = ("/sim/truth",)


class _Unnamed(MockBackend):
    name = "base"


@dataclasses.dataclass(frozen=True)
class _NoDefault:
    gain: float = number("a gain", gt=0)


class _TableWithoutDefault(MockBackend):
    name = "table"
    settings_type = _NoDefault


@pytest.mark.parametrize(("cls", "message"), [
    (_Unsafe, "safe close: after close() the last command is ValveCommand(hip_v=0.5"),
    (_FrozenClock, "ticks: board_time_us 7 -> 7: must increase"),
    (_ClaimsALink, "declarations: declares LinkHealth but lacks one of its methods"),
    (_StrayTopic, "declarations: topic '/sim/truth': only a declared capability's topic"),
    (_Unnamed, "declarations: name 'base'"),
    (_TableWithoutDefault, "declarations: settings field gain: give it its default="),
])
def test_the_kit_names_the_rule_a_backend_breaks(cls, message):
    with pytest.raises(ContractViolation) as caught:
        check_all(lambda: cls(CONFIG))
    assert str(caught.value).startswith(message)


def test_an_unknown_rule_is_named():
    with pytest.raises(ValueError, match="no contract rule 'speed'; the rules: declarations"):
        check_contract(lambda: MockBackend(CONFIG), "speed")



class _LinkedMock(MockBackend):
    """A backend behind a link: its health record once a second."""

    name = "linked"
    provides = (LinkHealth,)
    topics = ("/loop/link",)

    def link_record(self):
        from drivers.serial.health import LinkRecord

        t_s = self.latest().board_time_us * 1e-6
        return LinkRecord(t_s, *([0] * (len(dataclasses.fields(LinkRecord)) - 1)))

    def link_summary(self) -> dict:
        return {"samples": 1}


def test_a_linked_backend_s_health_reaches_the_log_whatever_its_name(tmp_path, monkeypatch):
    """Before: /loop/link was registered for the backend named "serial" only, while the
    loop logged any backend's link_record(): the log refused the records and the error was
    swallowed, so another linked backend's health never reached the log."""
    import drivers
    from hopper_rt.config import load_config as load
    from hopper_rt.mcaplog import read_messages
    from hopper_rt.run import RunOptions, execute

    monkeypatch.setitem(drivers.BACKENDS, "linked", f"{__name__}:_LinkedMock")
    overlay = tmp_path / "still.toml"  # the mock repeats exact codes: no freeze checks
    overlay.write_text("[safety]\nanalog_freeze_s = 0.0\nencoder_freeze_s = 0.0\n"
                       "flight_timeout_s = 0.0\n")
    summary = execute(load(overlay), RunOptions(
        driver="linked", fast=True, duration_s=2.5, demand="0.47", print_hops=False,
        log_path=tmp_path / "linked.mcap"))
    assert summary.fault is None and summary.link == {"samples": 1}
    links = [t for t, _, _ in read_messages(tmp_path / "linked.mcap", topics=("/loop/link",))]
    assert len(links) == 3  # at the first tick, then once a second: 2.5 s
