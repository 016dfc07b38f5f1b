"""``hopper-rt log info`` and ``hopper-rt log recover``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import click

_log_path = click.Path(exists=True, dir_okay=False, path_type=Path)


@click.group("log")
def log_group() -> None:
    """Inspect and repair run logs (MCAP)."""


@log_group.command("info")
@click.argument("log", type=_log_path)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def info(log: Path, as_json: bool) -> None:
    """Summarise LOG: topics and counts, duration, hops, faults, how it was made."""
    from hopper_rt.mcaplog import log_info

    li = log_info(log)
    meta = li.metadata.get("hopper-rt", {})
    if as_json:
        click.echo(json.dumps({
            "path": li.path, "complete": li.complete, "problem": li.problem,
            "topics": li.topics, "duration_s": li.duration_s, "hops": li.hops,
            "faults": [text for _, text in li.faults], "metadata": li.metadata,
            "bytes": li.bytes,
            "damaged_chunks": [dataclasses.asdict(d) for d in li.damaged]}, indent=1))
        return
    state = "complete" if li.complete else f"CUT SHORT ({li.problem})"
    if li.damaged:
        state += f", {len(li.damaged)} DAMAGED chunk(s)"
    click.echo(f"{li.path}: {state}, {li.bytes / 1e6:.2f} MB, {li.duration_s:.2f} s, "
               f"{li.hops} hops")
    click.echo(f"made by hopper-rt {meta.get('version', '?')}, driver {meta.get('driver', '?')}"
               f", seed {meta.get('seed', '?')}, clock {meta.get('clock', '?')}, "
               f"demand {meta.get('demand', '?')}")
    width = max((len(t) for t in li.topics), default=0)
    for topic, count in sorted(li.topics.items()):
        click.echo(f"  {topic:<{width}}  {count:>8}")
    for _, text in li.faults:
        click.echo(f"  fault: {text}")
    for chunk in li.damaged:
        click.echo(f"  damaged: {chunk.describe()}")
    if not li.complete or li.damaged:
        click.echo(f"  repair with: hopper-rt log recover {log} -o FIXED.mcap")


@log_group.command("recover")
@click.argument("log", type=_log_path)
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path),
              required=True, help="The complete, indexed file to write.")
def recover_cmd(log: Path, output: Path) -> None:
    """Rewrite a killed run's LOG into a complete, indexed file (every intact message)."""
    from hopper_rt.mcaplog import recover

    if output.resolve() == log.resolve():
        raise click.BadParameter("must differ from LOG", param_hint="-o")
    r = recover(log, output)
    kept = sum(r.messages.values())
    span = (r.end_ns - r.start_ns) * 1e-9 if r.start_ns is not None else 0.0
    if r.input_complete:
        what = "was already complete" + (f", but {r.problem}" if r.problem else "")
    else:
        what = f"was cut short: {r.problem}"
    click.echo(f"{log} {what}")
    click.echo(f"wrote {output}: {kept} messages over {span:.2f} s, "
               f"{len(r.metadata)} metadata records")
