"""A live view of a running rig: the log's channels served over the Foxglove WebSocket
protocol (``foxglove-sdk``), from the log writer's process.

The writer already has every record as the JSON message it writes to the file; it hands
the same bytes to :class:`LiveServer`, so a viewer gets the same channels and schemas as
the log. The control loop never sees a socket: it writes into the shared-memory ring as
always, and a slow or vanished viewer only costs the writer a non-blocking hand-off (the
SDK keeps a bounded backlog per client and drops its oldest messages when a client does
not keep up). Messages go out only on channels a client has subscribed to.
"""

from __future__ import annotations

import threading

from hopper_rt.mcaplog.errors import LogError

__all__ = ["DEFAULT_LIVE_HOST", "LiveServer", "parse_live_address"]

DEFAULT_LIVE_HOST = "127.0.0.1"
#: Messages buffered per client before the oldest are dropped (about 0.1 s of a run).
BACKLOG_MESSAGES = 1024


def parse_live_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); HOST defaults to 127.0.0.1 (this machine only).

    Raises
    ------
    LogError
        Not ``[HOST:]PORT`` with a port in 0..65535 (0: any free port).
    """
    host, sep, port_text = text.rpartition(":")
    host = host.strip("[]") if sep else DEFAULT_LIVE_HOST
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535 or (sep and not host):
        raise LogError(f"--live {text!r}: expected [HOST:]PORT with PORT 0-65535 "
                       "(e.g. 8765 or 0.0.0.0:8765)")
    return host, port


def live_url(host: str, port: int) -> str:
    """The address a viewer opens: ``ws://HOST:PORT``, an IPv6 host in brackets."""
    return f"ws://[{host}]:{port}" if ":" in host else f"ws://{host}:{port}"


class LiveServer:
    """A Foxglove WebSocket server with one channel per log topic.

    Parameters
    ----------
    host, port : str, int
        Where to listen (port 0: any free one; :attr:`port` says which).
    channels : sequence of (topic, schema name, schema bytes)
        The log's channels, JSON-encoded, JSON Schema.

    Raises
    ------
    LogError
        The server cannot start (port taken, bad address), one line.
    """

    def __init__(self, host: str, port: int, channels) -> None:
        import foxglove

        self._ctx = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name="hopper-rt", host=host, port=port, context=self._ctx,
                message_backlog_size=BACKLOG_MESSAGES)
        except Exception as err:  # the SDK raises its own error types
            raise LogError(f"--live {host}:{port}: cannot serve: {err}") from None
        self.host, self.port = host, self._server.port
        self._channels = [
            foxglove.Channel(topic, schema=foxglove.Schema(name=name, encoding="jsonschema",
                                                           data=schema),
                             message_encoding="json", context=self._ctx)
            for topic, name, schema in channels]

    def log(self, index: int, data: bytes, log_time_ns: int) -> None:
        """Message ``data`` (JSON bytes) on channel ``index`` at ``log_time_ns``; nothing
        when no client subscribed to it."""
        channel = self._channels[index]
        if channel.has_sinks():
            channel.log(data, log_time=log_time_ns)

    def close(self) -> None:
        """Stop serving, without waiting for slow clients to drain their backlog: the
        server stops in a daemon thread, and the writer's exit ends it at the latest
        (clients see the connection close)."""
        for channel in self._channels:
            channel.close()
        threading.Thread(target=self._server.stop, name="live-stop", daemon=True).start()
