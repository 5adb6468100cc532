"""A Foxglove WebSocket client for the live-view tests and benchmark: a plain
``websockets`` client speaking the protocol (advertise, subscribe, binary message data)."""

from __future__ import annotations

import json
import struct
import time
from contextlib import ExitStack
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

MESSAGE_DATA = 0x01
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
"""The SDK's server speaks the first (Foxglove's app offers both); the wire format is the
same."""


class Viewer:
    """A Foxglove client: reads the channels the server advertises, subscribes to
    ``topics``, and collects ``(topic, log_time, payload)`` for every message."""

    def __init__(self, url: str, topics: tuple[str, ...]) -> None:
        self._stack = ExitStack()
        self.ws: ClientConnection = self._stack.enter_context(
            connect(url, subprotocols=SUBPROTOCOLS, open_timeout=10, close_timeout=1))  # type: ignore[arg-type]
        channels: dict[str, int] = {}
        while not set(topics) <= set(channels):
            message = json.loads(self.ws.recv(timeout=10))
            if message["op"] == "advertise":
                channels.update({c["topic"]: c["id"] for c in message["channels"]})
        self.topic_of = {i: topic for i, topic in enumerate(topics)}
        subscriptions = [{"id": i, "channelId": channels[t]} for i, t in self.topic_of.items()]
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
        self.received: list[tuple[str, int, bytes]] = []

    def read_until_closed(self, timeout_s: float = 120) -> None:
        deadline = time.monotonic() + timeout_s
        try:
            while time.monotonic() < deadline:
                data = self.ws.recv(timeout=deadline - time.monotonic())
                if isinstance(data, bytes) and data[0] == MESSAGE_DATA:
                    sub, log_time = struct.unpack_from("<IQ", data, 1)
                    self.received.append((self.topic_of[sub], log_time, data[13:]))
        except (ConnectionClosed, TimeoutError):
            return

    def close(self) -> None:
        self._stack.close()

    def payloads(self, topic: str) -> list[dict[str, Any]]:
        return [json.loads(p) for t, _, p in self.received if t == topic]
