"""The live view (issue 13, (5)): ``run --live`` serves the log's channels over the
Foxglove WebSocket protocol from the writer process; a real WebSocket client connects,
subscribes, and every message it gets validates against the schema the server advertised
(and follows the viewers' rules). No assertion depends on timing: the client reads until
it has what it needs, a generous timeout only stops a broken test."""

from __future__ import annotations

import json
import queue
import threading

import jsonschema
import pytest
from foxglove_client import Client
from viewer_rules import check_schema

from hopper_rt.config import load_config
from hopper_rt.mcaplog import LogError, LogWriter, log_info, run_topics
from hopper_rt.mcaplog.live import parse_live_address
from hopper_rt.records import EventRecord
from hopper_rt.run import RunOptions, execute


def _validate(client: Client) -> None:
    schemas = {c["topic"]: json.loads(c["schema"]) for c in client.channels.values()}
    for topic, schema in schemas.items():
        check_schema(schema, topic)
    for topic, _, message in client.messages:
        jsonschema.validate(message, schemas[topic])


def test_a_writer_serves_its_channels_live(tmp_path):
    """LogWriter(live=...) on a free port: the same channels and schemas as the file."""
    writer = LogWriter(tmp_path / "live.mcap", {}, run_topics(), wait_when_full=True,
                       live=("127.0.0.1", 0))
    writer.start()
    try:
        client = Client(f"ws://127.0.0.1:{writer.live_port}")
        client.read_advertised({"/events", "/state"})
        assert {c["topic"] for c in client.channels.values()} == {
            t.name for t in run_topics() if not t.internal}
        client.subscribe({"/events"})
        i = 0

        def enough(c: Client) -> bool:
            nonlocal i  # keep logging until the subscription has taken effect
            writer.log("/events", i * 1_000_000, EventRecord(i * 1e-3, "info", f"event {i}"))
            i += 1
            return len(c.messages) >= 20

        client.collect(enough)
        client.close()
    finally:
        writer.close()
    assert len(client.messages) >= 20
    topic, t_ns, first = client.messages[0]
    assert topic == "/events" and first["name"] == "info"
    assert first["message"] == f"event {t_ns // 1_000_000}"  # the log time is the record's
    _validate(client)
    assert log_info(tmp_path / "live.mcap").topics["/events"] == i  # the file has them all


def test_run_live_end_to_end(tmp_path):
    """`run --live` (execute with live): a client subscribes to /state, /hop and /events of
    a lockstep sim run and gets messages of all three, valid against their schemas. The
    run is in this (main) thread, for its signal handlers; the client in another."""
    urls: queue.Queue[str] = queue.Queue()
    clients: list[Client] = []
    finished = threading.Event()
    want = {"/state", "/hop", "/events"}

    def watch() -> None:
        client = Client(urls.get(timeout=60))
        clients.append(client)
        client.read_advertised(want)
        client.subscribe(want)
        client.collect(lambda c: {t for t, _, _ in c.messages} == want or finished.is_set())
        client.close()

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    summary = execute(load_config(), RunOptions(
        driver="sim", fast=True, hops=40, demand="0.47", print_hops=False,
        log_path=tmp_path / "r.mcap", live=("127.0.0.1", 0),
        say=lambda text: urls.put(text.split()[2])))
    finished.set()
    thread.join(60)
    assert summary.exit_code == 0
    (client,) = clients
    assert {t for t, _, _ in client.messages} == want
    _validate(client)


@pytest.mark.parametrize("mode", ["slow", "vanish"])
def test_a_slow_or_vanished_viewer_does_not_disturb_the_run(tmp_path, mode):
    """A viewer in another process that reads a frame every 10 ms (the server's backlog
    fills and drops), or that dies right after subscribing: the run ends normally with a
    complete log."""
    import subprocess
    import sys

    viewers: list[subprocess.Popen] = []

    def attach(text: str) -> None:
        extra = ["--vanish"] if mode == "vanish" else []
        viewers.append(subprocess.Popen(
            [sys.executable, "-m", "hopper_rt.bench.slow_viewer", text.split()[2], *extra],
            stdout=subprocess.PIPE, text=True))

    summary = execute(load_config(), RunOptions(
        driver="sim", fast=True, hops=30, demand="0.47", print_hops=False,
        log_path=tmp_path / "r.mcap", live=("127.0.0.1", 0), say=attach))
    (viewer,) = viewers
    if mode == "slow":  # it would go on reading what the kernel buffered for a while
        viewer.kill()
    out, _ = viewer.communicate(timeout=60)
    assert summary.exit_code == 0 and summary.hops == 30
    assert log_info(tmp_path / "r.mcap").complete
    if mode == "vanish":
        assert out.split() == ["1"]  # it had its subscription served before it died


@pytest.mark.parametrize(("text", "want"), [
    ("8765", ("127.0.0.1", 8765)), ("0.0.0.0:9000", ("0.0.0.0", 9000)),
    ("[::1]:0", ("::1", 0)),
])
def test_live_addresses(text, want):
    assert parse_live_address(text) == want


@pytest.mark.parametrize("text", ["x", "70000", ":80", "host:", "-1"])
def test_a_bad_live_address_is_one_line(text):
    with pytest.raises(LogError, match=r"expected \[HOST:\]PORT"):
        parse_live_address(text)


@pytest.mark.parametrize("host, url", [("127.0.0.1", "ws://127.0.0.1:8765"),
                                       ("::1", "ws://[::1]:8765"),
                                       ("fe80::1", "ws://[fe80::1]:8765")])
def test_the_live_address_printed_is_one_a_viewer_opens(host, url):
    """Issue 25, case 18: `--live [::1]:0` printed ws://::1:PORT (no brackets)."""
    from hopper_rt.mcaplog.live import live_url, parse_live_address

    assert parse_live_address(f"[{host}]:8765" if ":" in host else f"{host}:8765") == (
        host, 8765)
    assert live_url(host, 8765) == url
