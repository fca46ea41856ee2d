"""Worker pools and faults through real node processes: 1 or 2 sim/controller pairs give the
same run; a pair SIGKILLed mid-generation loses nothing; a SIGKILLed evolution resumes to the
same run."""

from __future__ import annotations

import csv
import os
import signal
import time

import numpy as np
import pytest

from evolution_node.node import STATS_QOS
from msgs_spec.msg import GenerationStats
from tests.rosutil import in_process, log_of, namespace, start_pair, wait_for

pytestmark = pytest.mark.ros


def run_evolution(
    procs, ros, ns: str, workers: list[str], *params: str, name: str = "evo", watchers: int = 1
):
    got = []
    ros.create_subscription(GenerationStats, f"{ns}/generation_stats", got.append, STATS_QOS)
    args = ["-r", f"__ns:={ns}", "-p", f"wait_for_watchers:={watchers}"] + (
        ["-p", f"workers:=[{','.join(workers)}]"] if workers else []
    )
    for p in params:
        args += ["-p", p]
    return procs.start("evolution_node", *args, name=name), got


def test_one_and_two_workers_give_the_same_run(procs, ros):
    # Population 9 splits 4 + 5 over two pairs; every genome's fitness, in population order,
    # equals the single pair's and the in-process run's, bit for bit.
    runs = {}
    for k in (1, 2):
        base = namespace()
        names = [f"{base}/w{i}" for i in range(k)]
        for w in names:
            start_pair(procs, w)
        evo, got = run_evolution(
            procs,
            ros,
            base,
            names,
            "generations:=3",
            "population:=9",
            "steps:=100",
            name=f"evo{k}",
        )
        assert evo.wait(180) == 0, log_of(evo)
        wait_for(lambda got=got: len(got) == 3, 10, "3 generation statistics")
        runs[k] = [np.array(m.fitness) for m in got]
        assert [m.worker_faults for m in got] == [0, 0, 0]
    ref = in_process(9, 3, 100)
    for g in range(3):
        assert np.array_equal(runs[1][g], ref[g]) and np.array_equal(runs[2][g], ref[g]), (
            f"generation {g}"
        )


def test_a_worker_killed_mid_generation_loses_nothing(procs, ros, tmp_path):
    base = namespace()
    names = [f"{base}/w0", f"{base}/w1"]
    for w in names:
        start_pair(procs, w)
    victims = procs.items[-2:]  # w1's simulator and controller
    out = tmp_path / "run"
    evo, got = run_evolution(
        procs,
        ros,
        base,
        names,
        "generations:=5",
        "population:=8",
        "steps:=300",
        "episode_timeout:=15.0",
        f"out_dir:={out}",
    )
    wait_for(lambda: len(got) >= 2, 120, "2 generations", lambda: log_of(evo))
    time.sleep(0.3)  # inside generation 2's episodes
    for p, _ in victims:
        os.killpg(p.pid, signal.SIGKILL)
    assert evo.wait(240) == 0, log_of(evo)
    wait_for(lambda: len(got) == 5, 10, "5 generation statistics")
    assert [m.generation for m in got] == [0, 1, 2, 3, 4]
    ref = in_process(8, 5, 300)
    for g, m in enumerate(got):
        assert np.array_equal(np.array(m.fitness), ref[g]), f"generation {g}"
    faults = [m.worker_faults for m in got]
    assert faults[:2] == [0, 0] and sum(faults) == 1, faults  # dropped once, never counted twice
    assert f"worker {base}/w1 dropped" in log_of(evo)
    rows = list(csv.DictReader(open(out / "generations.csv")))
    assert [int(r["worker_faults"]) for r in rows] == faults


def test_a_killed_evolution_resumes_to_the_same_run(procs, ros, tmp_path):
    from rosbags.highlevel import AnyReader

    ns = namespace()
    start_pair(procs, ns)
    out, bag = tmp_path / "run", tmp_path / "bag"
    params = (
        "generations:=6",
        "population:=6",
        "steps:=120",
        "seed:=4",
        f"out_dir:={out}",
        f"bag:={bag}",
    )
    evo, _ = run_evolution(procs, ros, ns, [], *params, name="evo_a", watchers=0)

    def csv_rows():
        # The folder is made before its generations.csv (config.json first, flushed): the file.
        rows = out / "generations.csv"
        return len(rows.read_text().splitlines()) - 1 if rows.exists() else 0

    wait_for(lambda: csv_rows() >= 3, 120, "3 generations", lambda: log_of(evo))
    evo.kill()  # SIGKILL: no chance to clean up
    evo.wait(10)
    assert 3 <= csv_rows() < 6, csv_rows()
    again, _ = run_evolution(procs, ros, ns, [], *params, "resume:=true", name="evo_b", watchers=0)
    assert again.wait(180) == 0, log_of(again)
    assert "resumed after generation" in log_of(again)
    ref = in_process(6, 6, 120, seed=4)
    rows = list(csv.DictReader(open(out / "generations.csv")))
    assert [int(r["generation"]) for r in rows] == list(range(6))
    assert [float(r["best_fitness"]) for r in rows] == [float(f.max()) for f in ref]
    assert [float(r["mean_fitness"]) for r in rows] == [float(np.mean(f)) for f in ref]
    # The bag, read by rosbags with its own definitions: every generation once, in order, each
    # with the uninterrupted run's per-genome fitness; no torn chunk left.
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic == "/generation_stats"]
        stats = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=conns)]
    assert [m.generation for m in stats] == list(range(6))
    for g, m in enumerate(stats):
        assert np.array_equal(np.asarray(m.fitness), ref[g]), f"generation {g}"
    assert not list(bag.glob(".gen-*"))


def test_fluidfish_evolve_with_two_workers_then_interrupted_and_resumed(tmp_path):
    """`fluidfish evolve --workers 2` gives the 1-worker numbers; a run stopped with Ctrl-C and
    continued with the printed `--resume --out DIR` alone (no other flag: every setting other
    than the defaults comes from the run's config.json) ends as the uninterrupted one (every
    column of generations.csv); a flag that contradicts the run is refused."""
    import subprocess
    import sys
    from pathlib import Path

    fluidfish = str(Path(sys.prefix) / "bin" / "fluidfish")
    flags = ["--generations", "5", "--population", "6", "--steps", "60", "--seed", "2"]
    a, b = tmp_path / "two", tmp_path / "resumed"
    two = subprocess.run(
        [fluidfish, "evolve", *flags, "--workers", "2", "--out", str(a)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert two.returncode == 0, two.stderr
    assert "2 worker(s)" in two.stdout
    p = subprocess.Popen(
        [fluidfish, "evolve", *flags, "--out", str(b)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:

        def rows():
            csv_file = b / "generations.csv"
            return len(csv_file.read_text().splitlines()) - 1 if csv_file.exists() else 0

        wait_for(lambda: rows() >= 2, 120, "two finished generations")
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
        assert p.returncode == 130 and f"--resume --out {b}" in err, err
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert rows() < 5
    again = subprocess.run(  # the hint as printed: the run's settings come from its config.json
        [fluidfish, "evolve", "--resume", "--out", str(b)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert again.returncode == 0, again.stderr
    assert (a / "generations.csv").read_text() == (b / "generations.csv").read_text()
    ref = in_process(6, 5, 60, seed=2)
    assert [float(r["best_fitness"]) for r in csv.DictReader(open(b / "generations.csv"))] == [
        float(f.max()) for f in ref
    ]
    other = subprocess.run(
        [fluidfish, "evolve", *flags[:-1], "3", "--resume", "--out", str(b)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert other.returncode != 0 and "seed was 2, now 3" in other.stderr, other.stderr


def test_a_short_soak_keeps_memory_flat_and_leaves_no_process():
    """150 short episodes through the three nodes (`make soak` runs 300 of the paper's length):
    resident memory after the warm-up grows < 10 MB per 100 episodes in every process, and no
    process is left after the stop."""
    from fluidfish_lab.bench.soak import soak

    result = soak(episodes=150, steps=30, population=4)
    assert result.exit_code == 0 and result.leaked == []
    assert set(result.samples) == {"fluid_sim", "ann_controller", "evolution"}
    for name, s in result.samples.items():
        assert s[-1][0] == 150 and len(s) >= 5, (name, s)  # sampled to the end
        assert result.growth[name] < 10.0, result.report(10.0)


def test_a_parameter_changed_by_another_client_stops_the_run_before_its_numbers_mix(
    procs, ros, tmp_path
):
    """`fluid_density := 1.2` set on the run's simulator from outside: refused while the run
    owns it, with the reason (run_owner), and the simulator logs the run's configuration. Set
    with run_owner (a deliberate takeover), between episodes, it is accepted, and the run stops
    with one line naming the change; every generation it kept is the water run's."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    from tests.rosutil import call

    ns = namespace()
    sim = start_pair(procs, ns)
    out = tmp_path / "run"
    evo, got = run_evolution(
        procs, ros, ns, [], "generations:=400", "population:=4", "steps:=60", f"out_dir:={out}"
    )
    wait_for(lambda: len(got) >= 2, 120, "2 generations", lambda: log_of(evo))
    client = ros.create_client(SetParameters, f"{ns}/fluid_sim/set_parameters")
    air = Parameter(
        name="fluid_density",
        value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=1.2),
    )
    refused = call(client, SetParameters.Request(parameters=[air])).results[0]
    assert not refused.successful
    owned = f"the run of {ns}/evolution owns this simulator (run_owner)"
    assert refused.reason.startswith(owned) or (
        refused.reason == "an episode is running; change parameters between episodes"
    ), refused.reason
    wait_for(
        lambda: (
            "owns this simulator"
            in call(client, SetParameters.Request(parameters=[air])).results[0].reason
        ),
        60,
        "a refusal between episodes, for the run's ownership",
    )
    assert evo.poll() is None  # the run goes on
    takeover = Parameter(
        name="run_owner", value=ParameterValue(type=ParameterType.PARAMETER_STRING)
    )
    # Refused while an episode runs ("during an episode"); accepted in a gap between two.
    wait_for(
        lambda: (
            call(client, SetParameters.Request(parameters=[takeover, air])).results[1].successful
        ),
        60,
        "a gap between episodes",
    )
    assert evo.wait(60) == 1
    log = log_of(evo)
    assert (
        "fluid_sim parameter run_owner changed to '' by another client" in log
        or "fluid_sim parameter fluid_density changed to 1.2 by another client" in log
    ), log
    rows = list(csv.DictReader(open(out / "generations.csv")))
    ref = in_process(4, len(rows), 60)
    assert [float(r["best_fitness"]) for r in rows] == [float(f.max()) for f in ref]
    sim_log = log_of(sim)
    assert f"configured by {ns}/evolution: 4 fish x 2 joints, rho = 998.2 kg/m^3" in sim_log, (
        sim_log
    )


@pytest.mark.parametrize(
    "value, words",
    [
        ("[/w0,/w0]", "given twice"),
        ("[/w0,'']", "is not a namespace"),
        ("[/w0,/9x]", "is not a namespace"),
        ("/w0,/w1", "STRING_ARRAY"),
    ],
)
def test_workers_is_a_validated_string_array(procs, value, words):
    evo = procs.start(
        "evolution_node", "-r", f"__ns:={namespace()}", "-p", f"workers:={value}", name="evo"
    )
    assert evo.wait(30) == 2
    log = log_of(evo)
    assert words in log and "Traceback" not in log and len(log.strip().splitlines()) == 1, log


def test_the_run_owns_the_target_limit_on_both_ends_and_a_change_to_it_is_caught(
    procs, ros, tmp_path
):
    """A controller and a simulator started with their default target limit (30): the run's 20
    is pushed to both, and the run equals the in-process one at 20. A change of the controller's
    limit from outside is refused (the run owns it); one forced past the owner (run_owner set
    in the same request) stops the run (the sim's clip and the controller's scale would no
    longer agree)."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters, SetParametersAtomically

    from evolution_node.config import EvolutionConfig
    from evolution_node.inprocess import evolve
    from tests.rosutil import call

    ns = namespace()
    procs.start("fluid_sim_node", "-r", f"__ns:={ns}", name="sim")
    procs.start("controller_node", "-r", f"__ns:={ns}", name="ctl")
    out = tmp_path / "run"
    evo, got = run_evolution(
        procs,
        ros,
        ns,
        [],
        "generations:=300",
        "population:=4",
        "steps:=60",
        "target_limit_deg:=20.0",
        f"out_dir:={out}",
    )
    wait_for(lambda: len(got) >= 3, 120, "3 generations", lambda: log_of(evo))
    ref = evolve(EvolutionConfig(generations=3, population=4, steps=60, target_limit_deg=20.0))
    assert [m.best_fitness for m in got[:3]] == [r.best_fitness for r in ref.generations]
    client = ros.create_client(SetParameters, f"{ns}/ann_controller/set_parameters")
    wider = Parameter(
        name="target_limit_deg",
        value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=40.0),
    )
    refused = call(client, SetParameters.Request(parameters=[wider])).results[0]
    assert not refused.successful and "owns this controller (run_owner)" in refused.reason
    forced = Parameter(
        name="run_owner",
        value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="/someone"),
    )
    atomic = ros.create_client(
        SetParametersAtomically, f"{ns}/ann_controller/set_parameters_atomically"
    )
    req = SetParametersAtomically.Request(parameters=[wider, forced])
    # Between two episodes (during one it is refused for that reason).
    wait_for(lambda: call(atomic, req).result.successful, 60, "the forced set between episodes")
    assert evo.wait(60) == 1
    assert "ann_controller parameter target_limit_deg changed to 40.0 by another client" in log_of(
        evo
    )
