"""Trials on a pool of processes, with progress bars, stopped at once by Ctrl-C or SIGTERM."""

from __future__ import annotations

import multiprocessing as mp
import os
import queue as queue_mod
import signal
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from tqdm import tqdm

from evolution_node import state
from fluidfish.lifecycle import (
    deliver,
    die_with_parent,
    ignore_signals,
    record_signals,
    restore_handlers,
)

from ..grid import ExperimentError, TrialSpec
from .trial import run_trial

#: s between two looks at the trials, the workers' progress and a recorded signal
WAIT_S = 0.5
#: s a signal to the whole process group is given to land here after it killed a worker
SIGNAL_LANDS_S = 0.5

__all__ = ["run_experiment", "progress_bars"]


def run_experiment(specs: list[TrialSpec], jobs: int, total_trials: int, out=None) -> list[dict]:
    """Run `specs` on `jobs` processes with progress bars (trials done/total, generations/s, time
    left); return their results. Ctrl-C or SIGTERM (raised here as KeyboardInterrupt or the
    caller's exception) kills every worker at once: each finished generation is already on disk
    (state.json is replaced atomically), so nothing is lost. Workers die with this process even
    when it is SIGKILLed (PR_SET_PDEATHSIG), and ignore Ctrl-C and SIGTERM themselves: this
    process decides. A worker that dies otherwise ends the run with an ExperimentError."""
    ctx = mp.get_context("spawn")  # each worker builds its own engine; nothing inherited
    _quiet_resource_tracker()
    gens_left = 0
    for s in specs:
        gens_left += s.generations - (0 if s.via_ros else state.finished(s.folder))
    results = []
    q = ctx.Queue()  # generations finished, from the workers (given at spawn)
    pool = ProcessPoolExecutor(
        max_workers=max(1, jobs), mp_context=ctx, initializer=_init_worker, initargs=(q,)
    )
    # Ctrl-C and SIGTERM are only recorded while the pool runs (fluidfish.lifecycle), and acted
    # on between two waits: raised where they land, inside concurrent.futures (whose `with`
    # blocks are not signal safe), they could leave a future's lock held by this thread, and the
    # pool's manager thread, which the interpreter joins at exit, would wait on it for ever.
    received: list[int] = []
    recorded = record_signals(received)
    try:
        tbar, gbar = progress_bars(total_trials, len(specs), gens_left, out)
        with tbar, gbar:
            pending = {pool.submit(_worker, s) for s in specs}
            while pending:
                if received:
                    raise _Signalled()
                done, pending = wait(pending, timeout=WAIT_S, return_when=FIRST_COMPLETED)
                n = _drain(q)
                if n:
                    gbar.update(n)
                for f in done:
                    results.append(_result(f, received))
                    tbar.update(1)
    except BaseException as exc:
        _stop_pool(pool)
        restore_handlers(recorded)
        if isinstance(exc, _Signalled):  # now delivered to the caller's handler, which raises
            deliver(received[0])  # (KeyboardInterrupt, the CLI's Terminated) or dies
            raise KeyboardInterrupt() from None
        raise
    pool.shutdown()
    restore_handlers(recorded)  # (a signal during the last wait: the run is complete anyway)
    return results


def _quiet_resource_tracker() -> None:
    """An interrupted experiment leaves by os._exit with the workers killed (cli/experiment.py),
    so the queue's and the pool's semaphores are not unlinked by this process: the resource
    tracker (a process of its own, started with the next semaphore) unlinks them, which is its
    job, and warns that it did ("leaked semaphore objects"). Nothing leaks: its warning is
    silenced."""
    quiet = "ignore:resource_tracker:UserWarning"
    if quiet not in os.environ.get("PYTHONWARNINGS", ""):
        os.environ["PYTHONWARNINGS"] = ",".join(
            w for w in (os.environ.get("PYTHONWARNINGS"), quiet) if w
        )


def _drain(q) -> int:
    """The generations the workers reported finished since the last look."""
    n = 0
    while True:
        try:
            n += q.get_nowait()
        except queue_mod.Empty:
            return n


def _result(future, received: list) -> dict:
    """A finished trial's result; a dead worker ends the run (as interrupted, when a signal to
    the whole process group killed it)."""
    try:
        return future.result()
    except BrokenProcessPool:
        # A signal to the whole process group (Ctrl-C in a terminal, `kill -TERM -<pgid>`, a
        # service manager) may have reached the worker first: give ours a moment to land.
        time.sleep(SIGNAL_LANDS_S)
        if received:
            raise _Signalled() from None
        raise ExperimentError(
            "a trial process died (killed from outside, or out of memory); every "
            "finished generation is saved: rerun with --resume"
        ) from None


def progress_bars(total_trials: int, to_run: int, generations: int, stream=None) -> tuple:
    """The experiment's two bars, trials done of all and generations to run: a local run's and
    a cluster's alike."""
    return (
        tqdm(
            total=total_trials,
            initial=total_trials - to_run,
            desc="trials",
            unit="trial",
            file=stream,
            position=0,
        ),
        tqdm(total=generations, desc="generations", unit="gen", file=stream, position=1),
    )


def _stop_pool(pool, grace: float = 10.0) -> None:
    """Kill the pool's workers (mid-generation work is redone from state.json on --resume), reap
    them, and shut the pool down waiting for its manager thread, but never longer than `grace`:
    `shutdown(wait=False)` left that thread for the interpreter's exit to join, and that join
    can hang for ever (CPython issue 83386). `fluidfish experiment` then exits with os._exit."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    for proc in procs:
        proc.kill()
    deadline = time.monotonic() + grace
    for proc in procs:
        proc.join(max(0.0, deadline - time.monotonic()))
    closer = threading.Thread(
        target=pool.shutdown,
        kwargs={"wait": True, "cancel_futures": True},
        name="pool-shutdown",
        daemon=True,
    )
    closer.start()
    closer.join(max(0.0, deadline - time.monotonic()))


class _Signalled(Exception):
    """A Ctrl-C or SIGTERM held while the pool ran (see run_experiment)."""


_progress_queue = None


def _init_worker(q) -> None:
    """Pool-worker start: keep the progress queue, die with the parent, leave Ctrl-C and SIGTERM
    to it (a signal to the whole group reaches the workers too; the parent stops them)."""
    global _progress_queue
    _progress_queue = q
    die_with_parent(signal.SIGKILL)  # SIGTERM is ignored here; state.json is atomic
    ignore_signals()


def _worker(spec: TrialSpec) -> dict:
    """Process-pool entry: run one trial, reporting each finished generation on the queue."""
    return run_trial(spec, progress=lambda _spec, _gen: _progress_queue.put(1))
