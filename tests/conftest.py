"""Shared test setup: the venv prefix on AMENT_PREFIX_PATH, an isolated ROS domain per session."""

from __future__ import annotations

import os
import sys

# ament_index_python raises until AMENT_PREFIX_PATH is set; the venv is the install prefix.
os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
# Each test session gets its own DDS domain (claimed with a lock file, so parallel sessions
# never collide; 110.. are the experiments') and stays on this machine.
from fluidfish.domain import claim_domain

_DOMAIN, _DOMAIN_LOCK = claim_domain(1, 100)
os.environ["ROS_DOMAIN_ID"] = str(_DOMAIN)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


import signal  # noqa: E402 - after the domain is claimed (above), as every import here
import threading  # noqa: E402 - as above

# A suite started in the background of a non-interactive shell (`make test &`, nohup in a
# script) inherits Ctrl-C ignored, and so would every process the tests start: the tests that
# send SIGINT would then see it ignored, as it should be there (seen: an experiment running on
# 60 s after its "Ctrl-C"). The tests are about Ctrl-C at a terminal: restore Python's default.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import pytest  # noqa: E402 - as above

from tests.engines import each_engine  # noqa: E402,F401 - the fixture, for every module
from tests.rosutil import Procs  # noqa: E402 - as above


@pytest.fixture
def procs(tmp_path):
    """Start node processes; every one is stopped when the test ends, passed or failed."""
    p = Procs(tmp_path)
    try:
        yield p
    finally:
        p.stop()


@pytest.fixture(scope="session")
def ros_session():
    """One rclpy context and test node for the session, spun by one executor in a thread; the
    exceptions its callbacks raise are collected in `node.callback_errors`."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    rclpy.init()
    node = rclpy.create_node("fluidfish_test_client")
    node.callback_errors = []
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    stop = threading.Event()

    def spin():
        # Keep spinning whatever one callback raises (a dead spin thread would starve every
        # later test of its messages), but keep what it raised: the test then fails with it.
        while not stop.is_set():
            try:
                executor.spin_once(timeout_sec=0.05)
            except Exception as exc:  # noqa: BLE001 - kept for the test, see above
                node.callback_errors.append(exc)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()
    yield node
    stop.set()
    thread.join(5)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


@pytest.fixture
def ros(ros_session):
    """The session's test node; the test fails if one of its callbacks raised meanwhile."""
    before = len(ros_session.callback_errors)
    yield ros_session
    raised = ros_session.callback_errors[before:]
    assert not raised, (
        f"{len(raised)} subscription/client callback(s) raised during the test: {raised[0]!r}"
    )
