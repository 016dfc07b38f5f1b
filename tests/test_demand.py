"""Demand schedules (``--demand``) and scenario events (``--at``): every form and error."""

from __future__ import annotations

import pytest

from hopper_rt.demand import DemandError, DemandSchedule, ScenarioEvent, parse_demand, parse_event
from hopper_rt.errors import HopperError

KW = {"seed": 1, "hops": 60, "step_hops": 6, "random_hold": 3, "start_hops": 0}


def demand(spec: str, **over) -> DemandSchedule:
    return parse_demand(spec, **(KW | over))


def periods(schedule: DemandSchedule, n: int) -> list[float]:
    return [schedule.period_s(h) for h in range(n)]


def one_line_error(spec: str, **over) -> str:
    with pytest.raises(DemandError) as info:
        demand(spec, **over)
    text = str(info.value)
    assert text and "\n" not in text and text == text.strip()
    assert isinstance(info.value, HopperError)  # the CLI turns it into one line, exit 2
    return text


# --- the forms ---------------------------------------------------------------------------


def test_constant():
    s = demand("0.472")
    assert s.values == (0.472,) and s.spec == "0.472"
    assert periods(s, 50) == [0.472] * 50


def test_constant_accepts_the_ends_of_the_allowed_range():
    assert demand("0.05").period_s(0) == 0.05
    assert demand("5").period_s(10) == 5.0


def test_steps_hold_each_value_for_step_hops_and_keep_the_last():
    s = demand("steps:0.40,0.50,0.45", step_hops=4)
    assert s.values == (0.40, 0.50, 0.45) and s.hold == 4
    assert periods(s, 16) == [0.40] * 4 + [0.50] * 4 + [0.45] * 8
    assert s.period_s(10_000) == 0.45
    assert s.hops() == 12


def test_steps_take_spaces_but_refuse_empty_items():
    """Issue 14: "steps:0.4,,0.5" was taken as two steps; an empty item is a typo."""
    assert demand("steps:0.40, 0.50").values == (0.40, 0.50)
    with pytest.raises(DemandError, match="an empty period between commas"):
        demand("steps:0.40, 0.50,,")


def test_start_hops_hold_the_first_value_before_the_schedule_starts():
    s = demand("steps:0.40,0.50", step_hops=2, start_hops=3)
    assert periods(s, 9) == [0.40] * 3 + [0.40] * 2 + [0.50] * 4
    assert s.hops() == 3 + 2 * 2


def test_random_same_seed_same_values_other_seed_other_values():
    a, b = demand("random:0.38:0.57", seed=7), demand("random:0.38:0.57", seed=7)
    c = demand("random:0.38:0.57", seed=8)
    assert a.values == b.values
    assert a.values != c.values
    assert len(set(a.values) & set(c.values)) == 0


def test_random_values_are_in_range_and_held_for_random_hold_hops():
    hold, hops = 3, 60
    s = demand("random:0.38:0.57", hops=hops, random_hold=hold)
    assert s.hold == hold
    assert all(0.38 <= v < 0.57 for v in s.values)
    # Enough values for the run: ceil(60 / 3) + 1.
    assert len(s.values) == 21 and len(set(s.values)) == 21
    seq = periods(s, hops)
    for k in range(hops // hold):
        block = seq[k * hold:(k + 1) * hold]
        assert block == [s.values[k]] * hold
    assert seq[hold - 1] != seq[hold]  # a new value at each hold boundary


def test_random_with_start_hops_draws_for_the_hops_after_them():
    s = demand("random:0.38:0.57", hops=20, random_hold=2, start_hops=4)
    assert len(s.values) == 9  # ceil((20 - 4) / 2) + 1
    assert periods(s, 4) == [s.values[0]] * 4
    assert periods(s, 8)[4:] == [s.values[0]] * 2 + [s.values[1]] * 2


def test_csv_one_row_per_hop_last_kept(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text("hop,period_s\n0,0.40\n1,0.45\n2,0.50\n")
    s = demand(str(path), start_hops=2)
    assert s.values == (0.40, 0.45, 0.50) and s.hold == 1
    assert periods(s, 7) == [0.40, 0.40, 0.40, 0.45, 0.50, 0.50, 0.50]


def test_csv_suffix_is_case_insensitive(tmp_path):
    path = tmp_path / "D.CSV"
    path.write_text("period_s\n0.42\n")
    assert demand(str(path)).values == (0.42,)


# --- errors --------------------------------------------------------------------------------


def test_csv_bad_row_names_file_and_line(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text("period_s\n0.40\n0.45\nfast\n0.50\n")
    text = one_line_error(str(path))
    assert text == f"{path}:4: 'fast' is not a number of seconds"


def test_csv_out_of_range_row_names_file_and_line(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text("period_s\n0.40\n9\n")
    assert one_line_error(str(path)) == f"{path}:3: period 9 s is outside 0.05-5 s"


def test_csv_empty_cell_names_its_line(tmp_path):
    path = tmp_path / "d.csv"
    path.write_text("hop,period_s\n0,0.4\n1\n")  # a short row: no period_s cell
    assert one_line_error(str(path)) == f"{path}:3: '' is not a number of seconds"


@pytest.mark.parametrize("content", ["hop,period\n0,0.4\n", "0.40\n0.45\n", ""])
def test_csv_without_the_period_s_column(tmp_path, content):
    path = tmp_path / "d.csv"
    path.write_text(content)
    assert one_line_error(str(path)) == f"{path}: needs a header line with a 'period_s' column"


def test_csv_missing_file(tmp_path):
    path = tmp_path / "nope.csv"
    assert one_line_error(str(path)) == f"{path}: cannot read: No such file or directory"


def test_csv_that_is_a_directory(tmp_path):
    path = tmp_path / "dir.csv"
    path.mkdir()
    assert one_line_error(str(path)) == (
        f"{path}: not a regular file (a device, a FIFO or a folder); a demand CSV must be a "
        "regular file of at most 16,777,216 bytes")


def test_csv_too_large_is_refused_before_it_is_parsed(tmp_path):
    path = tmp_path / "big.csv"
    path.write_bytes(b"period_s\n" + b"0.45\n" * 4_000_000)
    assert "20,000,009 bytes, too large" in one_line_error(str(path))


@pytest.mark.parametrize(("spec", "expected"), [
    ("fast", "--demand 'fast': 'fast' is not a number of seconds"),
    ("", "--demand '': '' is not a number of seconds"),
    ("0.01", "--demand '0.01': period 0.01 s is outside 0.05-5 s"),
    ("6", "--demand '6': period 6 s is outside 0.05-5 s"),
    ("-0.4", "--demand '-0.4': period -0.4 s is outside 0.05-5 s"),
    ("nan", "--demand 'nan': period nan s is outside 0.05-5 s"),
    ("inf", "--demand 'inf': period inf s is outside 0.05-5 s"),
    ("steps:", "--demand 'steps:': give at least one period after 'steps:'"),
    ("steps:,,", "--demand 'steps:,,': give at least one period after 'steps:'"),
    ("steps:0.4,x", "--demand 'steps:0.4,x': 'x' is not a number of seconds"),
    ("steps:0.4,7", "--demand 'steps:0.4,7': period 7 s is outside 0.05-5 s"),
    ("random:0.4", "--demand 'random:0.4': write random:LOW:HIGH, e.g. random:0.38:0.57"),
    ("random:0.4:0.5:0.6", "write random:LOW:HIGH"),
    ("random:0.5:0.4", "--demand 'random:0.5:0.4': LOW 0.5 must be below HIGH 0.4"),
    ("random:0.5:0.5", "LOW 0.5 must be below HIGH 0.5"),
    ("random:a:0.5", "'a' is not a number of seconds"),
    ("random:0.01:0.5", "period 0.01 s is outside 0.05-5 s"),
])
def test_bad_specs_are_one_line(spec, expected):
    assert expected in one_line_error(spec)


# --- scenario events ------------------------------------------------------------------------


@pytest.mark.parametrize(("spec", "event"), [
    ("12:ground=soft", ScenarioEvent(12, "ground", "soft")),
    ("0:ground=hard", ScenarioEvent(0, "ground", "hard")),
    ("24:belt=0.37", ScenarioEvent(24, "belt", 0.37)),
    ("3:belt=-1.5", ScenarioEvent(3, "belt", -1.5)),
    ("3:belt=3", ScenarioEvent(3, "belt", 3.0)),
    ("007:belt=0", ScenarioEvent(7, "belt", 0.0)),
])
def test_parse_event_forms(spec, event):
    got = parse_event(spec)
    assert got == event
    assert type(got.value) is type(event.value)  # belt speeds are floats, grounds strings


@pytest.mark.parametrize(("spec", "expected"), [
    ("ground=soft", "--at 'ground=soft': write HOP:ground=soft or HOP:belt=0.37"),
    ("x:ground=soft", "write HOP:ground=soft or HOP:belt=0.37"),
    ("-1:ground=soft", "write HOP:ground=soft or HOP:belt=0.37"),
    ("1.5:ground=soft", "write HOP:ground=soft or HOP:belt=0.37"),
    ("12:ground=", "write HOP:ground=soft or HOP:belt=0.37"),
    ("12:ground", "write HOP:ground=soft or HOP:belt=0.37"),
    ("12:", "write HOP:ground=soft or HOP:belt=0.37"),
    ("12:ground=mud", "--at '12:ground=mud': ground must be 'hard' or 'soft'"),
    ("12:ground=Soft", "ground must be 'hard' or 'soft'"),
    ("12:belt=fast", "--at '12:belt=fast': belt speed 'fast' is not a number (m/s)"),
    ("12:belt=3.5", "--at '12:belt=3.5': belt speed must be within +/-3 m/s"),
    ("12:belt=-4", "belt speed must be within +/-3 m/s"),
    ("12:belt=nan", "belt speed must be within +/-3 m/s"),
    ("12:belt=inf", "belt speed must be within +/-3 m/s"),
    ("12:wind=3", "--at '12:wind=3': unknown key 'wind'; known: ground, belt"),
])
def test_parse_event_errors_are_one_line(spec, expected):
    with pytest.raises(DemandError) as info:
        parse_event(spec)
    text = str(info.value)
    assert "\n" not in text
    assert expected in text


def test_parse_event_with_a_non_ascii_digit_hop_is_a_demand_error():
    with pytest.raises(DemandError):
        parse_event("\u00b2:ground=soft")


def test_a_demand_csv_that_is_not_utf8_or_not_a_file_is_one_line(tmp_path):
    import os

    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"period_s\n\xff\xfe0.4\n")
    with pytest.raises(DemandError, match=r"bad.csv: not UTF-8 text \(byte 9\)"):
        parse_demand(str(bad), seed=1, hops=10, step_hops=6, random_hold=3, start_hops=4)
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)  # opening it would wait for a writer for ever
    with pytest.raises(DemandError, match=r"fifo\.csv: not a regular file"):
        parse_demand(str(fifo), seed=1, hops=10, step_hops=6, random_hold=3, start_hops=4)


def test_a_demand_csv_with_a_byte_order_mark_reads(tmp_path):
    """Issue 25, case 18: a CSV saved by a spreadsheet (UTF-8 with a BOM) was refused."""
    path = tmp_path / "excel.csv"
    path.write_bytes("period_s\r\n0.45\r\n0.5\r\n".encode("utf-8-sig"))
    assert demand(str(path)).values == (0.45, 0.5)
