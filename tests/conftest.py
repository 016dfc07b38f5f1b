"""Session-wide test set-up: the ``realtime`` marker's timing check, and every MCAP log a
test writes read back by the ``mcap`` library's own reader.

A test marked ``realtime`` runs the serial path end to end on the wall clock (a real-time
host loop against a free-running board emulator); its verdict holds only on a machine
that keeps a 1 kHz loop's deadlines. Once per session a short measurement decides whether
this one does right now; if not, each such test is skipped with what was measured. Every
other test must pass however busy the machine is.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

#: The measurement: ticks of a 1 ms loop on absolute deadlines, each with this much work
#: (the loop's compute is a few tenths of a ms: sleeps alone keep their deadlines on a
#: machine whose every core is busy, work does not).
TICKS, PERIOD_S, WORK_S = 500, 0.001, 0.0003
#: At most this share of ticks may finish past their period, and none this late.
MAX_LATE_SHARE, MAX_LATE_S = 0.01, 0.020


def _measure() -> tuple[int, float]:
    """``(ticks finished past their period, worst lateness s)`` of one measurement."""
    clock = time.perf_counter
    late, worst = 0, 0.0
    deadline = clock() + PERIOD_S
    for _ in range(TICKS):
        left = deadline - clock()
        if left > 0:
            time.sleep(left)
        start = clock()
        while clock() - start < WORK_S:
            pass
        over = clock() - deadline - WORK_S
        late += over > PERIOD_S
        worst = max(worst, over)
        deadline = max(deadline + PERIOD_S, clock())  # a late loop does not catch up
    return late, worst


@pytest.fixture(scope="session")
def realtime_timing() -> str | None:
    """None if this machine holds a 1 kHz loop's timing now, else why not (one line)."""
    late, worst = _measure()
    if late <= MAX_LATE_SHARE * TICKS and worst <= MAX_LATE_S:
        return None
    return (f"this machine cannot hold real-time timing now: of {TICKS} 1 ms ticks with "
            f"{WORK_S * 1e3:g} ms of work each, {late} finished past their period (limit "
            f"{MAX_LATE_SHARE:.0%}), the latest {worst * 1e3:.1f} ms late (limit "
            f"{MAX_LATE_S * 1e3:g} ms)")


@pytest.fixture(autouse=True)
def _realtime_only_when_timing_holds(request):
    if request.node.get_closest_marker("realtime") is not None:
        why = request.getfixturevalue("realtime_timing")
        if why is not None:
            pytest.skip(why)


#: The bytes that end a complete MCAP file (hopper_rt.mcaplog.format.MAGIC, written out:
#: the check must not lean on the code it checks).
_MCAP_MAGIC = b"\x89MCAP0\r\n"


def read_back_with_mcap(path: Path) -> int:
    """Read a complete MCAP file with mcap-py alone, every CRC checked: front to back as a
    stream (each channel's record before its messages, chunk CRCs), then its summary
    through the index. Returns the messages read; raises what mcap-py raises."""
    from mcap.reader import NonSeekingReader, make_reader

    with open(path, "rb") as f:
        count = sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages())
    with open(path, "rb") as f:
        summary = make_reader(f, validate_crcs=True).get_summary()
    assert summary is not None and summary.statistics.message_count == count, path
    return count


def _complete(path: Path) -> bool:
    with open(path, "rb") as f:
        f.seek(0, 2)
        if f.tell() < 2 * len(_MCAP_MAGIC):
            return False
        f.seek(-len(_MCAP_MAGIC), 2)
        return f.read() == _MCAP_MAGIC


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    """After a test that passed, each complete ``.mcap`` file it left in its ``tmp_path``
    is read back by mcap-py with CRC validation: a file this package writes is one any
    MCAP tool reads. A test that damages complete files on purpose is marked
    ``damaged_logs``."""
    result = yield
    folder = item.funcargs.get("tmp_path") if hasattr(item, "funcargs") else None
    if folder is None or item.get_closest_marker("damaged_logs") is not None:
        return result
    for path in sorted(Path(folder).rglob("*.mcap")):
        if path.is_file() and not path.is_symlink() and _complete(path):
            read_back_with_mcap(path)
    return result
