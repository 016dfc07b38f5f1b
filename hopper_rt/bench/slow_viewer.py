"""A slow live viewer for ``hopper-rt bench loop``: connects to ``run --live``, subscribes
to every channel, then reads one frame every ``READ_EVERY_S`` (a viewer on a slow network
or a busy laptop), so the server's per-client backlog fills and drops. Run as
``python -m hopper_rt.bench.slow_viewer ws://HOST:PORT [--vanish]``; needs ``websockets``
(a test extra). Prints the frames it read when the server closes the connection;
``--vanish`` exits at once after subscribing, without closing (a viewer that crashed).
"""

from __future__ import annotations

import json
import os
import sys
import time

READ_EVERY_S = 0.01
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def main(url: str, vanish: bool = False) -> int:
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    frames = 0
    with connect(url, subprotocols=SUBPROTOCOLS, open_timeout=30) as ws:
        channels: list[int] = []
        deadline = time.monotonic() + 30
        while not channels and time.monotonic() < deadline:
            msg = ws.recv(timeout=30)
            if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
                channels = [c["id"] for c in json.loads(msg)["channels"]]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i + 1, "channelId": c} for i, c in enumerate(channels)]}))
        if vanish:
            ws.recv(timeout=30)  # the subscription took effect: a message came
            print(1, flush=True)
            os._exit(0)
        try:
            while True:
                ws.recv()
                frames += 1
                time.sleep(READ_EVERY_S)
        except ConnectionClosed:
            pass
    print(frames)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], "--vanish" in sys.argv[2:]))
