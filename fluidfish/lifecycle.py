"""A process's life and its signals, in one place: the CLI, the nodes and the experiment use it.

Deferring Ctrl-C and SIGTERM until the process can take them cleanly, two ways, each where
the other fails:

- `hold_signals` / `release_signals`: the signal mask, from a console script's first line
  (`<package>/entry.py`) until the process can take a signal: a node once rclpy's handlers
  are installed (`fluidfish.node.run_node`), the CLI inside its command loop. A mask holds a
  signal only on the threads that share it, so it serves only before any thread exists, and
  it holds also what arrives inside C code (a signal in the first second of a process landed
  in an import, a KeyboardInterrupt traceback, or in rclpy's start-up: `terminate called
  without an active exception`, exit -6).
- `record_signals` / `restore_handlers` / `deliver`: handlers that only record, for a process
  that already runs threads (the experiment's process pool): the kernel hands a process's
  signal to any thread that does not block it, but Python runs its handlers on the main
  thread, so a recorder sees every signal (measured: with the mask, a Ctrl-C taken by one of
  pytest's threads was raised inside concurrent.futures' wait).

Ending: `stop_within` makes sure a node asked to stop is gone a few seconds later, with one line
and every thread's stack if something held it up.

Restoring: `default_signals` gives a child the default actions back, unheld (an ignored
disposition and a signal mask both survive exec). Dying with the parent: `die_with_parent`
(PR_SET_PDEATHSIG), so that no node or trial outlives a `fluidfish` killed with SIGKILL.
"""

from __future__ import annotations

import _thread
import os
import signal
import sys
import threading
from contextlib import contextmanager

__all__ = [
    "SIGNALS",
    "node_main",
    "hold_signals",
    "release_signals",
    "record_signals",
    "restore_handlers",
    "deliver",
    "default_signals",
    "die_with_parent",
    "default_signals_and_die_with_parent",
    "stop_within",
    "record_and_interrupt",
    "interrupt_code",
    "Terminated",
    "raise_terminated",
    "sigterm_raises",
    "ignore_signals",
    "dump_stacks_on",
]

#: The signals a user stops a process with.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def hold_signals() -> None:
    """Keep Ctrl-C and SIGTERM pending on this thread (threads and children started meanwhile
    inherit the mask)."""
    signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)


def release_signals() -> None:
    """Deliver a held Ctrl-C or SIGTERM now, to whatever handler is installed."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)


def record_signals(received: list[int]) -> dict:
    """Record Ctrl-C and SIGTERM in `received` instead of acting on them; the handlers replaced
    (none off the main thread, where Python allows no handlers, nor for an ignored signal: a
    run in the background of a script ignores Ctrl-C and goes on ignoring it)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {
        sig: signal.signal(sig, lambda signum, frame: received.append(signum))
        for sig in SIGNALS
        if signal.getsignal(sig) is not signal.SIG_IGN
    }


def restore_handlers(replaced: dict) -> None:
    """Put back the handlers `record_signals` replaced."""
    for sig, handler in replaced.items():
        signal.signal(sig, handler)


def deliver(signum: int) -> None:
    """Act on a recorded signal now, as its handler would have: a Python handler is called (the
    CLI's raise: KeyboardInterrupt, Terminated), the default action is taken (SIGTERM ends
    the process)."""
    handler = signal.getsignal(signum)
    if callable(handler):
        handler(signum, None)
    elif handler == signal.SIG_DFL:
        os.kill(os.getpid(), signum)


def record_and_interrupt(received: list[int], deadline: float, stopped_code) -> None:
    """Python handlers for Ctrl-C (records it, then raises KeyboardInterrupt as Python's own
    does) and SIGTERM (records it; rclpy's handler, installed over it, shuts the context down).
    The first signal also gives the process `deadline` seconds to end (`stop_within`; exit code
    `stopped_code(130 | 143)`)."""

    def record(signum):
        received.append(signum)
        code = interrupt_code(received, 143)
        stop_within(deadline, stopped_code(code), os.path.basename(sys.argv[0]) or "node")

    deferred: list[int] = []

    def on_int(signum, frame):
        if not deferred:  # (a Ctrl-C put off below comes back here, counted once)
            record(signum)
        if _raising_is_lost_in(frame):
            # Raised inside a weakref callback (importlib's module-lock `cb`, as an import ends)
            # or a ctypes callback (llvmlite's object cache hooks, as numba compiles), a
            # KeyboardInterrupt is "ignored" with a traceback on stderr and lost: raise it again
            # a moment later, from the frame the interpreter returns to.
            deferred[:] = [signum]
            threading.Timer(DEFER_S, _thread.interrupt_main, (signal.SIGINT,)).start()
            return
        deferred.clear()
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_int)
    signal.signal(signal.SIGTERM, lambda signum, frame: record(signum))


#: s after which a Ctrl-C that could not be raised where it landed is raised again
DEFER_S = 0.001
#: Python functions C code calls back, where an exception cannot propagate: (file part, name).
#: importlib's module-lock weakref callback; llvmlite's ctypes hooks of the object cache (numba
#: compiling a kernel, and whatever numba runs inside them).
_CALLBACKS = (
    ("importlib", "cb"),
    ("llvmlite", "_raw_object_cache_notify"),
    ("llvmlite", "_raw_object_cache_getbuffer"),
)


def _raising_is_lost_in(frame) -> bool:
    """Whether a signal handler's `frame` runs inside one of _CALLBACKS (itself, or a function
    called from it), where a raised exception is printed and dropped."""
    depth = 0
    while frame is not None and depth < 64:
        code = frame.f_code
        for part, name in _CALLBACKS:
            if code.co_name == name and part in code.co_filename:
                return True
        frame, depth = frame.f_back, depth + 1
    return False


def interrupt_code(received: list[int], fallback: int) -> int:
    """130 when the first signal was Ctrl-C, 143 when SIGTERM, else `fallback`."""
    if received:
        return 130 if received[0] == signal.SIGINT else 143
    return fallback


class Terminated(Exception):
    """SIGTERM arrived (raised by the handler `sigterm_raises` installs)."""


def raise_terminated(signum, frame):
    raise Terminated()


@contextmanager
def sigterm_raises():
    """Inside the block SIGTERM raises Terminated (as Ctrl-C raises KeyboardInterrupt), so that
    a command's own clean-up runs for both; the handler before it is back after."""
    previous = signal.signal(signal.SIGTERM, raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def ignore_signals(*signals: int) -> None:
    """Ignore `signals` (default: Ctrl-C and SIGTERM) from now on: a pool worker leaves them to
    its parent, and a command past its point of no return finishes what it writes."""
    for sig in signals or SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


def dump_stacks_on(sig: int = signal.SIGUSR1) -> None:
    """`kill -USR1 <pid>` prints every thread's Python stack on stderr and the process goes on:
    for a run that seems stuck."""
    import faulthandler

    faulthandler.register(sig, all_threads=True)


def default_signals() -> None:
    """Ctrl-C and SIGTERM back to their default actions, unheld (in a child before exec, whose
    parent ignores or holds them)."""
    for sig in SIGNALS:
        signal.signal(sig, signal.SIG_DFL)
    release_signals()


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """In a child (before exec, or at a pool worker's start): ask Linux for `sig` (SIGTERM: the
    child stops cleanly) when the parent dies (PR_SET_PDEATHSIG), so no node or worker outlives
    a `fluidfish` killed with SIGKILL. A child that ignores SIGTERM asks for SIGKILL. Elsewhere
    than Linux it does nothing: the parent's own stop is all there is."""
    import ctypes

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(sig))  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def default_signals_and_die_with_parent() -> None:
    """preexec_fn of a child of a process that ignores or holds Ctrl-C and SIGTERM (a pool
    worker, the experiment): the child takes both again and stops cleanly when its parent dies."""
    default_signals()
    die_with_parent()


_deadline_armed = threading.Event()


def stop_within(seconds: float, code: int, name: str) -> None:
    """Make sure the process ends `seconds` after a stop was asked (the first call arms it; later
    calls do nothing): if it is still alive then, whatever holds it up (a thread that does not
    leave, a middleware that does not return from its shutdown), it writes one line and every
    thread's stack to stderr and exits with `code` at once. A daemon thread: a process that
    ends in time never hears of it."""
    if _deadline_armed.is_set():
        return
    _deadline_armed.set()

    def expire() -> None:
        import faulthandler
        import time

        time.sleep(seconds)
        print(
            f"{name}: still stopping {seconds:g} s after the signal; exiting now (exit code "
            f"{code}; where every thread was follows, please report it)",
            file=sys.stderr,
            flush=True,
        )
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()
        os._exit(code)

    threading.Thread(target=expire, name="stop-deadline", daemon=True).start()


def node_main(module: str, prog: str):
    """The `main` of node module `module` (`fluid_sim_node.node`), imported. An rclpy that does
    not load in this interpreter is said in one line, exit 1, where it comes from outside this
    environment: a sourced ROS distribution puts its own rclpy, built for its Python (Jazzy:
    3.12), on PYTHONPATH ahead of the venv's."""
    import importlib
    import importlib.util
    from pathlib import Path

    try:
        return importlib.import_module(module).main
    except ImportError as exc:
        try:
            spec = importlib.util.find_spec("rclpy")
        except (ImportError, ValueError):
            spec = None
        origin = Path(spec.origin).resolve().parent if spec and spec.origin else None
        if origin is None or origin.is_relative_to(Path(sys.prefix).resolve()):
            raise
        print(
            f"{prog}: rclpy comes from {origin} (on PYTHONPATH: a sourced ROS distribution's?) "
            f"and does not load in this environment's Python "
            f"{sys.version_info.major}.{sys.version_info.minor} ({exc}); start the node without "
            "it (env -u PYTHONPATH ...), or build the packages for that distribution "
            "(docs/ros.md, 'Building it as a colcon workspace')",
            file=sys.stderr,
        )
        raise SystemExit(1) from None
