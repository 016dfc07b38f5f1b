"""A minimal Foxglove WebSocket protocol client for the tests (``websockets``, sync API):
connect, read the advertised channels, subscribe, and collect decoded messages.

Protocol (foxglove.sdk.v1, formerly foxglove.websocket.v1): the server sends JSON text
frames ``serverInfo`` and ``advertise`` (``channels``: id, topic, encoding, schemaName,
schema); the client sends ``{"op": "subscribe", "subscriptions": [{"id", "channelId"}]}``;
each message then comes as a binary frame: opcode 0x01, u32 subscription id, u64 log time
(ns), the payload.
"""

from __future__ import annotations

import json
import struct
import time

from websockets.sync.client import connect

from hopper_rt.bench.slow_viewer import SUBPROTOCOLS  # one list: newer SDKs, then older

_MESSAGE_DATA = 0x01
_HEADER = struct.Struct("<BIQ")


class Client:
    def __init__(self, url: str, timeout_s: float = 10.0) -> None:
        self._connection = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout_s,
                                   close_timeout=1.0)  # a busy server may not answer
        self.ws = self._connection.__enter__()
        self.channels: dict[int, dict] = {}
        self.by_subscription: dict[int, dict] = {}
        self.messages: list[tuple[str, int, dict]] = []

    def read_advertised(self, topics: set[str], timeout_s: float = 10.0) -> None:
        """Read frames until every topic of ``topics`` was advertised."""
        deadline = time.monotonic() + timeout_s
        while not topics <= {c["topic"] for c in self.channels.values()}:
            self._handle(self.ws.recv(timeout=max(0.01, deadline - time.monotonic())))

    def subscribe(self, topics: set[str]) -> None:
        subs = []
        for i, channel in enumerate(c for c in self.channels.values() if c["topic"] in topics):
            self.by_subscription[i + 1] = channel
            subs.append({"id": i + 1, "channelId": channel["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def collect(self, until, timeout_s: float = 30.0) -> None:
        """Read frames until ``until(self)`` is true (or the safety timeout: a test then
        fails on what it got, not on time)."""
        deadline = time.monotonic() + timeout_s
        while not until(self) and time.monotonic() < deadline:
            try:
                self._handle(self.ws.recv(timeout=0.5))
            except TimeoutError:
                continue

    def _handle(self, frame) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == "advertise":
                for channel in msg["channels"]:
                    self.channels[channel["id"]] = channel
            return
        if frame[0] != _MESSAGE_DATA:
            return
        _, sub, log_time = _HEADER.unpack_from(frame)
        channel = self.by_subscription[sub]
        self.messages.append((channel["topic"], log_time,
                              json.loads(bytes(frame[_HEADER.size:]))))

    def close(self) -> None:
        self._connection.__exit__(None, None, None)
