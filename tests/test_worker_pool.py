"""The evolution node's worker pool and graph guard without ROS (evolution_node.workers): fake
workers whose episodes finish, fail, hang or vanish from the graph; every slice evaluated
exactly once, each fault counted once, and the refusals' lines."""

from __future__ import annotations

from concurrent.futures import Future

import numpy as np
import pytest

from evolution_node.workers import (
    EpisodeResult,
    GraphGuard,
    RunFailed,
    WorkerFault,
    WorkerPool,
)

P = 10


def score(genomes):
    """The fitness a fake episode gives: a function of the genome alone, as the physics is."""
    return genomes.sum(axis=1)


class FakeLink:
    """A worker: 'ok' answers at once, 'fail' answers with an error, 'refuse' refuses the
    start, 'hang' never answers."""

    def __init__(self, ns, behaviour="ok"):
        self.ns, self.behaviour, self.slices = ns, behaviour, []

    def start(self, genomes, generation):
        if self.behaviour == "refuse":
            raise WorkerFault("simulator refused the episode")
        self.slices.append(len(genomes))
        fut = Future()
        if self.behaviour == "ok":
            fut.set_result(
                EpisodeResult(score(genomes), -score(genomes), np.zeros(len(genomes), bool))
            )
        elif self.behaviour == "fail":
            fut.set_exception(RuntimeError("episode aborted"))
        return fut

    def result(self, future, size):
        if future.exception() is not None:
            raise WorkerFault(f"its episode failed: {future.exception()}")
        return future.result()


def pool(links, graph=None, timeout=60.0, grace=3.0):
    k = len(links)
    edges = [round(i * P / k) for i in range(k + 1)]
    warnings = []
    names = (
        graph
        if graph is not None
        else {(n, link.ns) for link in links for n in ("fluid_sim", "ann_controller")}
    )
    p = WorkerPool(
        links,
        list(zip(edges[:-1], edges[1:])),
        timeout,
        graph=lambda: names,
        warn=warnings.append,
        cut_short=lambda: False,
        absent_grace=grace,
        wait_slice=0.01,
    )
    return p, warnings


GENOMES = np.random.default_rng(3).uniform(-1, 1, (P, 4))


@pytest.mark.parametrize("workers", [1, 2, 3, 10])
def test_any_number_of_workers_gives_the_population_in_order(workers):
    p, warnings = pool([FakeLink(f"/w{k}") for k in range(workers)])
    ev = p.evaluate(GENOMES, 0)
    assert np.array_equal(ev.fitness, score(GENOMES)) and np.array_equal(
        ev.distance, -score(GENOMES)
    )
    assert ev.worker_faults == 0 and not warnings


@pytest.mark.parametrize(
    "behaviour, words", [("fail", "episode aborted"), ("refuse", "refused the episode")]
)
def test_a_failing_worker_is_dropped_once_and_its_slice_goes_to_another(behaviour, words):
    links = [FakeLink("/w0"), FakeLink("/w1", behaviour), FakeLink("/w2")]
    p, warnings = pool(links)
    ev = p.evaluate(GENOMES, 4)
    assert np.array_equal(ev.fitness, score(GENOMES)) and ev.worker_faults == 1
    assert (
        len(warnings) == 1
        and "generation 4: worker /w1 dropped" in warnings[0]
        and words in warnings[0]
    )
    assert sum(links[0].slices + links[2].slices) == P  # every genome evaluated once
    again = p.evaluate(GENOMES, 5)  # the dropped worker stays out
    assert again.worker_faults == 0 and len(warnings) == 1


def test_a_worker_that_leaves_the_graph_or_never_answers_is_dropped():
    links = [FakeLink("/w0"), FakeLink("/w1", "hang")]
    graph = {(n, "/w0") for n in ("fluid_sim", "ann_controller")}  # /w1 is not in the graph
    p, warnings = pool(links, graph=graph, grace=0.05)
    ev = p.evaluate(GENOMES, 0)
    assert ev.worker_faults == 1 and "left the graph" in warnings[0]
    assert np.array_equal(ev.fitness, score(GENOMES))
    links = [FakeLink("/w0"), FakeLink("/w1", "hang")]
    p, warnings = pool(links, timeout=0.05)
    ev = p.evaluate(GENOMES, 0)
    assert ev.worker_faults == 1 and "episode_timeout = 0.05 s" in warnings[0]


def test_with_every_worker_failed_the_run_fails_in_one_line():
    p, _ = pool([FakeLink("/w0", "fail"), FakeLink("/w1", "refuse")])
    with pytest.raises(RunFailed, match="every worker failed") as err:
        p.evaluate(GENOMES, 2)
    assert "\n" not in str(err.value) and "--resume" in str(err.value)


def test_the_graph_guard_refuses_in_one_line_naming_what_it_found():
    guard = GraphGuard("7")
    guard.refuse_another_run(
        {("evolution", "/a"), ("evolution", "/b")}, "/a", 1
    )  # other namespaces
    with pytest.raises(
        RunFailed, match="another evolution node runs in namespace /a of ROS_DOMAIN_ID 7"
    ):
        guard.refuse_another_run([("evolution", "/a"), ("evolution", "/a")], "/a", 1)
    with pytest.raises(RunFailed, match="another evolution node"):
        guard.refuse_another_run([("evolution", "/a")], "/a", 2)
    with pytest.raises(RunFailed, match="2 fluid_sim nodes answer in namespace /w0"):
        guard.refuse_shared_worker([("fluid_sim", "/w0"), ("fluid_sim", "/w0")], "/w0")
    names = [("sim", "/w0"), ("sim_lockstep", "/w0"), ("ann_controller", "/w0")]
    guard.refuse_renamed(
        names, "/w0", sim_serving=False, controller_serving=True
    )  # nothing to say yet
    with pytest.raises(
        RunFailed, match=r"none there is named fluid_sim \(nodes there: ann_controller, sim\)"
    ):
        guard.refuse_renamed(names, "/w0", sim_serving=True, controller_serving=True)


def test_a_second_instance_is_said_in_one_line_with_what_was_kept():
    guard = GraphGuard("7")
    e = guard.second_instance("fluid_sim", "/w0", 0xA, 0xB, 5)
    assert isinstance(e, RunFailed) and "\n" not in str(e)
    assert str(e).startswith(
        "2 fluid_sim nodes answer in namespace /w0 of ROS_DOMAIN_ID 7 (instances "
        "000000000000000a and 000000000000000b, seen in generation 5); the run stopped, "
        "generation 5 discarded (saved: 0..4)"
    )
    assert "(saved: none yet)" in str(guard.second_server("fluid_sim", "/w0", "goal", 0))
