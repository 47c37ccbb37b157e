"""A Foxglove WebSocket client (protocol ``foxglove.sdk.v1``), for the live view's tests and its
benchmark: connect, read the advertisements, subscribe to every channel, collect the messages.

    python tests/live_client.py ws://127.0.0.1:8765 SECONDS   # prints {topic: count} as JSON
"""

from __future__ import annotations

import json
import struct
import sys
import time
from dataclasses import dataclass, field
from typing import Any

SUBPROTOCOL = "foxglove.sdk.v1"


@dataclass
class Received:
    channels: dict[int, dict[str, Any]] = field(default_factory=dict)  # id -> advertised channel
    server_info: dict[str, Any] | None = None
    #: (topic, log time in ns, payload, wall time of arrival in s)
    messages: list[tuple[str, int, bytes, float]] = field(default_factory=list)

    def on(self, topic: str) -> list[tuple[int, bytes, float]]:
        return [(t, p, w) for top, t, p, w in self.messages if top == topic]

    def channel(self, topic: str) -> dict[str, Any]:
        return next(c for c in self.channels.values() if c["topic"] == topic)


def collect(url: str, seconds: float, *, until_topics: int = 0, open_timeout: float = 10.0) -> Received:
    """Messages of every channel for ``seconds`` after connecting (subscribing to channels as they
    are advertised); stops early when the server closes."""
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    out = Received()
    subscribed: set[int] = set()
    with connect(url, subprotocols=[SUBPROTOCOL], open_timeout=open_timeout, max_size=None) as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data = ws.recv(timeout=max(0.01, min(0.2, end - time.monotonic())))
            except TimeoutError:
                continue
            except ConnectionClosed:
                break
            if isinstance(data, str):
                msg = json.loads(data)
                if msg.get("op") == "serverInfo":
                    out.server_info = msg
                elif msg.get("op") == "advertise":
                    new = [c for c in msg["channels"] if c["id"] not in subscribed]
                    for c in new:
                        out.channels[c["id"]] = c
                        subscribed.add(c["id"])
                    if new:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": c["id"], "channelId": c["id"]} for c in new]}))
            elif data[:1] == b"\x01":  # MessageData: opcode, subscription id (u32), log time (u64)
                _, sub, log_time = struct.unpack_from("<BIQ", data)
                out.messages.append((out.channels[sub]["topic"], log_time, bytes(data[13:]), time.time()))
    return out


if __name__ == "__main__":
    got = collect(sys.argv[1], float(sys.argv[2]))
    counts: dict[str, int] = {}
    for topic, *_ in got.messages:
        counts[topic] = counts.get(topic, 0) + 1
    print(json.dumps(counts))
