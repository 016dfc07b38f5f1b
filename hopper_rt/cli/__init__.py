"""The ``hopper-rt`` command line.

Every command lives in its own module here, named in :data:`COMMANDS` and imported only
when it runs (click's lazy loading): ``hopper-rt replay`` does not pay for the sim, the
plots or the calibration's imports. Errors of the project's own tree
(:class:`~hopper_rt.errors.HopperError`) become one line on stderr and exit status 2:
never a traceback.
"""

from __future__ import annotations

import importlib

import click

from hopper_rt import __version__
from hopper_rt.errors import HopperError
from hopper_rt.held_signals import interrupted_status, stop_like_ctrl_c

#: Each command's name and where it lives (``module:attribute``).
COMMANDS = {
    "run": "hopper_rt.cli.run:run",
    "paper": "hopper_rt.cli.paper:paper",
    "plot": "hopper_rt.cli.plot:plot",
    "replay": "hopper_rt.cli.replay:replay",
    "calibrate": "hopper_rt.cli.calibrate:calibrate",
    "sweep": "hopper_rt.cli.sweep:sweep",
    "bench": "hopper_rt.cli.bench:bench",
    "config": "hopper_rt.cli.config_cmd:config_group",
    "emulate": "hopper_rt.cli.emulate:emulate",
    "log": "hopper_rt.cli.log_cmd:log_group",
    "identify": "hopper_rt.cli.identify:identify",
}


class UserError(click.ClickException):
    """A :class:`HopperError` shown to the user: ``Error: <one line>``, exit status 2."""

    exit_code = 2


#: The exit status of a command interrupted from the keyboard, for every command (the
#: shell's 128 + SIGINT; SIGTERM gives 143 and SIGHUP 129).
INTERRUPTED = 130


class _Group(click.Group):
    """A group that turns the project's errors into one-line messages, and Ctrl-C into
    one line and exit status 130 whatever the command (click would print "Aborted!" and
    exit 1); its commands are imported when asked for (:data:`COMMANDS`)."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(COMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        where = COMMANDS.get(name)
        if where is None:
            return None
        module, attribute = where.split(":")
        return getattr(importlib.import_module(module), attribute)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except HopperError as err:
            raise UserError(str(err)) from err
        except KeyboardInterrupt as err:  # Ctrl-C, or SIGTERM/SIGHUP (Stopped)
            status, words = interrupted_status(err)
            click.echo(f"hopper-rt {ctx.invoked_subcommand or ''}: {words}".replace(
                " :", ":"), err=True)
            ctx.exit(status)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="hopper-rt")
def cli() -> None:
    """hopper-rt: adaptive height control of a hydraulic hopping leg.

    Units: metres, seconds, volts, newtons, unless an option says otherwise.
    """



def main() -> None:
    """Console-script entry point."""
    stop_like_ctrl_c()
    cli(prog_name="hopper-rt")
