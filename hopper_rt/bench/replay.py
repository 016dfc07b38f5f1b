"""``hopper-rt bench replay``: how fast ``hopper-rt replay`` re-runs a 60 s 1 kHz log, and
how much memory replay, ``log info`` and ``plot`` take on a 1 and a 10 min log.

Records ``hopper-rt run --driver sim --fast --duration 60`` once (the writer's layout: the
control topics, ``/state`` and ``/sim/truth`` in chunks of their own), and a copy in the
layout before the chunk groups (every topic in every chunk: rewritten by ``log recover``,
which chunks in file order). Then, in the same process, best of ``repeat`` rounds (a
round replays every log once):

- the replay of each (decode, controller, bit-for-bit comparison), as x real time;
- baseline 1: our own read of the topics replay needs (``read_messages`` of
  ``/sensors/raw`` and ``/command``), no controller;
- baseline 2: mcap-py's reader over the same topics, each message decoded with orjson;
- baseline 3, the one the aims are stated against: the code issue 16 was measured on
  (commit ``PRIOR_REV``, extracted by :mod:`hopper_rt.bench.prior`) records a log in its
  own layout and replays it; the current code replays that log and the split one. The
  issue measured the prior code at ``ISSUE_PRIOR_X`` x real time on its machine and aimed
  at ``AIMS_X``; ``speedup_*`` over the prior code is the figure that travels between
  machines, and ``*_issue_scale_x`` is ``ISSUE_PRIOR_X`` times it.

End to end (issue 23): ``hopper-rt replay LOG`` from the shell, imports included, in a fresh
process each time, on the 60 s log, against the code before issue 23 (commit
``CLI_PRIOR_REV``, which imported SciPy for the Kalman gain) replaying the log it recorded
itself, rounds interleaved; and the imports alone (the CLI and the replay engine). The
issue measured 1.51-1.58 s (38-40x) before and aimed at 60x: ``cli_speedup`` against the
aim's ``CLI_AIM_X / CLI_PRIOR_X`` is the figure that travels between machines.

Memory: a 10 min log is recorded too, and replay, ``log info`` and ``plot`` (its default
2 s window) each run in a fresh process on the 1 and the 10 min log; the figure is that
process's peak resident set (``VmHWM``: ``resource.getrusage``'s ``ru_maxrss`` survives
``exec`` on Linux and would report the forking parent's), and ``*_10min_over_1min`` the
ratio.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hopper_rt.bench import BenchResult
from hopper_rt.bench.prior import PriorProcess, prior_code

DURATION_S = 60.0
LONG_S = 600.0
TOPICS = ("/sensors/raw", "/command")
PRIOR_REV = "d8e0817"  # main before issue 16's reader, writer groups and lean tick
ISSUE_PRIOR_X = 28.0  # issue 16: the prior code replayed a 60 s log at 28x on its machine
AIMS_X = {"prior_layout": 100.0, "split": 120.0}  # issue 16's done-when
CLI_PRIOR_REV = "15ffe79"  # main before issue 23 (SciPy in the control path, eager CLI)
CLI_PRIOR_X, CLI_AIM_X = 38.8, 60.0  # issue 23: 1.51-1.58 s end to end before; the aim

#: ``hopper-rt`` in a fresh process, on whatever code ``cwd``/``PYTHONPATH`` put first;
#: with "imports" as its first argument, only the imports replay needs.
_CLI = """
import sys
from hopper_rt.cli import cli, main
if sys.argv[1] == "imports":
    getattr(cli, "get_command", lambda ctx, name: None)(None, "replay")
    import hopper_rt.cli.replay, replay.engine
else:
    sys.argv[0] = "hopper-rt"
    main()
"""

_PEAK = """
import sys
from pathlib import Path
what, path, out = sys.argv[1], sys.argv[2], sys.argv[3]
if what == "replay":
    from replay import replay
    assert replay(path).identical
elif what == "info":
    from hopper_rt.mcaplog import log_info
    log_info(path)
else:
    from hopper_rt.plots import plot_run
    plot_run(Path(path), Path(out), (5.0, 7.0))
# VmHWM, the peak resident set of this process image: getrusage's ru_maxrss survives
# exec on Linux, so in a child it reports the forking parent's size.
with open("/proc/self/status") as fh:
    print(next(line.split()[1] for line in fh if line.startswith("VmHWM:")))
"""


# On the prior code, a command a line: "record PATH SECONDS" records a log in its layout;
# "replay PATH" answers "SECONDS IDENTICAL" for one replay (a first call warms it up).
_PRIOR = """
import sys, time
from pathlib import Path
from hopper_rt.config import load_config
from hopper_rt.run import RunOptions, execute
from replay import replay
for line in sys.stdin:
    what, path, *rest = line.split()
    if what == "record":
        execute(load_config(), RunOptions(driver="sim", fast=True, duration_s=float(rest[0]),
                                          log_path=Path(path), print_hops=False))
        print("ok", flush=True)
    else:
        start = time.perf_counter()
        report = replay(path)
        print(time.perf_counter() - start, int(report.identical), flush=True)
"""


def _record(path: Path, duration_s: float) -> None:
    from hopper_rt.config import load_config
    from hopper_rt.run import RunOptions, execute

    execute(load_config(), RunOptions(driver="sim", fast=True, duration_s=duration_s,
                                      log_path=path, print_hops=False))


def _best(repeat: int, fn) -> tuple[float, object]:
    best, result = float("inf"), None
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - start)
    return best, result


def _own_read(path: Path) -> int:
    from hopper_rt.mcaplog import read_messages

    return sum(1 for _ in read_messages(path, TOPICS))


def _mcap_py_read(path: Path) -> int:
    import orjson
    from mcap.reader import make_reader

    n = 0
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=list(TOPICS)):
            orjson.loads(message.data)
            n += 1
    return n


def _peak_kb(what: str, path: Path, tmp: str) -> float:
    out = subprocess.run([sys.executable, "-c", _PEAK, what, str(path),
                          str(Path(tmp) / f"{what}.png")],
                         check=True, capture_output=True, text=True).stdout
    return float(out.split()[-1])


def _time_layouts(logs: dict[str, Path], repeat: int, figures: dict[str, float],
                  prior: PriorProcess | None) -> None:
    """The current replay of each log, with our read and mcap-py's read as baselines;
    rounds of the prior code's replay of its own log interleaved with ours."""
    from replay import replay

    best = dict.fromkeys(logs, float("inf"))
    prior_best = float("inf")
    if prior is not None:
        prior.ask(f"replay {logs['prior_layout']}")  # its imports and first-call set-up
    for _ in range(repeat):
        for name, log in logs.items():
            start = time.perf_counter()
            report = replay(log)
            best[name] = min(best[name], time.perf_counter() - start)
            figures[f"replay_{name}_identical"] = float(report.identical)
        if prior is not None:
            seconds, identical = prior.ask(f"replay {logs['prior_layout']}").split()
            prior_best = min(prior_best, float(seconds))
            figures["prior_code_identical"] = float(identical)
    for name, log in logs.items():
        figures[f"replay_{name}_s"] = best[name]
        figures[f"replay_{name}_x_realtime"] = DURATION_S / best[name]
        figures[f"own_read_{name}_s"] = _best(repeat, lambda log=log: _own_read(log))[0]
        figures[f"mcap_py_read_{name}_s"] = _best(
            repeat, lambda log=log: _mcap_py_read(log))[0]
        figures[f"replay_{name}_over_own_read"] = best[name] / figures[f"own_read_{name}_s"]
    figures["ticks"] = float(report.ticks)
    if prior is not None:
        _against_prior(prior_best, figures)


def _cli_seconds(args: list[str], cwd: str, env: dict | None = None) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", _CLI, *args], cwd=cwd, env=env, check=False,
                   capture_output=True)
    return time.perf_counter() - start


def _time_cli(ours: Path, repeat: int, tmp: str, figures: dict[str, float],
              notes: list[str]) -> None:
    """``hopper-rt replay`` end to end and the imports alone, ours (on ``ours``) and the
    code before issue 23 (on the log it records), fresh processes, rounds interleaved."""
    import os

    with prior_code(CLI_PRIOR_REV) as (tree, why):
        runs = {"cli": (ours, tmp, None)}
        if tree is None:
            notes.append(why.replace("prior-code baseline", "end-to-end baseline"))
        else:
            prior_log = Path(tmp) / "prior23.mcap"
            with PriorProcess(tree, _PRIOR) as prior:
                prior.ask(f"record {prior_log} {DURATION_S}")
            runs["prior23_cli"] = (prior_log, str(tree), dict(os.environ, PYTHONPATH=str(tree)))
        best = {f"{k}_{what}": float("inf") for k in runs for what in ("replay", "imports")}
        for _ in range(repeat):
            for name, (log, cwd, env) in runs.items():
                for what, args in (("replay", ["replay", str(log)]), ("imports", ["imports"])):
                    key = f"{name}_{what}"
                    best[key] = min(best[key], _cli_seconds(args, cwd, env))
    for key, seconds in best.items():
        figures[f"{key}_s"] = seconds
    figures["cli_replay_x_realtime"] = DURATION_S / best["cli_replay"]
    if "prior23_cli_replay" in best:
        figures["prior23_cli_replay_x_realtime"] = DURATION_S / best["prior23_cli_replay"]
        figures["cli_speedup"] = best["prior23_cli_replay"] / best["cli_replay"]
        figures["cli_speedup_aim"] = CLI_AIM_X / CLI_PRIOR_X
        figures["cli_replay_issue_scale_x"] = CLI_PRIOR_X * figures["cli_speedup"]


def _against_prior(prior_s: float, figures: dict[str, float]) -> None:
    """The current code's speed-up over the prior code's replay of its own log."""
    figures["prior_code_replay_s"] = prior_s
    figures["prior_code_x_realtime"] = DURATION_S / prior_s
    for name, aim in AIMS_X.items():
        speedup = prior_s / figures[f"replay_{name}_s"]
        figures[f"speedup_{name}"] = speedup
        figures[f"speedup_{name}_aim"] = aim / ISSUE_PRIOR_X
        figures[f"replay_{name}_issue_scale_x"] = ISSUE_PRIOR_X * speedup


def bench_replay(repeat: int) -> BenchResult:
    """See the module docstring (best of ``repeat`` for each timing)."""
    from hopper_rt.mcaplog import recover

    figures: dict[str, float] = {}
    notes: list[str] = []
    with (tempfile.TemporaryDirectory() as tmp, prior_code(PRIOR_REV) as (tree, why),
          contextlib.ExitStack() as stack):
        split = Path(tmp) / "run.mcap"
        _record(split, DURATION_S)
        logs = {"split": split, "mixed": Path(tmp) / "mixed.mcap"}
        recover(split, logs["mixed"])  # one chunk builder: every topic in every chunk
        prior = None
        if tree is not None:
            prior = stack.enter_context(PriorProcess(tree, _PRIOR))
            logs["prior_layout"] = Path(tmp) / "prior.mcap"
            prior.ask(f"record {logs['prior_layout']} {DURATION_S}")
        else:
            notes.append(why)
        _time_layouts(logs, repeat, figures, prior)
        _time_cli(split, repeat, tmp, figures, notes)
        figures["log_mb"] = split.stat().st_size / 1e6
        long = Path(tmp) / "long.mcap"
        _record(long, LONG_S)
        for what in ("replay", "info", "plot"):
            short_kb, long_kb = _peak_kb(what, split, tmp), _peak_kb(what, long, tmp)
            figures[f"{what}_1min_peak_mb"] = short_kb / 1024
            figures[f"{what}_10min_peak_mb"] = long_kb / 1024
            figures[f"{what}_10min_over_1min"] = long_kb / short_kb
    return BenchResult(
        name="replay",
        figures=figures,
        notes=[
            *notes,
            f"a {DURATION_S:g} s lockstep sim log (1 kHz, sim truth included), replayed with "
            "no override: decode, controller, bit-for-bit comparison; split = the writer's "
            "chunk groups, mixed = every topic in every chunk (the layout before them)",
            "own_read: read_messages of /sensors/raw and /command; mcap_py_read: "
            "mcap.reader iter_messages of the same, orjson per message",
            f"peak memory: a fresh process each, on the 60 s and a {LONG_S:g} s log; plot "
            "draws its default 5-7 s window",
            f"prior code: commit {PRIOR_REV} (before issue 16), replaying the log it "
            f"recorded in its own layout (prior_layout); speedup_* = its time over ours, "
            f"aim = issue 16's aim over its {ISSUE_PRIOR_X:g}x; *_issue_scale_x = "
            f"{ISSUE_PRIOR_X:g} x speedup",
            f"cli: `hopper-rt replay` of the 60 s log from a fresh process, imports "
            f"included; prior23_cli: the code before issue 23 ({CLI_PRIOR_REV}) on the log "
            f"it recorded; cli_speedup = its time over ours, aim = {CLI_AIM_X:g}x over the "
            f"{CLI_PRIOR_X:g}x the issue measured before; *_imports: the imports alone",
            f"best of {repeat} runs each",
        ],
    )
