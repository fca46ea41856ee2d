"""`fluidfish node|topic|param|bag ...`: the `ros2` verbs a user inspects a run with, for a
machine without a ROS desktop (fluidfish_lab.probe): the same verbs, flags and output.

    fluidfish node list [-a]            fluidfish node info NODE
    fluidfish topic list [-t]           fluidfish topic info TOPIC [-v]
    fluidfish topic echo TOPIC [--qos-depth N --qos-durability D --qos-reliability R
                                --once --field F]
    fluidfish topic hz TOPIC [--window N]
    fluidfish param list [NODE]         fluidfish param get|describe NODE NAME
    fluidfish param set NODE NAME VALUE fluidfish param dump NODE
    fluidfish bag info BAG
    fluidfish watch [NODE] [--plain] [--foxglove PORT]
                                        (a running evolution as a live dashboard; and its
                                        topics served to the Foxglove app)

Echo and hz run until Ctrl-C (exit 0, as `ros2 topic echo` does), echo --once until its first
message. Echo adapts its QoS to the publishers' where a flag is not given: a late joiner of
/generation_stats (transient local) gets every generation the publisher still holds.
"""

from __future__ import annotations

import sys

from .common import UserError, checked_domain, positive_float, positive_int

__all__ = ["register"]


def _probe(args):
    checked_domain()
    from fluidfish_lab.probe.node import Probe

    return Probe(args.spin_time, getattr(args, "timeout", 10.0))


def _run(args, action) -> int:
    """`action(probe)` with the probe's errors as one line each, and Ctrl-C as the normal end
    of a verb that runs until it."""
    from fluidfish_lab.probe.node import ProbeError

    try:
        with _probe(args) as probe:
            return int(action(probe) or 0)
    except (ProbeError, ValueError) as exc:
        raise UserError(str(exc)) from None
    except KeyboardInterrupt:
        return 0


def cmd_node(args) -> int:
    def act(p):
        if args.verb == "list":
            for name in p.nodes(args.all):
                print(name)
        else:
            print(p.node_info(args.node, args.include_hidden))

    return _run(args, act)


def cmd_topic(args) -> int:
    def act(p):
        if args.verb == "list":
            for topic, types in p.topics(args.include_hidden_topics):
                print(f"{topic} [{', '.join(types)}]" if args.show_types else topic)
        elif args.verb == "info":
            print(p.topic_info(args.topic, args.verbose))
        elif args.verb == "echo":
            p.echo(
                args.topic,
                args.qos_depth,
                args.qos_durability,
                args.qos_reliability,
                args.once,
                args.field,
            )
        else:
            p.hz(args.topic, args.window)

    return _run(args, act)


def cmd_param(args) -> int:
    def act(p):
        if args.verb == "list":
            for node in [args.node] if args.node else p.nodes():
                print(f"{node if node.startswith('/') else '/' + node}:")
                for name in p.parameter_names(node):
                    print(f"  {name}")
        elif args.verb == "get":
            print(p.get(args.node, args.name))
        elif args.verb == "describe":
            print(p.describe(args.node, args.name))
        elif args.verb == "dump":
            print(p.dump(args.node), end="")
        else:
            ok, line = p.set(args.node, args.name, args.value)
            print(line, file=sys.stdout if ok else sys.stderr)
            return 0 if ok else 1

    return _run(args, act)


def cmd_watch(args) -> int:
    plain = args.plain or not sys.stdout.isatty()
    return _run(
        args,
        lambda p: p.watch(
            args.node, plain, foxglove=args.foxglove, foxglove_host=args.foxglove_host
        ),
    )


def cmd_bag(args) -> int:
    from fluidfish_lab.probe.baginfo import BagInfoError, bag_info, damage

    try:
        print(bag_info(args.bag))
        damaged = damage(args.bag)
    except BagInfoError as exc:
        raise UserError(str(exc)) from None
    sys.stdout.flush()
    for line in damaged:
        print(f"fluidfish bag: damaged: {line}", file=sys.stderr)
    return 1 if damaged else 0


def foxglove_arguments(p) -> None:
    """--foxglove PORT and --foxglove-host, for watch and replay."""
    p.add_argument(
        "--foxglove",
        type=int,
        default=None,
        metavar="PORT",
        help="also serve the run's topics to the Foxglove app as a Foxglove WebSocket server "
        "on this port (8765 is the app's default; 0: any free port), with the layout "
        "evolution_node/config/foxglove_layout.json",
    )
    p.add_argument(
        "--foxglove-host",
        default="127.0.0.1",
        help="the address the Foxglove server listens on (default %(default)s: this machine "
        "only; 0.0.0.0: every interface)",
    )


def _spin(p, waits: bool = True) -> None:
    """--spin-time, and --timeout for a verb that names a node or topic to wait for."""
    if waits:
        p.add_argument(
            "--timeout",
            "--wait",
            dest="timeout",
            type=positive_float,
            default=10.0,
            help="seconds to wait for the node, topic or service the verb names, saying so "
            "(default 10)",
        )
    p.add_argument(
        "--spin-time",
        type=positive_float,
        default=2.0,
        help="seconds to discover the graph before answering, then on while it still changes "
        "(default 2; ros2cli's flag, which has a daemon that already knows the graph)",
    )


def register(sub) -> None:
    """Add `node`, `topic`, `param`, `watch` and `bag` to the `fluidfish` subparsers."""
    for add in (_register_node, _register_topic, _register_param, _register_watch, _register_bag):
        add(sub)


def _register_node(sub) -> None:
    node = sub.add_parser("node", help="the nodes of the graph, as `ros2 node`")
    verbs = node.add_subparsers(dest="verb", required=True)
    nl = verbs.add_parser("list", help="the running nodes")
    nl.add_argument("-a", "--all", action="store_true", help="hidden nodes too")
    ni = verbs.add_parser("info", help="a node's topics, services and actions")
    ni.add_argument("node", help="full node name, e.g. /fluid_sim")
    ni.add_argument("--include-hidden", action="store_true", help="hidden topics and services")
    _spin(nl, waits=False)
    _spin(ni)
    node.set_defaults(func=cmd_node)


def _register_topic(sub) -> None:
    topic = sub.add_parser("topic", help="the topics of the graph, as `ros2 topic`")
    verbs = topic.add_subparsers(dest="verb", required=True)
    tl = verbs.add_parser("list", help="the topics")
    tl.add_argument("-t", "--show-types", action="store_true", help="with their types")
    tl.add_argument("--include-hidden-topics", action="store_true", help="hidden topics too")
    ti = verbs.add_parser("info", help="a topic's type and endpoints")
    ti.add_argument("topic")
    ti.add_argument("-v", "--verbose", action="store_true", help="every endpoint and its QoS")
    te = verbs.add_parser("echo", help="print a topic's messages")
    te.add_argument("topic")
    te.add_argument("--qos-depth", type=positive_int, default=None)
    te.add_argument("--qos-durability", choices=("volatile", "transient_local"), default=None)
    te.add_argument("--qos-reliability", choices=("reliable", "best_effort"), default=None)
    te.add_argument("--once", action="store_true", help="the first message, then exit")
    te.add_argument("--field", default=None, help="one field of each message, e.g. generation")
    th = verbs.add_parser("hz", help="a topic's receive rate")
    th.add_argument("topic")
    th.add_argument("--window", type=positive_int, default=10000, help="messages averaged over")
    _spin(tl, waits=False)
    for p in (ti, te, th):
        _spin(p)
    topic.set_defaults(func=cmd_topic)


def _register_param(sub) -> None:
    param = sub.add_parser("param", help="the nodes' parameters, as `ros2 param`")
    verbs = param.add_subparsers(dest="verb", required=True)
    pl = verbs.add_parser("list", help="a node's parameter names (every node's without one)")
    pl.add_argument("node", nargs="?", default=None)
    pg = verbs.add_parser("get", help="a parameter's value")
    pd = verbs.add_parser("describe", help="a parameter's type, description and range")
    for p in (pg, pd):
        p.add_argument("node")
        p.add_argument("name")
    ps = verbs.add_parser("set", help="set a parameter (the value read as YAML)")
    ps.add_argument("node")
    ps.add_argument("name")
    ps.add_argument("value")
    pu = verbs.add_parser("dump", help="a node's parameters as a params file")
    pu.add_argument("node")
    for p in (pl, pg, pd, ps, pu):
        _spin(p)
    param.set_defaults(func=cmd_param)


def _register_watch(sub) -> None:
    watch = sub.add_parser(
        "watch", help="a running evolution as a live terminal dashboard (or plain lines)"
    )
    watch.add_argument(
        "node",
        nargs="?",
        default="/evolution",
        help="the evolution node (default /evolution; /NS/evolution for a namespaced run)",
    )
    watch.add_argument(
        "--plain",
        action="store_true",
        help="one line a generation (the default where stdout is not a terminal)",
    )
    foxglove_arguments(watch)
    _spin(watch)
    watch.set_defaults(func=cmd_watch)


def _register_bag(sub) -> None:
    bag = sub.add_parser("bag", help="a bag's contents, as `ros2 bag info`")
    verbs = bag.add_subparsers(dest="verb", required=True)
    bi = verbs.add_parser("info", help="files, duration, messages per topic, QoS, the run")
    bi.add_argument("bag", help="the bag's folder, or one of its .mcap files")
    bag.set_defaults(func=cmd_bag)
