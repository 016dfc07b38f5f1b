"""``hopper-rt bench NAME``: run a benchmark and print its figures."""

from __future__ import annotations

import json

import click

from hopper_rt.bench import REGISTRY, SUMMARIES, run_benchmark


def format_table(rows: list[dict[str, str]]) -> list[str]:
    """Rows of equal keys as a Markdown table (pasteable into BENCHMARKS.md)."""
    if not rows:
        return []
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(r[k] for k in keys) + " |" for r in rows]
    return lines


def _listing() -> str:
    width = max(map(len, SUMMARIES))
    return "\n".join(f"{name:<{width}}  {SUMMARIES[name]}" for name in sorted(REGISTRY))


class _Bench(click.Command):
    def format_epilog(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        with formatter.section("Benchmarks"):
            formatter.write_dl([(name, SUMMARIES[name]) for name in sorted(REGISTRY)])


@click.command(cls=_Bench,
               short_help="Run a benchmark (ratios against a baseline of the same run).")
@click.argument("name", metavar="NAME", type=click.Choice([*sorted(REGISTRY), "list"]))
@click.option("--repeat", type=click.IntRange(1, 100), default=3, show_default=True,
              help="Runs of each measurement; the best counts.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
@click.option("--scheduler", metavar="ADDRESS", default=None,
              help="The benchmarks that fan out (tracking, robustness): run their runs on "
                   "this Dask scheduler (tcp://HOST:8786) instead of local processes.")
def bench(name: str, repeat: int, as_json: bool, scheduler: str | None) -> None:
    """Run benchmark NAME and print what it measured, with the machine it ran on.

    Times are in seconds; *_ratio figures compare against the baseline measured in the
    same run. BENCHMARKS.md keeps the latest results. `hopper-rt bench list` names them.
    """
    if name == "list":
        click.echo(_listing())
        return
    result = run_benchmark(name, repeat, scheduler)
    if as_json:
        click.echo(json.dumps({"name": result.name, "figures": result.figures,
                               "notes": result.notes, "table": result.table,
                               "machine": result.machine}, indent=1))
        return
    click.echo(f"benchmark {result.name}")
    for line in format_table(result.table):
        click.echo(f"  {line}")
    for key, value in result.figures.items():
        click.echo(f"  {key:<32} {value:.4g}")
    for note in result.notes:
        click.echo(f"  - {note}")
    m = result.machine
    click.echo(f"  machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}")
