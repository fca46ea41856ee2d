"""The inspection client (`fluidfish node|topic|param ...`): one hidden rclpy node that reads the
graph, subscribes and calls the parameter services, printing what the `ros2` verbs print.

Its node is named `_fluidfish_probe_<pid>` (a leading underscore: hidden, as ros2cli's daemon
is), it discovers the graph for `spin_time` seconds before it answers (ros2cli's
`--spin-time`), and it never publishes or declares anything of its own.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from collections import deque

import rclpy
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
from rclpy.action.graph import (
    get_action_client_names_and_types_by_node,
    get_action_server_names_and_types_by_node,
)
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import get_parameter_value, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from . import TYPE_NAMES, describe_value, message_class, message_to_yaml

__all__ = ["Probe", "ProbeError"]

#: s of one spin of the probe's executor while it waits or watches, and of a short one while
#: it counts messages; s its executor is given to shut down
SPIN_S, SPIN_SHORT_S, SHUTDOWN_S = 0.1, 0.05, 1.0


class ProbeError(ValueError):
    """What the user asked for is not there (a node, a topic, a parameter): one line."""


def _hidden(name: str) -> bool:
    return any(part.startswith("_") for part in name.split("/") if part)


def _full(name: str) -> str:
    return name if name.startswith("/") else "/" + name


class Probe:
    """A hidden node in a context of its own, spun for `spin_time` s to discover the graph."""

    def __init__(self, spin_time: float = 2.0, timeout: float = 10.0, err=None) -> None:
        from rclpy.signals import SignalHandlerOptions

        # s a verb waits for the node, topic or service it names (as ros2's clients wait),
        # saying once on `err` that it waits.
        self.timeout, self._err = timeout, err if err is not None else sys.stderr

        self.context = rclpy.Context()
        # Ctrl-C stays Python's KeyboardInterrupt (the end of echo and hz), not rclpy's
        # shutdown of the context under a spin.
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(
            f"_fluidfish_probe_{os.getpid()}",
            context=self.context,
            start_parameter_services=False,
            enable_rosout=False,
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.settle(spin_time)

    def _spin_once(self, timeout: float) -> None:
        """One spin of the executor. A message rclpy cannot turn into its Python object (its
        take raises; seen once, under load, for a GenerationStats) is skipped with one line on
        `err`, the first time, instead of ending the verb: the next message comes as usual."""
        try:
            self.executor.spin_once(timeout_sec=timeout)
        except RuntimeError as exc:
            if "convert" not in str(exc):
                raise
            if not getattr(self, "_said_skipped", False):
                self._said_skipped = True
                print(
                    f"fluidfish: a message could not be read and was skipped (rclpy: {exc})",
                    file=self._err,
                    flush=True,
                )

    def _view(self) -> tuple:
        n = self.node
        return (
            tuple(sorted(n.get_node_names_and_namespaces())),
            tuple(sorted(t for t, _ in n.get_topic_names_and_types())),
        )

    def settle(self, spin_time: float) -> None:
        """Discover for `spin_time` s, then on while the graph still changes (another node's
        topics arrive after its name; on a loaded machine seconds after), up to 4 x spin_time."""
        start = time.monotonic()
        self.spin(spin_time)
        last, changed = self._view(), time.monotonic()
        while time.monotonic() - start < 4 * spin_time and time.monotonic() - changed < 1.0:
            self.spin(0.1)
            now = self._view()
            if now != last:
                last, changed = now, time.monotonic()

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=SHUTDOWN_S)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "Probe":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # --- nodes ------------------------------------------------------------------------------
    def nodes(self, include_hidden: bool = False) -> list[str]:
        names = {
            (ns.rstrip("/") + "/" + n)
            for n, ns in self.node.get_node_names_and_namespaces()
            if include_hidden or not n.startswith("_")
        }
        return sorted(names)

    def _waiting(self, what: str) -> None:
        print(f"waiting for {what} (up to --timeout {self.timeout:g} s) ...", file=self._err)
        self._err.flush()

    def _split(self, full: str, wait: float | None = None) -> tuple[str, str]:
        full = _full(full)
        end = time.monotonic() + (self.timeout if wait is None else wait)
        if full not in self.nodes(include_hidden=True):
            self._waiting(f"node {full}")
        while full not in self.nodes(include_hidden=True) and time.monotonic() < end:
            self.spin(0.1)
        if full not in self.nodes(include_hidden=True):
            raise ProbeError(
                f"node {full} is not in the graph after {self.timeout:g} s (nodes: "
                f"{', '.join(self.nodes()) or 'none'}); a longer --timeout waits longer"
            )
        ns, _, name = full.rpartition("/")
        return name, ns or "/"

    def node_info(self, full: str, include_hidden: bool = False) -> str:
        """`ros2 node info`'s text."""
        name, ns = self._split(full)
        n = self.node

        def block(title: str, pairs) -> list[str]:
            rows = [
                f"    {topic}: {', '.join(types)}"
                for topic, types in sorted(pairs)
                if include_hidden or not _hidden(topic)
            ]
            return [f"  {title}:"] + rows

        lines = [_full(full)]
        lines += block("Subscribers", n.get_subscriber_names_and_types_by_node(name, ns))
        lines += block("Publishers", n.get_publisher_names_and_types_by_node(name, ns))
        lines += block("Service Servers", n.get_service_names_and_types_by_node(name, ns))
        lines += block("Service Clients", n.get_client_names_and_types_by_node(name, ns))
        lines += block("Action Servers", get_action_server_names_and_types_by_node(n, name, ns))
        lines += block("Action Clients", get_action_client_names_and_types_by_node(n, name, ns))
        return "\n".join(lines)

    # --- topics -----------------------------------------------------------------------------
    def _others(self, topic: str) -> bool:
        """Whether a node other than this probe has an endpoint on `topic`."""
        n = self.node
        ends = n.get_publishers_info_by_topic(topic) + n.get_subscriptions_info_by_topic(topic)
        return any(e.node_name != n.get_name() for e in ends)

    def topics(self, include_hidden: bool = False) -> list[tuple[str, list[str]]]:
        return sorted(
            (t, types)
            for t, types in self.node.get_topic_names_and_types()
            if (include_hidden or not _hidden(t)) and self._others(t)
        )

    def topic_type(self, topic: str, wait: float | None = None) -> str:
        topic = _full(topic)
        wait = self.timeout if wait is None else wait
        end, said = time.monotonic() + wait, False
        while True:
            types = dict(self.topics(include_hidden=True)).get(topic)
            if types:
                return types[0]
            if time.monotonic() >= end:
                raise ProbeError(
                    f"topic {topic} is not in the graph after {wait:g} s (topics: "
                    f"{', '.join(t for t, _ in self.topics()) or 'none'}); a longer --timeout "
                    "waits longer"
                )
            if not said:
                self._waiting(f"topic {topic}")
                said = True
            self.spin(0.1)

    def topic_info(self, topic: str, verbose: bool = False) -> str:
        """`ros2 topic info [-v]`'s text."""
        topic = _full(topic)
        kind = self.topic_type(topic)
        # An endpoint is discovered before the node that owns it ("_NODE_NAME_UNKNOWN_" until
        # its participant's node names arrive): wait for the names, up to --timeout.
        end = time.monotonic() + self.timeout
        while True:
            pubs = self.node.get_publishers_info_by_topic(topic)
            subs = [
                s
                for s in self.node.get_subscriptions_info_by_topic(topic)
                if not s.node_name.startswith("_fluidfish_probe_")
            ]
            unknown = any(e.node_name == "_NODE_NAME_UNKNOWN_" for e in pubs + subs)
            if not unknown or time.monotonic() > end:
                break
            self.spin(0.1)
        lines = [f"Type: {kind}", ""] if verbose else [f"Type: {kind}"]
        for title, infos in (("Publisher", pubs), ("Subscription", subs)):
            lines.append(f"{title} count: {len(infos)}")
            if not verbose:
                continue
            lines.append("")
            for i in infos:
                q = i.qos_profile
                lines += [
                    f"Node name: {i.node_name}",
                    f"Node namespace: {i.node_namespace}",
                    f"Topic type: {i.topic_type}",
                    f"Endpoint type: {i.endpoint_type.name}",
                    f"GID: {'.'.join(f'{b:02x}' for b in i.endpoint_gid)}",
                    "QoS profile:",
                    f"  Reliability: {q.reliability.name}",
                    f"  History (Depth): {q.history.name} ({q.depth})",
                    f"  Durability: {q.durability.name}",
                    "",
                ]
        return "\n".join(lines).rstrip("\n")

    def _adapted_qos(self, topic: str, depth, durability, reliability) -> QoSProfile:
        """The subscription echo and hz make: each policy given, else adapted to the
        publishers' as `ros2 topic echo` does (transient-local and reliable when every
        publisher offers it), with a depth that holds every stored message of a
        transient-local publisher (1000) unless given."""
        pubs = self.node.get_publishers_info_by_topic(topic)
        if durability is None:
            durability = (
                "transient_local"
                if pubs
                and all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in pubs)
                else "volatile"
            )
        if reliability is None:
            reliability = (
                "reliable"
                if pubs
                and all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in pubs)
                else "best_effort"
            )
        if depth is None:
            depth = 1000 if durability == "transient_local" else 10
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=depth,
            durability=(
                DurabilityPolicy.TRANSIENT_LOCAL
                if durability == "transient_local"
                else DurabilityPolicy.VOLATILE
            ),
            reliability=(
                ReliabilityPolicy.RELIABLE
                if reliability == "reliable"
                else ReliabilityPolicy.BEST_EFFORT
            ),
        )

    def echo(
        self,
        topic: str,
        depth=None,
        durability=None,
        reliability=None,
        once: bool = False,
        field: str | None = None,
        wait: float | None = None,
        out=sys.stdout,
    ) -> int:
        """Print every message of `topic` as `ros2 topic echo` does, each followed by `---`;
        until Ctrl-C, or the first with `once`. Returns the number printed."""
        topic = _full(topic)
        cls = message_class(self.topic_type(topic, wait))
        if field:  # check the field before the first message
            from . import message_field

            message_field(cls(), field)
        qos = self._adapted_qos(topic, depth, durability, reliability)
        printed = [0]

        def show(msg) -> None:
            if once and printed[0]:
                return
            out.write(message_to_yaml(msg, field) + "---\n")
            out.flush()
            printed[0] += 1

        self.node.create_subscription(cls, topic, show, qos)
        while not (once and printed[0]):
            self._spin_once(SPIN_S)
        return printed[0]

    def hz(
        self, topic: str, window: int = 10000, wait: float | None = None, out=sys.stdout
    ) -> None:
        """Print the receive rate of `topic` every second as `ros2 topic hz` does, until
        Ctrl-C."""
        topic = _full(topic)
        cls = message_class(self.topic_type(topic, wait))
        stamps: deque = deque(maxlen=window + 1)
        self.node.create_subscription(
            cls,
            topic,
            lambda _msg: stamps.append(time.monotonic()),
            self._adapted_qos(topic, 100, "volatile", None),
        )
        next_print = time.monotonic() + 1.0
        while True:
            self._spin_once(SPIN_SHORT_S)
            if time.monotonic() < next_print:
                continue
            next_print += 1.0
            if len(stamps) < 2:
                out.write("no new messages\n")
                out.flush()
                continue
            gaps = [b - a for a, b in zip(list(stamps), list(stamps)[1:])]
            mean = sum(gaps) / len(gaps)
            sd = statistics.pstdev(gaps)
            out.write(
                f"average rate: {1.0 / mean:.3f}\n"
                f"\tmin: {min(gaps):.3f}s max: {max(gaps):.3f}s std dev: {sd:.5f}s "
                f"window: {len(gaps)}\n"
            )
            out.flush()

    # --- parameters -------------------------------------------------------------------------
    def _call(self, full: str, service: str, srv_type, request, timeout: float | None = None):
        timeout = self.timeout if timeout is None else timeout
        self._split(full)
        client = self.node.create_client(srv_type, _full(full).rstrip("/") + "/" + service)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise ProbeError(f"node {_full(full)} offers no {service} service")
            future = client.call_async(request)
            end = time.monotonic() + timeout
            while not future.done():
                if time.monotonic() > end:
                    raise ProbeError(f"node {_full(full)} did not answer {service} in {timeout} s")
                self._spin_once(SPIN_SHORT_S)
            return future.result()
        finally:
            self.node.destroy_client(client)

    def parameter_names(self, full: str) -> list[str]:
        res = self._call(full, "list_parameters", ListParameters, ListParameters.Request())
        return sorted(res.result.names)

    def _known(self, full: str, name: str) -> None:
        names = self.parameter_names(full)
        if name not in names:
            import difflib

            near = difflib.get_close_matches(name, names, n=1)
            hint = f"; did you mean {near[0]}?" if near else ""
            raise ProbeError(f"node {_full(full)} has no parameter {name!r}{hint}")

    def values(self, full: str, names: list[str]) -> dict:
        """{name: ParameterValue or None}. rclpy's service answers nothing at all when one of the
        names is declared but holds no value (an empty string array: `workers`): those are
        then asked one by one, and None."""
        res = self._call(full, "get_parameters", GetParameters, GetParameters.Request(names=names))
        if len(res.values) == len(names):
            return dict(zip(names, res.values))
        out = {}
        for name in names:
            request = GetParameters.Request(names=[name])
            one = self._call(full, "get_parameters", GetParameters, request)
            out[name] = one.values[0] if one.values else None
        return out

    def get(self, full: str, name: str) -> str:
        """`ros2 param get`'s line."""
        self._known(full, name)
        value = self.values(full, [name])[name]
        return (
            "Parameter not set."
            if value is None
            else describe_value(value.type, parameter_value_to_python(value))
        )

    def set(self, full: str, name: str, text: str) -> tuple[bool, str]:
        """(successful, `ros2 param set`'s line)."""
        from rcl_interfaces.msg import Parameter, ParameterType

        self._known(full, name)
        value = get_parameter_value(text)
        now = self.values(full, [name])[name]
        if (
            now is not None
            and now.type == ParameterType.PARAMETER_DOUBLE
            and value.type == ParameterType.PARAMETER_INTEGER
        ):  # `1000` for a double parameter is 1000.0, not an integer stored in it
            value.type, value.double_value = (
                ParameterType.PARAMETER_DOUBLE,
                float(value.integer_value),
            )
        request = SetParameters.Request(parameters=[Parameter(name=name, value=value)])
        r = self._call(full, "set_parameters", SetParameters, request).results[0]
        if r.successful:
            return True, "Set parameter successful"
        return False, "Setting parameter failed" + (f": {r.reason}" if r.reason else "")

    def describe(self, full: str, name: str) -> str:
        """`ros2 param describe`'s text."""
        self._known(full, name)
        res = self._call(
            full,
            "describe_parameters",
            DescribeParameters,
            DescribeParameters.Request(names=[name]),
        )
        d = res.descriptors[0]
        lines = [
            f"Parameter name: {d.name}",
            f"  Type: {TYPE_NAMES.get(d.type, d.type)}",
        ]
        if d.description:
            lines.append(f"  Description: {d.description}")
        constraints = []
        if d.additional_constraints:
            constraints.append(f"    {d.additional_constraints}")
        for r in d.floating_point_range or d.integer_range:
            constraints += [f"    Min value: {r.from_value}", f"    Max value: {r.to_value}"]
            if r.step:
                constraints.append(f"    Step: {r.step}")
        if d.read_only:
            constraints.append("    Read only: true")
        if constraints:
            lines += ["  Constraints:"] + constraints
        return "\n".join(lines)

    def dump(self, full: str) -> str:
        """`ros2 param dump`'s YAML: the node's every parameter."""
        import yaml

        got = self.values(full, self.parameter_names(full))
        values = {n: None if v is None else parameter_value_to_python(v) for n, v in got.items()}
        return yaml.safe_dump(
            {_full(full): {"ros__parameters": values}}, default_flow_style=False, sort_keys=True
        )

    # --- watch ------------------------------------------------------------------------------
    def watch(
        self,
        full: str = "/evolution",
        plain: bool = False,
        out=sys.stdout,
        foxglove: int | None = None,
        foxglove_host: str = "127.0.0.1",
    ) -> int:
        """`fluidfish watch`: follow the evolution node `full` (its settings from its
        parameters, every generation from its generation_stats) until its last generation
        (0), or until it leaves the graph first (1). foxglove: a port to serve the run's
        topics on as a Foxglove WebSocket server (foxglove_server.py) meanwhile."""
        from msgs_spec.msg import GenerationStats

        from .dashboard import Dashboard, Row, plain_line

        full = _full(full)
        run = self._run_of(full)
        board = Dashboard(run)
        ns = full.rpartition("/")[0]
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1000,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
            reliability=ReliabilityPolicy.RELIABLE,
        )
        fresh: list = []
        self.node.create_subscription(
            GenerationStats, ns + "/generation_stats", lambda m: fresh.append(Row.of(m)), qos
        )
        server = None if foxglove is None else self._foxglove(ns, foxglove, foxglove_host, out)
        if plain:
            out.write(run.title() + "\n")
        live = None
        if not plain:
            from rich.console import Console
            from rich.live import Live

            live = Live(board.renderable(), console=Console(file=out), refresh_per_second=4)
            live.start()
        code, next_look = None, time.monotonic() + 1.0
        try:
            while code is None:
                self._spin_once(SPIN_S)
                while fresh:
                    row = fresh.pop(0)
                    board.add(row)
                    if plain:
                        out.write(plain_line(run, row) + "\n")
                        out.flush()
                if board.rows and board.rows[-1].generation >= run.generations - 1:
                    board.state, code = "finished", 0
                elif time.monotonic() >= next_look:
                    next_look += 1.0
                    if full not in self.nodes(include_hidden=True):
                        board.state, code = "the evolution node left before its end", 1
                if live is not None:
                    live.update(board.renderable())
            if server is not None and code == 0:
                self._drain(server)  # the last best fish, whole, before the server stops
        finally:
            if live is not None:
                live.update(board.renderable())
                live.stop()
            if server is not None:
                server.close()
        if plain or code:
            out.write(f"fluidfish watch: {board.state}\n")
        return code

    def _run_of(self, full: str):
        """The dashboard's `Run` of the evolution node `full`, from its parameters."""
        from .dashboard import Run

        names = ("algorithm", "seed", "population", "generations", "fluid_density", "joints")
        got = {
            n: None if v is None else parameter_value_to_python(v)
            for n, v in self.values(full, [*names, "engine", "workers"]).items()
        }
        if got.get("generations") is None:
            raise ProbeError(f"node {full} is not an evolution node (it has no generations)")
        return Run(full, *(got[n] for n in names), got["engine"], tuple(got["workers"] or ()))

    def _foxglove(self, ns: str, port: int, host: str, out):
        """A Foxglove WebSocket server fed by raw subscriptions to the run's recorded topics
        under namespace `ns` (their CDR bytes as they arrive, at the time they arrive)."""
        from .foxglove_server import FOXGLOVE_TOPICS, LAYOUT, FoxgloveServer, topic_qos

        topics = {ns + topic: typename for topic, typename in FOXGLOVE_TOPICS.items()}
        server = FoxgloveServer(port, topics, host=host)
        for topic, typename in topics.items():
            depth, durability = topic_qos(topic)
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST,
                depth=depth,
                durability=(
                    DurabilityPolicy.TRANSIENT_LOCAL
                    if durability == "transient_local"
                    else DurabilityPolicy.VOLATILE
                ),
                reliability=ReliabilityPolicy.RELIABLE,
            )
            self.node.create_subscription(
                message_class(typename),
                topic,
                lambda data, topic=topic: server.log(topic, data, time.time_ns()),
                qos,
                raw=True,
            )
        out.write(
            f"fluidfish watch: Foxglove WebSocket server on {server.url()} (the Foxglove app: "
            f"Open connection, Foxglove WebSocket; layout {LAYOUT})\n"
        )
        out.flush()
        return server

    def _drain(self, server, quiet: float = 1.5, limit: float = 60.0) -> None:
        """Forward on until no message came for `quiet` s (the paced streams of the last
        generation's best fish end after its statistics), at most `limit` s."""
        end = time.monotonic() + limit
        while time.monotonic() < end and time.monotonic() - server.last_logged < quiet:
            self._spin_once(SPIN_S)
