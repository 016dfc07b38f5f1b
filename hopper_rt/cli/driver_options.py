"""``--driver-option KEY=VALUE``: a backend's own options from the command line (run,
calibrate, and emulate for the sim behind the board), as ``open_backend(name, config,
KEY=VALUE, ...)`` takes them.

A VALUE is read as a TOML value when it is one (``20``, ``0.25``, ``true``, ``"x"``), else
as the text itself (``/dev/ttyUSB0``): ``--driver-option link_timeout_s=0.05`` is a number.
"""

from __future__ import annotations

import tomllib

import click

from drivers import check_options
from drivers.errors import DriverError

_KEY_HELP = "KEY=VALUE"


def _parse(ctx, param, values: tuple[str, ...]) -> dict:
    options: dict = {}
    for text in values:
        key, sep, value = text.partition("=")
        key = key.strip()
        if not sep or not key.isidentifier():
            raise click.BadParameter(f"{text!r}: write KEY=VALUE, KEY a name (e.g. "
                                     "link_timeout_s=0.05)")
        if key in options:
            raise click.BadParameter(f"{key!r} given twice")
        try:
            options[key] = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            options[key] = value
    return options


_HELP = ("An option of the backend itself, repeatable (serial: any [serial] key, e.g. "
         "link_timeout_s=0.05; sim: drop_height_m; another package's backend: its own). "
         "VALUE as TOML when it is a number, true/false or a quoted string.")


def driver_option(command=None, *, help_text: str = _HELP):
    """The ``--driver-option`` option (repeatable) as ``driver_options``, a dict; as
    ``@driver_option`` or ``@driver_option(help_text=...)``."""
    def decorate(cmd):
        return click.option("--driver-option", "driver_options", multiple=True,
                            callback=_parse, metavar=_KEY_HELP, help=help_text)(cmd)

    return decorate if command is None else decorate(command)


def check_backend(driver: str, options: dict, *, fast: bool = False) -> None:
    """Refuse, as a usage error, options the backend does not take and a lockstep
    (``--fast``) run of a plant that moves on wall-clock time: before anything starts."""
    try:
        cls = check_options(driver, options)
    except DriverError as err:
        raise click.UsageError(f"--driver-option: {err}") from None
    if fast and cls.plant_on_wall_clock:
        raise click.UsageError(f"--fast runs on the plant's own time, and the {driver} "
                               "backend's moves on wall-clock time: only with a simulated "
                               "or played-back plant (--driver sim)")
