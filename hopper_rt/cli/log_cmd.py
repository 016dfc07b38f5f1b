"""``hopper-rt log info`` and ``hopper-rt log recover``."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import click

from hopper_rt.errors import HopperError
from hopper_rt.stdout import printable

_log_path = click.Path(exists=True, dir_okay=False, path_type=Path)


@click.group("log")
def log_group() -> None:
    """Inspect and repair run logs (MCAP)."""


@log_group.command("info")
@click.argument("log", type=_log_path)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--samples", is_flag=True,
              help="Also print the median, least and greatest of each /sensors/raw field "
                   "(the raw counts: sensor zeros at the home pose).")
def info(log: Path, as_json: bool, samples: bool) -> None:
    """Summarise LOG: topics and counts, duration (from its first to its last sample),
    hops, faults, how the run ended and how it was made."""
    from hopper_rt.mcaplog import log_info

    li = log_info(log)
    meta = li.metadata.get("hopper-rt", {})
    if as_json:
        click.echo(json.dumps({
            "path": li.path, "complete": li.complete, "problem": li.problem,
            "ended": _ended(li), "topics": li.topics, "duration_s": li.duration_s,
            "hops": li.hops, "faults": [text for _, text in li.faults],
            "stops": [text for _, text in li.stops], "metadata": li.metadata,
            "bytes": li.bytes,
            "damaged_chunks": [dataclasses.asdict(d) for d in li.damaged]}, indent=1))
        return
    state = _ended(li)
    if li.damaged:
        state += f", {len(li.damaged)} DAMAGED chunk(s)"
    click.echo(f"{printable(li.path)}: {state}, {li.bytes / 1e6:.2f} MB, "
               f"{li.duration_s:.2f} s{' of samples' if li.samples_ns else ''}, {li.hops} hops")
    made = ", ".join(f"{word} {printable(meta.get(key, '?'), 60)}" for word, key in (
        ("hopper-rt", "version"), ("driver", "driver"), ("seed", "seed"), ("clock", "clock"),
        ("demand", "demand")))
    click.echo(f"made by {made}")
    names = {topic: printable(topic, 60) for topic in li.topics}
    width = max((len(t) for t in names.values()), default=0)
    for topic, count in sorted(li.topics.items()):
        click.echo(f"  {names[topic]:<{width}}  {count:>8}")
    for _, text in li.faults:
        click.echo(f"  fault: {printable(text)}")
    for _, text in li.stops:
        click.echo(f"  stopped: {printable(text)}")
    for chunk in li.damaged:
        click.echo(f"  damaged: {printable(chunk.describe())}")
    if not li.complete or li.damaged:
        click.echo(f"  repair with: hopper-rt log recover {log} -o FIXED.mcap")
    if samples:
        _print_samples(log)


def _print_samples(log: Path) -> None:
    """Median, least and greatest of each raw sample field (``statistics.median``: the
    bring-up's zeros, not a control-path figure)."""
    import statistics

    from hopper_rt.mcaplog import read_messages
    from hopper_rt.mcaplog.topics import SENSORS_RAW

    rows = [m for _, _, m in read_messages(log, [SENSORS_RAW.name])]
    if not rows:
        raise HopperError(f"{log}: no {SENSORS_RAW.name} message to summarise")
    click.echo(f"{SENSORS_RAW.name}, {len(rows)} samples: median (least .. greatest)")
    for name in ("hip_counts", "knee_counts", "stringpot_counts", "accel_counts"):
        values = [r[name] for r in rows if isinstance(r.get(name), int)]
        if values:
            click.echo(f"  {name:<17} {statistics.median(values):>9g} ({min(values)} .. "
                       f"{max(values)})")


#: How the log writer ended a complete file (its end metadata), in words.
_WRITER_ENDED = {
    "parent-died": "the run's process died before it closed the log (killed?); the log "
                   "writer finished the file",
    "terminated": "the log writer was stopped (SIGTERM) before the run closed the log",
    "error": "the log writer stopped on an error",
}


def _ended(li) -> str:
    """The state of the file and how its run ended, in words."""
    if not li.complete:
        return f"CUT SHORT ({printable(li.problem)})"
    ended = li.ended
    if ended in _WRITER_ENDED:
        return f"complete, but {_WRITER_ENDED[ended]}"
    if li.stops:
        return "complete, the run stopped from outside"
    if li.faults:
        return "complete, the run ended on a fault"
    if ended is None:
        return "complete (no end record: not written by hopper-rt's log writer)"
    return "complete"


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
