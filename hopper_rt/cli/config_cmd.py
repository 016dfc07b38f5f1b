"""``hopper-rt config show``: print the resolved configuration as TOML."""

from __future__ import annotations

from pathlib import Path

import click

from hopper_rt.config import dump_config, load_config

config_option = click.option(
    "--config", "config_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
    help="TOML file overriding any subset of the defaults (see `hopper-rt config show`).",
)


@click.group("config")
def config_group() -> None:
    """Inspect the configuration."""


@config_group.command("show")
@config_option
def show(config_path: Path | None) -> None:
    """Print the resolved configuration (defaults, then --config on top) as TOML."""
    click.echo(dump_config(load_config(config_path)), nl=False)
