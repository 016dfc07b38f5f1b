"""``hopper-rt emulate``: the I/O board's emulator on a pseudo-terminal, backed by the sim."""

from __future__ import annotations

import os
import time
from pathlib import Path

import click

from hopper_rt.cli.config_cmd import config_option
from hopper_rt.config import load_config


@click.command(short_help="Emulate the serial I/O board on a pseudo-terminal (sim behind).")
@click.option("--port-link", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also make this symlink to the pseudo-terminal's device.")
@click.option("--duration", "duration_s", type=click.FloatRange(min=0.1), default=None,
              help="Stop after this many seconds (default: until Ctrl-C).")
@config_option
def emulate(port_link: Path | None, duration_s: float | None, config_path: Path | None) -> None:
    """Speak the board protocol (docs/protocol.md) on a pseudo-terminal, with the simulated
    rig behind it, in lockstep: each COMMAND advances the sim one tick and is answered by
    one SAMPLE. Prints the device to give `hopper-rt run --driver serial --port`.

    Fault injection (--fault) is not built yet.
    """
    from drivers.serial.emulator import BoardEmulator, open_pty

    cfg = load_config(config_path)
    master, name, slave_fd = open_pty()
    if port_link is not None:
        if port_link.is_symlink() or port_link.exists():
            port_link.unlink()
        port_link.symlink_to(name)
    click.echo(f"board emulator on {name}" + (f" ({port_link})" if port_link else ""))
    board = BoardEmulator(cfg, master)
    end = None if duration_s is None else time.monotonic() + duration_s
    try:
        while end is None or time.monotonic() < end:
            if not board.step():
                time.sleep(0.0001)
    except KeyboardInterrupt:
        pass
    finally:
        master.close()
        os.close(slave_fd)
        if port_link is not None and port_link.is_symlink():
            port_link.unlink()
