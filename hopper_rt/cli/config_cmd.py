"""``hopper-rt config show``: print the resolved configuration as TOML."""

from __future__ import annotations

from pathlib import Path

import click

from hopper_rt.config import dump_config, load_config


def profile_names() -> list[str]:
    """The built-in profiles shipped with the package (``configs/profiles/*.toml``)."""
    from hopper_rt.config.loader import default_config_dir

    return sorted(p.stem for p in (default_config_dir() / "profiles").glob("*.toml"))


def _profile(ctx: click.Context, param, value: str | None) -> None:
    if value is None:
        return
    names = profile_names()
    if value not in names:
        raise click.BadParameter(f"{value!r}: no such profile; built in: {', '.join(names)}")
    from hopper_rt.config.loader import default_config_dir

    ctx.meta["hopper_rt.profile"] = default_config_dir() / "profiles" / f"{value}.toml"


def _with_profile(ctx: click.Context, param, value: Path | None):
    """``--config FILE`` on top of ``--profile NAME`` on top of the defaults: the command
    gets what ``load_config`` takes (None, a path, or both in order)."""
    profile = ctx.meta.get("hopper_rt.profile")
    if profile is None:
        return value
    return profile if value is None else (profile, value)


def config_option(command):
    """``--profile NAME`` (a built-in profile, e.g. ``emulator``) and ``--config FILE``."""
    command = click.option(
        "--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
        default=None, callback=_with_profile,
        help="TOML file overriding any subset of the defaults (and of --profile); see "
             "`hopper-rt config show`.")(command)
    return click.option(
        "--profile", default=None, metavar="NAME", is_eager=True, expose_value=False,
        callback=_profile,
        help="A built-in profile under --config (shipped with the package): emulator, the "
             "link timing for the board emulator on a busy or non-real-time machine.")(command)


@click.group("config")
def config_group() -> None:
    """Inspect the configuration."""


@config_group.command("show")
@config_option
def show(config_path: Path | None) -> None:
    """Print the resolved configuration (defaults, then --config on top) as TOML."""
    click.echo(dump_config(load_config(config_path)), nl=False)
