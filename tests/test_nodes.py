"""The three nodes as real processes, driven and watched over real ROS 2 from this process."""

from __future__ import annotations

import csv
import math
import re
import threading
import time

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from controller_node import GenomeLayout
from evolution_node import Evaluator, GAConfig, make_optimizer
from evolution_node.node import STATS_QOS
from fluid_sim_node import SimConfig
from fluidfish.node import LOCKSTEP_QOS, LockedActionClient
from msgs_spec.action import RunEpisode
from msgs_spec.msg import GenerationStats, Genome, JointCommands
from msgs_spec.srv import ResetEpisode, SetGenomes
from tests.rosutil import call, log_of, namespace, start_pair, wait_for, wait_future

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]
LAYOUT = GenomeLayout(2)


def dbl(name, v):
    return Parameter(
        name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
    )


def intp(name, v):
    return Parameter(
        name=name, value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v)
    )


def strp(name, v):
    return Parameter(
        name=name, value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v)
    )


class Driver:
    """Plays the evolution node's part from the test: set params, genomes, run episodes."""

    def __init__(self, ros, ns, sim="fluid_sim", ctl="ann_controller"):
        self.ros, self.ns = ros, ns
        self.sim_params = ros.create_client(SetParameters, f"{ns}/{sim}/set_parameters")
        self.sim_get = ros.create_client(GetParameters, f"{ns}/{sim}/get_parameters")
        self.ctl_params = ros.create_client(SetParameters, f"{ns}/{ctl}/set_parameters")
        self.genomes = ros.create_client(SetGenomes, f"{ns}/set_genomes")
        self.reset = ros.create_client(ResetEpisode, f"{ns}/reset_episode")
        # rclpy 7.1's own ActionClient can drop a goal response that arrives before the goal's
        # future is registered (the test's spin thread takes it): the lock closes that race.
        self.action = LockedActionClient(ros, RunEpisode, f"{ns}/run_episode")
        self.states = []
        self.clocks = 0
        self._lock = threading.Lock()
        self.sub_states = ros.create_subscription(
            JointState, f"{ns}/joint_states", self._on_state, LOCKSTEP_QOS
        )
        self.cmd_pub = ros.create_publisher(JointCommands, f"{ns}/joint_commands", LOCKSTEP_QOS)

    def _on_state(self, msg):
        with self._lock:
            self.states.append(msg)

    def set_sim(self, *params):
        return call(self.sim_params, SetParameters.Request(parameters=list(params))).results

    def set_genomes(self, genomes, episode_id=0, steps=0):
        return call(
            self.genomes,
            SetGenomes.Request(
                genomes=[Genome(joints=2, values=list(map(float, g))) for g in genomes],
                episode_id=episode_id,
                steps=steps,
            ),
        )

    def run(self, steps=0, episode_id=0, wait=True):
        assert self.action.wait_for_server(timeout_sec=10)
        handle = wait_future(
            self.action.send_goal_async(RunEpisode.Goal(episode_id=episode_id, steps=steps))
        )
        if not wait:
            return handle
        assert handle.accepted
        return wait_future(handle.get_result_async(), 60).result


def in_process(genomes, steps=300, **sim):
    with Evaluator(SimConfig(batch_size=len(genomes), **sim), steps=steps) as ev:
        return ev.evaluate(np.asarray(genomes))


@pytest.fixture
def pair(procs, ros):  # entities stay: destroying them under a spinning executor races
    ns = namespace()
    start_pair(procs, ns)
    d = Driver(ros, ns)
    assert d.genomes.wait_for_service(timeout_sec=20)
    assert d.sim_params.wait_for_service(timeout_sec=20)
    return d


def test_episode_through_ros_equals_in_process_bit_for_bit(pair):
    genomes = LAYOUT.random(np.random.default_rng(21), 8)
    assert all(r.successful for r in pair.set_sim(intp("batch_size", 8)))
    assert pair.set_genomes(genomes).success
    res = pair.run(steps=240)
    assert res.success, res.message
    ref = in_process(genomes, steps=240)
    assert res.result.steps == 240
    assert np.array_equal(np.array(res.result.fitness), ref.fitness)
    assert np.array_equal(np.array(res.result.distance), ref.distance)
    # A watcher (keep-last 1, like the lockstep ends) may miss states, never see one out of
    # order, and see none twice but the first: the simulator resends the first state, unchanged,
    # every 0.5 s until a controller answers it (a loaded machine: CI once saw step 0 twice).
    # The last state asking for a command is step 239. Skipped or doubled steps would also have
    # changed the fitness above.
    time.sleep(0.3)
    # The step is the stamp's: episode k starts at k x (steps + 60) x dt on the run's timeline.
    window = round((240 + 60) / 60 * 1e9)
    seen = [
        round(((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec) % window) * 60 / 1e9)
        for m in pair.states
    ]
    assert {m.header.frame_id for m in pair.states} == {"world"}
    leading = next((i for i, step in enumerate(seen) if step != 0), len(seen))
    firsts = pair.states[:leading]
    assert all(list(m.position) == list(firsts[0].position) for m in firsts)
    once = seen[max(leading - 1, 0) :]  # the resent first state counted once
    assert once and once == sorted(set(once)) and once[-1] == 239
    assert len(pair.states[0].name) == 16 and pair.states[0].name[3] == "fish1/joint1"


def test_genome_swap_takes_effect_from_the_first_step(pair):
    rng = np.random.default_rng(5)
    g1, g2 = LAYOUT.random(rng, 4), LAYOUT.random(rng, 4)
    pair.set_sim(intp("batch_size", 4))
    assert pair.set_genomes(g1).success
    first = pair.run(steps=120)
    assert pair.set_genomes(g2).success
    second = pair.run(steps=120)
    assert np.array_equal(np.array(first.result.fitness), in_process(g1, steps=120).fitness)
    assert np.array_equal(np.array(second.result.fitness), in_process(g2, steps=120).fitness)


def test_genomes_arriving_mid_episode_are_refused_and_the_episode_is_unharmed(pair):
    rng = np.random.default_rng(8)
    g1, g2 = LAYOUT.random(rng, 4), LAYOUT.random(rng, 4)
    pair.set_sim(intp("batch_size", 4))
    assert pair.set_genomes(g1, episode_id=3, steps=2400).success
    running = pair.run(steps=2400, episode_id=3, wait=False)
    assert running.accepted
    wait_for(lambda: len(pair.states) > 20, 20, "the episode under way")
    res = pair.set_genomes(g2, episode_id=4, steps=2400)
    assert (
        not res.success
        and "episode 3 is running" in res.message
        and "previous genomes kept" in res.message
    )
    result = wait_future(running.get_result_async(), 60).result
    assert result.success, result.message
    assert np.array_equal(np.array(result.result.fitness), in_process(g1, steps=2400).fitness)
    # Once it has ended, the next episode's genomes are taken, and commands carry its number.
    assert pair.set_genomes(g2, episode_id=4, steps=120).success
    assert np.array_equal(
        np.array(pair.run(steps=120, episode_id=4).result.fitness),
        in_process(g2, steps=120).fitness,
    )
    # Genomes set for episode 4 cannot drive an episode numbered 5: its commands are refused.
    assert pair.set_genomes(g2, episode_id=4, steps=120).success
    pair.set_sim(dbl("step_timeout", 1.0))
    wrong = pair.run(steps=120, episode_id=5)
    assert not wrong.success and "timeout" in wrong.message


def test_bad_input_is_refused_and_nothing_changes(pair, procs):
    pair.set_sim(intp("batch_size", 3))
    genomes = LAYOUT.random(np.random.default_rng(9), 3)
    assert pair.set_genomes(genomes).success
    # Parameters: out of range, wrong type, unknown choice, inconsistent.
    for param, words in (
        (dbl("fluid_density", -1.0), "fluid_density"),
        (strp("fluid_density", "water"), "must be a finite number, got 'water'"),
        (strp("drag_model", "magic"), "drag_model"),
        (intp("joints", 0), "joints"),
    ):
        (r,) = pair.set_sim(param)
        assert not r.successful and words in r.reason, (param.name, r.reason)
    # Genomes: wrong length, NaN, alpha <= 0: refused with a reason, previous genomes kept.
    bad_len = SetGenomes.Request(genomes=[Genome(joints=2, values=[0.0] * 36)] * 3)
    nan = genomes.copy()
    nan[1, 4] = math.nan
    zero_alpha = genomes.copy()
    zero_alpha[2, LAYOUT.alpha_index] = 0.0
    for req in (
        bad_len,
        SetGenomes.Request(genomes=[Genome(joints=2, values=list(g)) for g in nan]),
        SetGenomes.Request(genomes=[Genome(joints=2, values=list(g)) for g in zero_alpha]),
    ):
        res = call(pair.genomes, req)
        assert not res.success and "refused" in res.message
    # Commands of the wrong length or with NaN/inf, outside and during an episode.
    for data in ([0.0] * 5, [math.nan] * 6, [math.inf] * 6, [0.1] * 6):
        pair.cmd_pub.publish(JointCommands(fish=3, joints=2, targets=data))
    time.sleep(0.3)
    # An episode while one is running is refused; the running one finishes unharmed.
    running = pair.run(steps=600, wait=False)
    assert running.accepted
    second = pair.run(steps=10, wait=False)
    assert not second.accepted
    for data in ([0.0] * 5, [math.nan] * 6):
        pair.cmd_pub.publish(JointCommands(fish=3, joints=2, targets=data))
    # Well-formed commands from another publisher: wrong episode, or the right episode at a
    # step (and stamp) it does not answer. All refused: the fitness below stays exact.
    for episode, step in ((7, 0), (0, 599), (0, 1)):  # stamp 0: not the stamp of step 1 either
        pair.cmd_pub.publish(
            JointCommands(episode=episode, step=step, fish=3, joints=2, targets=[0.3] * 6)
        )
    (r,) = pair.set_sim(dbl("fluid_density", 500.0))
    assert not r.successful and "episode is running" in r.reason
    result = wait_future(running.get_result_async(), 60).result
    assert result.success
    assert np.array_equal(np.array(result.result.fitness), in_process(genomes, steps=600).fitness)
    # Everything still alive and answering, with the old parameters.
    assert call(pair.reset, ResetEpisode.Request()).success
    got = call(
        pair.sim_get, GetParameters.Request(names=["fluid_density", "drag_model", "joints"])
    ).values
    assert (got[0].double_value, got[1].string_value, got[2].integer_value) == (
        998.2,
        "pressure",
        2,
    )
    assert all(p.poll() is None for p, _ in procs.items)
    assert "refused joint command" in log_of(procs.items[0][0])


def test_bad_start_parameter_exits_with_one_line(procs):
    p = procs.start("fluid_sim_node", "-p", "fluid_density:=-5.0", name="badsim")
    assert p.wait(30) == 2
    lines = log_of(p).strip().splitlines()
    assert len(lines) == 1 and "fluid_density" in lines[0] and "Traceback" not in lines[0]
    p = procs.start("fluid_sim_node", "-p", "drag_model:=magic", name="badsim2")
    assert p.wait(30) == 2 and "drag_model" in log_of(p)


def test_a_misspelt_parameter_is_refused_and_a_foreign_one_named(procs, ros, tmp_path):
    """rclpy drops values for parameters a node does not have; a misspelt name ran the default
    (`fluid_densty:=1.2` evolved in water). Now a name close to one of the node's is refused
    in one line (exit 2), by -p and in a params file alike; a name of another node's (a shared
    `/**:` file) is named in a warning and the node runs with what it has."""
    p = procs.start("fluid_sim_node", "-p", "fluid_densty:=1.2", name="typo")
    assert p.wait(30) == 2
    lines = log_of(p).strip().splitlines()
    assert lines == [
        "error: bad parameter: 'fluid_densty' is not a parameter of fluid_sim "
        "(did you mean 'fluid_density'?)"
    ]
    yaml = tmp_path / "typo.yaml"
    yaml.write_text("/**/evolution:\n  ros__parameters:\n    populaton: 12\n")
    p = procs.start("evolution_node", "--params-file", str(yaml), name="typo_evo")
    assert p.wait(30) == 2 and "did you mean 'population'?" in log_of(p)
    ns = namespace()
    shared = tmp_path / "shared.yaml"
    shared.write_text("/**:\n  ros__parameters:\n    generations: 3\n    batch_size: 5\n")
    procs.start("controller_node", "-r", f"__ns:={ns}", "--params-file", str(shared), name="c")
    wait_for(lambda: "waiting for genomes" in log_of(procs.items[-1][0]), 30, "the controller")
    log = log_of(procs.items[-1][0])
    assert "ignoring the value given for 'generations': ann_controller has no such" in log
    assert procs.items[-1][0].poll() is None


def test_params_file_and_dash_p_at_start(procs, ros, tmp_path):
    ns = namespace()
    yaml = tmp_path / "params.yaml"
    yaml.write_text(
        "/**:\n  ros__parameters:\n    fluid_density: 400.0\n    drag_model: paper\n"
        "    joints: 3\n"
    )
    procs.start(
        "fluid_sim_node", "-r", f"__ns:={ns}", "--params-file", str(yaml), "-p", "batch_size:=7"
    )
    client = ros.create_client(GetParameters, f"{ns}/fluid_sim/get_parameters")
    got = call(
        client,
        GetParameters.Request(names=["fluid_density", "drag_model", "joints", "batch_size"]),
        20,
    ).values
    assert (
        got[0].double_value,
        got[1].string_value,
        got[2].integer_value,
        got[3].integer_value,
    ) == (400.0, "paper", 3, 7)


def test_evolution_publishes_every_generation_in_order_and_matches_in_process(
    procs, ros, tmp_path
):
    ns = namespace()
    start_pair(procs, ns)
    got, clock = [], []
    ros.create_subscription(GenerationStats, f"{ns}/generation_stats", got.append, STATS_QOS)
    ros.create_subscription(
        Clock, f"{ns}/clock", lambda m: clock.append(m.clock.sec * 10**9 + m.clock.nanosec), 100
    )
    out = tmp_path / "run"
    evo = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "generations:=4",
        "-p",
        "population:=10",
        "-p",
        "seed:=3",
        "-p",
        "steps:=150",
        "-p",
        "wait_for_watchers:=1",
        "-p",
        f"out_dir:={out}",
        name="evo",
    )
    assert evo.wait(120) == 0, log_of(evo)
    wait_for(lambda: len(got) == 4, 10, "4 generation statistics", lambda: f"got {len(got)}")
    assert [m.generation for m in got] == [0, 1, 2, 3]
    # One sim timeline for the run: the worker's clock (in its namespace) never goes back, each
    # generation's episode starts at gen x (steps + 60) x dt, and the statistics are stamped at
    # the end of their generation's window, as the bag stamps them.
    # (/clock is keep-last 1, so a slow subscriber may miss some ticks; none may be out of place.)
    window = round((150 + 60) / 60 * 1e9)
    assert clock == sorted(clock) and len(clock) > 300
    on_grid = {g * window + round(k / 60 * 1e9) for g in range(4) for k in range(151)}
    assert set(clock) <= on_grid and max(clock) == 3 * window + round(150 / 60 * 1e9)
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in got] == [
        g * window + window - 1_000_000 for g in range(4)
    ]
    # The same run in-process: same optimiser, seed and fitness, bit for bit.
    opt = make_optimizer("rcga", LAYOUT, GAConfig(population=10, generations=4), 3)
    with Evaluator(SimConfig(batch_size=10), steps=150) as ev:
        for m in got:
            pop = opt.ask()
            f = ev.evaluate(pop).fitness
            opt.tell(f)
            assert m.best_fitness == f.max() and m.best_fitness_so_far == opt.best_fitness
            assert np.array_equal(np.array(m.best_genome.values), pop[np.argmax(f)])
    rows = list(csv.DictReader(open(out / "generations.csv")))
    assert [float(r["best_fitness"]) for r in rows] == [m.best_fitness for m in got]


def test_killed_controller_makes_evolution_report_a_timeout(procs, ros):
    ns = namespace()
    procs.start("fluid_sim_node", "-r", f"__ns:={ns}", "-p", "step_timeout:=1.0", name="sim")
    ctl = procs.start("controller_node", "-r", f"__ns:={ns}", name="ctl")
    got = []
    ros.create_subscription(GenerationStats, f"{ns}/generation_stats", got.append, STATS_QOS)
    evo = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "generations:=1000",
        "-p",
        "population:=6",
        "-p",
        "steps:=300",
        name="evo",
    )
    wait_for(lambda: len(got) >= 1, 60, "a first generation")
    ctl.kill()
    assert evo.wait(30) == 1
    log = log_of(evo)
    assert "timeout" in log and "controller" in log


def test_missing_servers_are_an_error_not_a_hang(procs):
    evo = procs.start(
        "evolution_node", "-r", f"__ns:={namespace()}", "-p", "server_wait:=1.0", name="evo"
    )
    assert evo.wait(30) == 1
    assert "no " in log_of(evo) and "service" in log_of(evo)


def test_integers_are_accepted_for_double_parameters(procs, ros):
    ns = namespace()
    p = procs.start(
        "fluid_sim_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "fluid_density:=1000",
        "-p",
        "max_torque:=1",
        name="intsim",
    )
    pair = Driver(ros, ns)
    wait_for(
        lambda: "rho = 1000.0 kg/m^3" in log_of(p), 30, "the simulator to start with rho = 1000"
    )
    (r,) = pair.set_sim(intp("fluid_density", 500))
    assert r.successful, r.reason
    (r,) = pair.set_sim(intp("fluid_density", 10**9))  # the declared range still holds
    assert not r.successful and "fluid_density must be in" in r.reason
    (r,) = pair.set_sim(strp("fluid_density", "water"))
    assert not r.successful and "finite number" in r.reason


def test_evolution_parameters_are_read_only(procs, ros):
    ns = namespace()
    procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "server_wait:=60.0",
        "-p",
        "generations:=7",
        name="evo",
    )
    client = ros.create_client(SetParameters, f"{ns}/evolution/set_parameters")
    (r,) = call(client, SetParameters.Request(parameters=[intp("generations", 3)]), 60).results
    assert not r.successful and "read-only" in r.reason
    get = ros.create_client(GetParameters, f"{ns}/evolution/get_parameters")
    assert call(get, GetParameters.Request(names=["generations"]), 60).values[0].integer_value == 7


def test_a_second_evolution_in_the_same_namespace_is_refused(procs, ros, tmp_path):
    ns = namespace()
    start_pair(procs, ns)
    first = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "generations:=500",
        "-p",
        "population:=4",
        "-p",
        "steps:=30",
        "-p",
        f"out_dir:={tmp_path / 'a'}",
        name="evo_a",
    )
    wait_for(lambda: "generation 0 (1 of 500)" in log_of(first), 60, "the first run to start")
    second = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "generations:=5",
        "-p",
        "population:=4",
        "-p",
        "steps:=30",
        "-p",
        f"out_dir:={tmp_path / 'b'}",
        name="evo_b",
    )
    assert second.wait(60) == 1
    assert "another evolution node runs in namespace" in log_of(second)
    assert first.poll() is None  # the first run goes on
    assert not (tmp_path / "b").exists()  # refused before its first generation: nothing left


def test_two_simulators_in_one_worker_namespace_are_refused(procs, ros):
    ns = namespace()
    start_pair(procs, ns)
    procs.start("fluid_sim_node", "-r", f"__ns:={ns}", name="sim2")
    # Both simulators in the graph first: the node looks for 1.5 s once its workers answer, and
    # a second simulator still importing then (a fresh clone's first start: 3 processes
    # compiling their bytecode at once) is one that joins later, which no check can foresee.
    wait_for(
        lambda: ros.get_node_names_and_namespaces().count(("fluid_sim", ns)) == 2,
        60,
        "two simulators in the graph",
    )
    evo = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "generations:=2",
        "-p",
        "population:=4",
        name="evo",
    )
    assert evo.wait(60) == 1
    assert "2 fluid_sim nodes answer in namespace" in log_of(evo)


def test_renamed_nodes_leave_one_node_of_each_name_and_their_lockstep_follows_the_remaps(
    procs, ros
):
    """`-r __node:=NAME` (a launch file's name=, or by hand) renames the node the user means and
    not its private lockstep helper (`NAME_lockstep`), whose topics follow the process's remaps
    (here joint_commands:=cmd on both ends): one node of each name, an episode bit for bit the
    in-process one. An evolution node, which configures its workers through /fluid_sim and
    /ann_controller, refuses the renamed pair in one line that names what it expected."""
    from collections import Counter

    ns = namespace()
    procs.start(
        "fluid_sim_node",
        "-r",
        "__node:=sim",
        "-r",
        f"__ns:={ns}",
        "-r",
        "joint_commands:=cmd",
        name="sim",
    )
    procs.start(
        "controller_node",
        "-r",
        "__node:=ctl",
        "-r",
        f"__ns:={ns}",
        "-r",
        "joint_commands:=cmd",
        name="ctl",
    )
    d = Driver(ros, ns, sim="sim", ctl="ctl")
    assert d.genomes.wait_for_service(timeout_sec=20) and d.sim_params.wait_for_service(
        timeout_sec=20
    )

    def graph():
        return Counter(n for n, space in ros.get_node_names_and_namespaces() if space == ns)

    expected = Counter(["sim", "sim_lockstep", "ctl", "ctl_lockstep"])
    wait_for(lambda: graph() == expected, 20, "one node of each name", graph)
    published = dict(ros.get_publisher_names_and_types_by_node("ctl_lockstep", ns))
    assert (
        published.get(f"{ns}/cmd") == ["msgs_spec/msg/JointCommands"]
        and f"{ns}/joint_commands" not in published
    )
    genomes = LAYOUT.random(np.random.default_rng(4), 3)
    assert all(r.successful for r in d.set_sim(intp("batch_size", 3)))
    assert d.set_genomes(genomes).success
    res = d.run(steps=60)
    assert res.success, res.message
    assert np.array_equal(np.array(res.result.fitness), in_process(genomes, steps=60).fitness)

    evo = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "generations:=2",
        "-p",
        "population:=4",
        name="evo",
    )
    assert evo.wait(60) == 1
    line = [x for x in log_of(evo).splitlines() if "ERROR" in x]
    # The list is the evolution node's view of the graph's node names at that moment, which come
    # by another discovery path than the action server it found: under load any of them may not
    # be there yet (seen: "evolution, sim" with two suites on the 2 cores). What is listed is
    # the namespace's nodes, and never the name it looked for. Which of the two renamed nodes it
    # names first depends on which server it has discovered when it looks (seen under load: the
    # controller's set_genomes before the simulator's run_episode): either refusal is right.
    there = re.search(
        r"serves (run_episode|set_genomes) in namespace \S+ but none there is named "
        r"(fluid_sim|ann_controller) \(nodes there: ([^)]*)\)",
        line[0] if line else "",
    )
    assert len(line) == 1 and there, line
    assert (there.group(1), there.group(2)) in {
        ("run_episode", "fluid_sim"),
        ("set_genomes", "ann_controller"),
    }, line
    assert set(there.group(3).split(", ")) <= {"sim", "ctl", "evolution", "none"}, line


def test_the_docs_echo_qos_gives_a_late_joiner_every_generation_so_far(procs, ros):
    """docs/ros.md's `ros2 topic echo /generation_stats ...` line, as the subscription ros2cli
    makes of its flags, joined after some generations: it gets every generation from 0 on, in
    order."""
    from pathlib import Path

    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    readme = (Path(__file__).parents[1] / "docs" / "ros.md").read_text()
    line = next(
        x for x in readme.splitlines() if x.startswith("ros2 topic echo /generation_stats")
    )
    flags = dict(re.findall(r"--(qos-[a-z]+) (\S+)", line))
    qos = QoSProfile(
        depth=int(flags.get("qos-depth", 5)),
        reliability=ReliabilityPolicy[flags.get("qos-reliability", "best_effort").upper()],
        durability=DurabilityPolicy[flags.get("qos-durability", "volatile").upper()],
    )
    ns = namespace()
    start_pair(procs, ns)
    evo = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "generations:=400",
        "-p",
        "population:=4",
        "-p",
        "steps:=30",
        name="evo",
    )
    wait_for(
        lambda: "generation 7 (8 of 400)" in log_of(evo),
        90,
        "generation 8",
        lambda: log_of(evo)[-300:],
    )
    got = []
    ros.create_subscription(GenerationStats, f"{ns}/generation_stats", got.append, qos)
    wait_for(lambda: len(got) >= 8, 30, "the stored generations")
    assert [m.generation for m in got[:8]] == list(range(8))
    assert [m.generation for m in got] == list(range(len(got)))


def test_use_sim_time_on_every_node_gives_the_same_run_and_only_clock_users_subscribe(
    procs, ros, tmp_path
):
    """A `/**: use_sim_time: true` params file, as ROS users write it, on all three nodes (their
    /clock remapped to the worker's, as docs/ros.md says): the run equals the in-process one bit
    for bit, and /clock has only the subscribers that use it: the controller and the evolution
    node, not the simulator (the clock's source: its ROS clock follows its own steps) nor the
    two private lockstep nodes (a /clock message on the per-step executor every step)."""
    from tests.rosutil import in_process

    ns = namespace()
    params = tmp_path / "sim_time.yaml"
    params.write_text("/**:\n  ros__parameters:\n    use_sim_time: true\n")
    common = ("--params-file", str(params), "-r", f"/clock:={ns}/clock", "-r", f"__ns:={ns}")
    procs.start("fluid_sim_node", *common, name="sim")
    procs.start("controller_node", *common, name="ctl")
    got = []
    ros.create_subscription(GenerationStats, f"{ns}/generation_stats", got.append, STATS_QOS)
    evo = procs.start(
        "evolution_node",
        *common,
        "-p",
        "generations:=2",
        "-p",
        "population:=6",
        "-p",
        "steps:=60",
        "-p",
        "wait_for_watchers:=1",
        name="evo",
    )
    # Up to 120 s, as for the run's end below: three node processes start, discover each other
    # and load their kernels first, and on a fresh clone the other test worker is building
    # msgs_spec with colcon meanwhile (once past 60 s there, 2026-12-18).
    wait_for(lambda: len(got) >= 1, 120, "the first generation")

    def subscribers():
        return sorted(
            f"{i.node_namespace}/{i.node_name}".replace("//", "/")
            for i in ros.get_subscriptions_info_by_topic(f"{ns}/clock")
        )

    # This node learns of each subscription by discovery, each on its own: a working run does
    # not mean it has heard of them all yet (once only the evolution node's, 2026-12-21).
    wanted = sorted([f"{ns}/ann_controller", f"{ns}/evolution"])
    wait_for(lambda: set(wanted) <= set(subscribers()), 60, "both /clock users", subscribers)
    assert subscribers() == wanted
    sim_get = ros.create_client(GetParameters, f"{ns}/fluid_sim/get_parameters")
    assert (
        call(sim_get, GetParameters.Request(names=["use_sim_time"])).values[0].bool_value is True
    )
    assert evo.wait(120) == 0, log_of(evo)
    wait_for(lambda: len(got) == 2, 10, "2 generation statistics")
    reference = in_process(population=6, generations=2, steps=60, seed=1)
    for m, f in zip(got, reference):
        assert np.array_equal(np.array(m.fitness), f)


def test_a_first_state_sent_before_the_controller_matched_is_resent_and_the_episode_is_exact(
    procs, ros
):
    """Another subscriber on joint_states (here the test's; a `ros2 topic echo` alike) satisfies
    the simulator's match check, so the first state can go out before the controller listens.
    The episode starts with no controller at all; the controller comes 2+ s later, gets the
    resent first state and answers it: the episode completes, bit for bit the in-process one."""
    ns = namespace()
    procs.start(
        "fluid_sim_node",
        "-r",
        f"__ns:={ns}",
        "-p",
        "step_timeout:=60.0",
        "-p",
        "batch_size:=2",
        name="sim",
    )
    d = Driver(ros, ns)
    assert d.sim_params.wait_for_service(timeout_sec=20)
    wait_for(lambda: d.sub_states.get_publisher_count() > 0, 20, "the simulator's joint_states")
    running = d.run(steps=60, wait=False)
    assert running.accepted
    wait_for(lambda: len(d.states) >= 1, 20, "the first state")
    procs.start("controller_node", "-r", f"__ns:={ns}", name="ctl")
    assert d.genomes.wait_for_service(timeout_sec=20)
    genomes = LAYOUT.random(np.random.default_rng(5), 2)
    assert d.set_genomes(genomes, episode_id=0, steps=60).success
    result = wait_future(running.get_result_async(), 90).result
    assert result.success, result.message
    assert np.array_equal(np.array(result.result.fitness), in_process(genomes, steps=60).fitness)
    first = [m for m in d.states if (m.header.stamp.sec, m.header.stamp.nanosec) == (0, 0)]
    assert len(first) >= 2  # it was sent again, and the episode then went on


def test_the_lockstep_taker_takes_in_order_never_calls_back_and_stops_with_its_context(ros):
    """MessageTaker (the lockstep's receive path, no executor): nothing waiting is None after
    the timeout; queued messages come one per take, oldest first; the subscription's callback
    never runs; once its context is shut down a take raises instead of hanging."""
    import rclpy
    from rclpy.context import Context

    from fluidfish.node import COMMAND_QOS, MessageTaker

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("taker_test", context=ctx, start_parameter_services=False)
    called = []
    topic = f"{namespace()}/commands"
    taker = MessageTaker(
        node.create_subscription(JointCommands, topic, called.append, COMMAND_QOS), ctx
    )
    pub = ros.create_publisher(JointCommands, topic, COMMAND_QOS)
    try:
        assert taker.take(0.05) is None
        wait_for(
            lambda: pub.get_subscription_count() == 1, 20, "the taker's subscription to match"
        )
        for step in range(3):
            pub.publish(JointCommands(episode=7, step=step))
        got = []
        deadline = time.monotonic() + 20
        while len(got) < 3 and time.monotonic() < deadline:
            msg = taker.take(0.5)
            if msg is not None:
                got.append((msg.episode, msg.step))
        assert got == [(7, 0), (7, 1), (7, 2)]
        assert taker.take(0.05) is None and called == []
    finally:
        ros.destroy_publisher(pub)
        rclpy.shutdown(context=ctx)
    with pytest.raises(RuntimeError):
        taker.take(0.05)
    taker.destroy()
    node.destroy_node()


def test_a_run_that_fails_before_its_first_generation_leaves_no_half_made_folder(procs, tmp_path):
    """No worker comes: exit 1 in one line, and the results folder and the bag it had made are
    gone, so the same command can be run again (the second start fails for the same reason, not
    for a folder that already exists)."""
    out, bag = tmp_path / "run", tmp_path / "bag"
    for attempt in range(2):
        evo = procs.start(
            "evolution_node",
            "-p",
            "workers:=[/nobody_here]",
            "-p",
            "server_wait:=2.0",
            "-p",
            f"out_dir:={out}",
            "-p",
            f"bag:={bag}",
            name=f"evo{attempt}",
        )
        assert evo.wait(60) == 1
        errors = [x for x in log_of(evo).splitlines() if "ERROR" in x]
        assert len(errors) == 1 and "no /nobody_here/fluid_sim/" in errors[0], errors
        assert not out.exists() and not bag.exists()
