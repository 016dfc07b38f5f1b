"""``hopper-rt plot LOG``: hop periods and V_c per hop, and a window of valve commands."""

from __future__ import annotations

from pathlib import Path

import click

from hopper_rt.cli.paths import check_writable, png_path


def _window(ctx, param, value: str) -> tuple[float, float]:
    try:
        start, end = (float(v) for v in value.split(":"))
    except ValueError:
        raise click.BadParameter(f"{value!r}: write START:END in seconds, e.g. 5:7") from None
    if not 0 <= start < end:
        raise click.BadParameter(f"{value!r}: need 0 <= START < END")
    return start, end


@click.command(short_help="Plot a run: hop periods and V_c, valve commands in a window.")
@click.argument("log", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              callback=lambda ctx, p, v: png_path(v, "-o"),
              help="PNG to write. Default: LOG with .png.")
@click.option("--window", default="5:7", show_default=True, callback=_window,
              metavar="START:END", help="Seconds from the log's start for the lower panel.")
def plot(log: Path, output: Path | None, window: tuple[float, float]) -> None:
    """Plot LOG as the paper's Figs. 13-14: demanded and achieved period per hop with V_c
    underneath (saturated hops circled), and the phase and valve commands in a window."""
    from hopper_rt.plots import plot_run

    out = output or log.with_suffix(".png")
    check_writable(out, "-o")
    hops, note = plot_run(log, out, window)
    if note:
        click.echo(f"hopper-rt: note: {note}", err=True)
    click.echo(f"wrote {out} ({hops} hops)")
