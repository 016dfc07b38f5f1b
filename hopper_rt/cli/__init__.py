"""The ``hopper-rt`` command line.

Every command lives in its own module here and is added to the group below. Errors of the
project's own tree (:class:`~hopper_rt.errors.HopperError`) become one line on stderr and
exit status 2: never a traceback.
"""

from __future__ import annotations

import click

from hopper_rt import __version__
from hopper_rt.cli.bench import bench
from hopper_rt.cli.calibrate import calibrate
from hopper_rt.cli.config_cmd import config_group
from hopper_rt.cli.emulate import emulate
from hopper_rt.cli.log_cmd import log_group
from hopper_rt.cli.paper import paper
from hopper_rt.cli.plot import plot
from hopper_rt.cli.replay import replay
from hopper_rt.cli.run import run
from hopper_rt.cli.sweep import sweep
from hopper_rt.errors import HopperError


class UserError(click.ClickException):
    """A :class:`HopperError` shown to the user: ``Error: <one line>``, exit status 2."""

    exit_code = 2


#: The exit status of a command interrupted from the keyboard, for every command (the
#: shell's 128 + SIGINT; a run also has 143 for SIGTERM and 129 for SIGHUP).
INTERRUPTED = 130


class _Group(click.Group):
    """A group that turns the project's errors into one-line messages, and Ctrl-C into
    one line and exit status 130 whatever the command (click would print "Aborted!" and
    exit 1)."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except HopperError as err:
            raise UserError(str(err)) from err
        except KeyboardInterrupt:
            click.echo(f"hopper-rt {ctx.invoked_subcommand or ''}: interrupted".replace(
                " :", ":"), err=True)
            ctx.exit(INTERRUPTED)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="hopper-rt")
def cli() -> None:
    """hopper-rt: adaptive height control of a hydraulic hopping leg.

    Units: metres, seconds, volts, newtons, unless an option says otherwise.
    """


cli.add_command(run)
cli.add_command(paper)
cli.add_command(plot)
cli.add_command(replay)
cli.add_command(calibrate)
cli.add_command(sweep)
cli.add_command(bench)
cli.add_command(config_group)
cli.add_command(emulate)
cli.add_command(log_group)


def main() -> None:
    """Console-script entry point."""
    cli(prog_name="hopper-rt")
