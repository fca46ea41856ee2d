"""A Foxglove WebSocket server for a run's topics (`fluidfish watch --foxglove PORT`,
`fluidfish replay BAG --foxglove PORT`), from foxglove-sdk, so that the Foxglove app connects
to a live run or a replay without foxglove_bridge.

Each ROS topic becomes a channel of the same name that carries the message's own CDR bytes with
its ros2msg schema (the full definition, as rosbag2's MCAP files carry it): what foxglove_bridge
sends. So the Foxglove app decodes the messages itself, and the project's layout
(`evolution_node/config/foxglove_layout.json`: the best fish's boxes in 3D from
`/best/markers`, its joint angles, the drag on its boxes and the fitness per generation) works
unchanged on a live run, a replay and a bag opened from disk.

Topics that ROS keeps for late joiners (`/generation_stats`: every generation, `/best_genome`:
the last) are kept here too, as many as the evolution node keeps: a client that subscribes to
one gets what is kept first, as a transient-local ROS subscriber does. Other clients already
subscribed then see those messages once more (the server sends a channel's messages to every
subscriber).
"""

from __future__ import annotations

import collections
import threading
import time
from pathlib import Path

from evolution_node import recorder
from evolution_node.recorder import STREAM_QOS, TOPIC_QOS, TOPIC_TYPES

__all__ = ["FOXGLOVE_TOPICS", "FoxgloveError", "FoxgloveServer", "LAYOUT", "topic_qos"]

#: The topics `fluidfish watch --foxglove` serves (under the run's namespace) and their types:
#: what the bag records (evolution_node/recorder.py), the best fish's streams under /best/.
FOXGLOVE_TOPICS = {
    (t if t.startswith("/") else "/best/" + t): typename
    for t, typename in TOPIC_TYPES.items()
    if t != "/clock"
}

#: The layout of the Foxglove app for these topics: the evolution node's package data
#: (evolution_node/config/, installed to share/evolution_node/config/).
LAYOUT = Path(recorder.__file__).resolve().parent / "config" / "foxglove_layout.json"


def topic_qos(topic: str) -> tuple[int, str]:
    """(history depth, durability) a topic is offered with live and in the bag."""
    for name, qos in TOPIC_QOS.items():
        if topic == name or topic.endswith(name):
            return qos
    return STREAM_QOS


class FoxgloveError(ValueError):
    """A Foxglove server that cannot start (no foxglove-sdk, a port taken): one line."""


class FoxgloveServer:
    """Serves `topics` ({ROS topic: ROS type name, e.g. 'sensor_msgs/msg/JointState'}) on
    ws://host:port (port 0: any free port, see `port`). `log(topic, data, t_ns)` sends a
    message's CDR bytes to every client subscribed to that topic."""

    def __init__(
        self, port: int, topics: dict[str, str], host: str = "127.0.0.1", name: str = "fluidfish"
    ) -> None:
        if not 0 <= port <= 65535:
            raise FoxgloveError(f"--foxglove {port}: a port is 0-65535 (0: any free port)")
        try:
            import foxglove
        except ImportError:
            raise FoxgloveError(
                "--foxglove needs foxglove-sdk (`make setup` installs it; or pip install "
                "foxglove-sdk==0.30.3)"
            ) from None
        from rosbags.typesys.base import TypesysError

        from fluid_sim_node import streams

        store = streams.typestore()
        self._context = foxglove.Context()
        self._lock = threading.Lock()
        self._channels = {}
        self._kept: dict[str, collections.deque] = {}
        for topic, typename in sorted(topics.items()):
            try:
                text, _ = store.generate_msgdef(typename, ros_version=2)
            except TypesysError:  # a type the project does not know: not served
                continue
            schema = foxglove.Schema(name=typename, encoding="ros2msg", data=text.encode())
            self._channels[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding="cdr", context=self._context
            )
            depth, durability = topic_qos(topic)
            if durability == "transient_local":
                self._kept[topic] = collections.deque(maxlen=depth)
        server = self

        class _Listener(foxglove.ServerListener):
            def on_subscribe(self, client, channel) -> None:
                server._resend(channel.topic)

        try:
            self._server = foxglove.start_server(
                name=name,
                host=host,
                port=port,
                context=self._context,
                server_listener=_Listener(),
            )
        except RuntimeError as exc:
            reason = str(exc).removeprefix("FoxgloveError: ")
            raise FoxgloveError(f"--foxglove {port}: cannot serve on {host}: {reason}") from None
        self.host = host
        self.last_logged = time.monotonic()  # when a message was last sent (or the start)

    @property
    def port(self) -> int:
        return self._server.port

    @property
    def topics(self) -> list[str]:
        return list(self._channels)

    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def log(self, topic: str, data: bytes, t_ns: int | None = None) -> None:
        """Send one message (its CDR bytes) on `topic`, at log time t_ns (default: now)."""
        channel = self._channels.get(topic)
        if channel is None:
            return
        data = bytes(data)
        self.last_logged = time.monotonic()
        kept = self._kept.get(topic)
        with self._lock:
            if kept is not None:
                kept.append((data, t_ns))
            channel.log(data, log_time=t_ns)

    def _resend(self, topic: str) -> None:
        kept = self._kept.get(topic)
        if not kept:
            return
        with self._lock:
            channel = self._channels[topic]
            for data, t_ns in list(kept):
                channel.log(data, log_time=t_ns)

    def close(self) -> None:
        self._server.stop()

    def __enter__(self) -> "FoxgloveServer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
