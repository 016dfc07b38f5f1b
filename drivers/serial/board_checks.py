"""The serial backend's checks of the board and its port, apart from the session.

The DAC scale a board states against ``rig.scaling.dac``, a SAMPLE echoing a safe
COMMAND, the emulator profile's link timing, and what the OS grants a port (its file
descriptor, low latency).
"""

from __future__ import annotations

import dataclasses
import errno
import math

import serial

from drivers.errors import DriverError
from drivers.serial.protocol import ErrorCode, Frame, HelloAck, MsgType, Sample, Status


def emulator_timing(link, overrides: dict, url: str):
    """``(link, note)``: the emulator profile's link limits over ``link`` (the caller's
    ``overrides`` still win), and the one line that says so."""
    from hopper_rt.config.loader import default_config_dir, read_toml

    profile = read_toml(default_config_dir() / "profiles" / "emulator.toml")["serial"]
    link = dataclasses.replace(link, **{**profile, **overrides})
    note = (f"the board on {url} is the emulator: link timing of the emulator profile "
            f"(link timeout {link.link_timeout_s * 1e3:g} ms, stale age "
            f"{link.stale_age_s * 1e3:g} ms, board watchdog {link.watchdog_timeout_s * 1e3:g} "
            "ms; serial.emulator_timing = false keeps the config's)")
    return link, note


def check_dac(ack: HelloAck, dac, url: str) -> None:
    """Refuse a board whose DAC scale is not ``rig.scaling.dac``: the safety clamp, the log
    and replay would all be in the host's volts while the valves get the board's."""
    same_range = abs(ack.dac_range_v - dac.range_v) <= 0.5e-3  # the board states mV
    if same_range and ack.dac_bits == dac.bits:
        return
    ratio = ack.dac_range_v / dac.range_v * 2.0 ** (dac.bits - ack.dac_bits)
    raise DriverError(
        f"serial: the board on {url} drives its valves at ±{ack.dac_range_v:g} V in "
        f"{ack.dac_bits} bits, but rig.scaling.dac says ±{dac.range_v:g} V in {dac.bits} "
        f"bits: every command would reach the valves {ratio:.3g}x as large; set "
        f"rig.scaling.dac to the board's (range_v = {ack.dac_range_v:g}, bits = "
        f"{ack.dac_bits}) or check the board")


def armed_mismatch(sample: Sample, armed_sent: dict[int, bool]) -> str | None:
    """The board's ARMED bit against the COMMAND it says it applied (``armed_sent``: seq ->
    armed): a board armed when we disarmed it (or disarmed on its own without saying why)
    is not under control."""
    want = armed_sent.get(sample.cmd_seq_echo)
    armed = bool(sample.status & Status.ARMED)
    if want is None or armed == want:
        return None
    return (f"serial link: the board reports {'ARMED' if armed else 'disarmed'} though "
            f"the COMMAND it applied (seq {sample.cmd_seq_echo}) was "
            f"{'armed' if want else 'disarmed'}")


def disarmed_echo(frame: Frame, sent: set[int]) -> bool:
    """A SAMPLE that echoes one of our safe COMMANDs and shows the valves disarmed."""
    if frame.type != MsgType.SAMPLE:
        return False
    sample = Sample.unpack(frame.payload)
    return sample.cmd_seq_echo in sent and not sample.status & Status.ARMED


def fileno(port) -> int | None:
    """The port's file descriptor, if it has one (device paths; not loop://, socket://)."""
    try:
        return port.fileno()
    except (AttributeError, OSError, ValueError, NotImplementedError, serial.SerialException):
        return None


def finite(x: float) -> float | None:
    return x if math.isfinite(x) else None


def ask_low_latency(port, wanted: bool) -> str:
    """Ask the OS for low latency on a USB serial adapter (Linux ASYNC_LOW_LATENCY via
    pyserial); returns what happened, for the run's events."""
    if not wanted:
        return "not asked"
    setter = getattr(port, "set_low_latency_mode", None)
    if setter is None:
        return "not available on this port type"
    try:
        setter(True)
    except (OSError, ValueError, NotImplementedError) as err:
        cause = err if isinstance(err, OSError) else err.__context__  # pyserial's ValueError
        if isinstance(cause, OSError) and cause.errno in (errno.ENOTTY, errno.EINVAL):
            return "not supported by this port"  # a pseudo-terminal, a non-USB port
        return f"refused: {err}"
    return "on"


def code_name(code: int) -> str:
    try:
        return ErrorCode(code).name
    except ValueError:
        return f"code 0x{code:02x}"
