"""A log is untrusted input: its chunks are decompressed within a bound (issue 12, case 9).

Before, ``mcap``'s reader handed a zstd frame to ``zstandard.decompress``, which allocates
what the frame declares: an 18 kB file drove ``log recover`` to 860 MB. The bomb files
here are built by hand: a chunk whose frame holds megabytes of zeros, declared either
honestly (over the bound) or as a few bytes (a lie).
"""

from __future__ import annotations

import subprocess
import sys
import zlib

import pytest
import zstandard
from click.testing import CliRunner
from mcap.data_stream import RecordBuilder
from mcap.records import Channel, Chunk, Header, Message, Schema
from mcap.writer import CompressionType, Writer

from hopper_rt.cli import cli
from hopper_rt.mcaplog import chunks, log_info, read_messages
from hopper_rt.mcaplog.errors import LogError
from hopper_rt.mcaplog.scan import MAGIC

ZEROS = 8 << 20  # what the bomb's frame decompresses to, bytes


def _records_bytes(records) -> bytes:
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return builder.end()


def _bomb(path, *, declared: int | None) -> None:
    """A file cut short after one chunk: a message of ZEROS zero bytes, zstd-compressed to a
    few kB, its chunk declaring ``declared`` bytes uncompressed (None: the truth)."""
    inner = _records_bytes([
        Schema(id=1, name="x", encoding="jsonschema", data=b"{}"),
        Channel(id=1, schema_id=1, topic="/x", message_encoding="json", metadata={}),
        Message(channel_id=1, sequence=0, log_time=1, publish_time=1, data=bytes(ZEROS)),
    ])
    frame = zstandard.ZstdCompressor().compress(inner)
    chunk = Chunk(compression="zstd", data=frame, message_start_time=1, message_end_time=1,
                  uncompressed_size=len(inner) if declared is None else declared,
                  uncompressed_crc=zlib.crc32(inner))
    head = _records_bytes([Header(profile="", library="test")])
    path.write_bytes(MAGIC + head + _records_bytes([chunk]))


@pytest.fixture
def small_bound(monkeypatch):
    monkeypatch.setattr(chunks, "MAX_CHUNK_BYTES", 1 << 20)


def test_a_chunk_over_the_bound_is_refused_in_one_line(tmp_path, small_bound):
    path = tmp_path / "bomb.mcap"
    _bomb(path, declared=None)
    assert path.stat().st_size < 20_000
    info = log_info(path)
    assert not info.complete
    assert "declares" in info.problem and f"more than the {1 << 20} bytes" in info.problem
    assert "\n" not in info.problem


def test_a_chunk_that_lies_about_its_size_is_refused_without_decompressing_it(tmp_path):
    """The frame holds 8 MiB; the chunk says 100 bytes: at most 101 are decompressed."""
    path = tmp_path / "liar.mcap"
    _bomb(path, declared=100)
    info = log_info(path)
    assert "decompresses to 101+ bytes, not the 100 it declares" in info.problem


def test_log_recover_of_a_bomb_stays_small(tmp_path):
    """``hopper-rt log recover`` on a file whose one chunk expands to 200 MiB: one line
    about the chunk, and the process's peak memory stays far below what the chunk holds
    (its own process, so the peak is this command's)."""
    path = tmp_path / "bomb.mcap"
    inner = _records_bytes([Message(channel_id=1, sequence=0, log_time=1, publish_time=1,
                                    data=bytes(200 << 20))])
    chunk = Chunk(compression="zstd", data=zstandard.ZstdCompressor().compress(inner),
                  message_start_time=1, message_end_time=1, uncompressed_size=len(inner),
                  uncompressed_crc=zlib.crc32(inner))
    path.write_bytes(MAGIC + _records_bytes([Header(profile="", library="t"), chunk]))
    del inner
    # VmHWM, not ru_maxrss: a forked child's ru_maxrss starts at its parent's (pytest's).
    code = ("import sys\n"
            "from hopper_rt.cli import cli\n"
            "try:\n"
            "    cli.main(sys.argv[1:], standalone_mode=False)\n"
            "finally:\n"
            "    hwm = [x for x in open('/proc/self/status') if x.startswith('VmHWM')][0]\n"
            "    print('peak_mb', int(hwm.split()[1]) // 1024)\n")
    out = subprocess.run([sys.executable, "-c", code, "log", "recover", str(path), "-o",
                          str(tmp_path / "out.mcap")], capture_output=True, text=True,
                         timeout=120)
    peak = int(out.stdout.split("peak_mb")[-1])
    assert peak < 150, out.stdout  # the chunk alone would be 200 MiB
    assert "more than the" in out.stdout + out.stderr


def _indexed_log(path, payload_bytes: int) -> None:
    with open(path, "wb") as fh:
        writer = Writer(fh, compression=CompressionType.ZSTD, chunk_size=payload_bytes * 4)
        writer.start(profile="", library="test")
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channel = writer.register_channel("/x", "json", schema)
        writer.add_message(channel, log_time=1,
                           data=b'{"a": "' + b"a" * payload_bytes + b'"}', publish_time=1)
        writer.finish()


def test_a_complete_log_is_read_through_the_bound_too(tmp_path, small_bound):
    """The indexed path (a complete file) decompresses with the same bound."""
    path = tmp_path / "big.mcap"
    _indexed_log(path, 2 << 20)
    assert log_info(path).complete
    with pytest.raises(LogError, match=r"the chunk at byte \d+ declares \d+ bytes"):
        list(read_messages(path))


def test_a_complete_log_within_the_bound_reads_every_message(tmp_path):
    path = tmp_path / "ok.mcap"
    _indexed_log(path, 1000)
    ((topic, _time, value),) = list(read_messages(path))
    assert topic == "/x" and value == {"a": "a" * 1000}


def test_recover_cli_names_the_chunk(tmp_path, small_bound):
    path = tmp_path / "bomb.mcap"
    _bomb(path, declared=None)
    result = CliRunner().invoke(cli, ["log", "recover", str(path), "-o",
                                      str(tmp_path / "out.mcap")])
    assert "Traceback" not in result.output
    assert "declares" in result.output
