"""A client of the Foxglove WebSocket protocol for the tests, written from the protocol's
specification (github.com/foxglove/ws-protocol, subprotocol `foxglove.sdk.v1`) over the
`websockets` library, not from foxglove-sdk: what the Foxglove app does when it connects.

It reads the server's `serverInfo` and `advertise` (JSON text frames), subscribes to the topics
asked for, and collects the binary `messageData` frames (opcode 0x01, then the subscription id
as uint32 and the log time as uint64, little-endian, then the message's bytes) until the server
closes the connection or the time is up.
"""

from __future__ import annotations

import json
import struct
import threading
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01


class FoxgloveClient:
    """Connects to `url`, subscribes to `topics` (all advertised ones if None) and collects
    (topic, log time ns, payload bytes) in `messages` on a thread until closed or `seconds`."""

    def __init__(self, url: str, topics=None, seconds: float = 120.0) -> None:
        self._connection = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10)
        self.ws = self._connection.__enter__()
        assert self.ws.subprotocol == SUBPROTOCOL
        self.server_info = json.loads(self.ws.recv(timeout=10))
        assert self.server_info["op"] == "serverInfo", self.server_info
        self.channels: dict[str, dict] = {}
        while True:  # advertise (one or more) before anything else arrives
            frame = json.loads(self.ws.recv(timeout=10))
            if frame["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in frame["channels"]})
                break
        self.subscribed = sorted(self.channels) if topics is None else list(topics)
        self.ws.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [
                        {"id": i, "channelId": self.channels[t]["id"]}
                        for i, t in enumerate(self.subscribed)
                    ],
                }
            )
        )
        self.messages: list[tuple[str, int, bytes]] = []
        self.texts: list[dict] = []
        self.closed = threading.Event()
        self._end = time.monotonic() + seconds
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        try:
            while time.monotonic() < self._end:
                try:
                    frame = self.ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    self.texts.append(json.loads(frame))
                    continue
                assert frame[0] == MESSAGE_DATA, frame[:1]
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                self.messages.append((self.subscribed[sub], log_time, bytes(frame[13:])))
        except ConnectionClosed:
            pass
        finally:
            self.closed.set()

    def of(self, topic: str) -> list[bytes]:
        return [data for t, _, data in self.messages if t == topic]

    def wait_closed(self, timeout: float) -> bool:
        return self.closed.wait(timeout)

    def close(self) -> None:
        self._end = 0.0
        self._connection.__exit__(None, None, None)
        self._thread.join(5)
