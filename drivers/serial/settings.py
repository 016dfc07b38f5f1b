"""The ``[serial]`` table: the serial link to the I/O board and its fault limits, owned
by the serial backend (defaults in ``configs/serial.toml``).

Part of the configuration tree (:mod:`hopper_rt.config.schema`, which holds it as
``Config.serial``): a leaf of declarations that imports only the config's field helpers.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from hopper_rt.config.fields import flag, integer, number, text

__all__ = ["SerialConfig"]


@dataclass(frozen=True)
class SerialConfig:
    """The serial link to the I/O board and its fault limits (``docs/protocol.md``)."""

    port: str = text("pyserial URL of the board: a device path, socket://, loop://, spy://")
    baudrate: int = integer("line rate (virtual ports ignore it)", unit="baud", gt=0)
    low_latency: bool = flag("ask the USB serial driver for low latency, where allowed")
    emulator_timing: bool = flag("against a board that says it is an emulator, use the "
                                 "emulator profile's link timing")
    handshake_timeout_s: float = number("wait for each HELLO_ACK", unit="s", gt=0, le=5)
    hello_attempts: int = integer("HELLOs sent before giving up", ge=1, le=100)
    link_timeout_s: float = number("no SAMPLE this long: link lost", unit="s", gt=0, le=5)
    stale_age_s: float = number("a SAMPLE older than this when used is stale (0: no check)",
                                unit="s", ge=0, le=1)
    bad_frame_limit: int = integer("bad frames within bad_frame_window_s that are a fault",
                                   ge=1, le=1000)
    bad_frame_window_s: float = number("window of the bad-frame count", unit="s", gt=0,
                                       le=10)
    cmd_loss_limit: int = integer("COMMANDs in a row the board did not echo: a fault", ge=2,
                                  le=1000)
    watchdog_timeout_s: float = number("the board's watchdog: no valid COMMAND this long",
                                       unit="s", ge=0.002, le=1.0)

    def problems(self) -> Iterator[tuple[str, str]]:
        if not self.port.strip():
            yield "port", "must name a port (a device path or a pyserial URL)"
