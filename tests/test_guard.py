"""The guard of a run by protocol: every lockstep reply and episode result carries its sender's
instance id, so a second simulator or controller in a worker's namespace is named on its first
message, whenever it joins; and a run owns the parameters of both of its nodes."""

from __future__ import annotations

import csv
import os
import signal

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from tests.rosutil import call, log_of, namespace, start_pair, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]

#: A run far longer than any test: the tests end it themselves.
ENDLESS = ("-p", "generations:=100000", "-p", "population:=4", "-p", "steps:=60")


def rows(out) -> int:
    """Finished generations in a results folder (0 before its generations.csv exists)."""
    try:
        with open(out / "generations.csv", newline="") as fh:
            return max(0, len(list(csv.reader(fh))) - 1)
    except FileNotFoundError:
        return 0


def interrupt(p, timeout: float = 30.0) -> int:
    os.killpg(p.pid, signal.SIGINT)
    return p.wait(timeout)


def count(ros, node: str, ns: str) -> int:
    return ros.get_node_names_and_namespaces().count((node, ns))


@pytest.mark.parametrize(
    "exe, node", [("fluid_sim_node", "fluid_sim"), ("controller_node", "ann_controller")]
)
def test_a_second_node_joining_a_worker_mid_run_is_named_and_the_run_resumes(
    procs, ros, tmp_path, exe, node
):
    ns = namespace()
    start_pair(procs, ns)
    out = tmp_path / "run"
    args = ("-r", f"__ns:={ns}", *ENDLESS, "-p", f"out_dir:={out}")
    evo = procs.start("evolution_node", *args, name="evo")
    wait_for(lambda: rows(out) >= 2 or evo.poll() is not None, 120, "two generations")
    assert evo.poll() is None, log_of(evo)
    second = procs.start(exe, "-r", f"__ns:={ns}", name="second")
    # No window: however long the second node takes to start and be discovered, the run
    # stops on its first message and names it.
    assert evo.wait(180) == 1, log_of(evo)
    log = log_of(evo)
    errors = [line for line in log.splitlines() if "[ERROR]" in line]
    assert len(errors) == 1, log
    assert f"2 {node} nodes answer in namespace {ns}" in errors[0]
    assert "continue with resume" in errors[0]
    done = rows(out)
    assert done >= 2
    # The finished generations are kept: with the second node gone, the run resumes after them.
    assert interrupt(second) in (0, 130, -2)
    wait_for(lambda: count(ros, node, ns) == 1, 60, f"one {node} in {ns}")
    again = procs.start("evolution_node", *args, "-p", "resume:=true", name="again")
    wait_for(lambda: rows(out) > done or again.poll() is not None, 120, "a generation more")
    assert again.poll() is None, log_of(again)
    assert f"resumed after generation {done}" in log_of(again)
    assert interrupt(again) in (130, 0)


def _param(name: str, value: int) -> Parameter:
    return Parameter(
        name=name,
        value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value),
    )


def test_a_running_run_owns_its_controllers_parameters(procs, ros, tmp_path):
    """`param set /ann_controller joints 3` during a run is refused with the reason (it was
    accepted, and the run stalled and died); the run goes on."""
    ns = namespace()
    start_pair(procs, ns)
    out = tmp_path / "run"
    evo = procs.start(
        "evolution_node", "-r", f"__ns:={ns}", *ENDLESS, "-p", f"out_dir:={out}", name="evo"
    )
    wait_for(lambda: rows(out) >= 1 or evo.poll() is not None, 120, "a generation")
    client = ros.create_client(SetParameters, f"{ns}/ann_controller/set_parameters")
    res = call(client, SetParameters.Request(parameters=[_param("joints", 3)]))
    assert not res.results[0].successful
    assert "owns this controller" in res.results[0].reason
    done = rows(out)
    wait_for(lambda: rows(out) >= done + 2 or evo.poll() is not None, 120, "two more generations")
    assert evo.poll() is None, log_of(evo)
    assert interrupt(evo) == 130
    ros.destroy_client(client)


def test_a_params_file_means_what_it_says(procs, ros, tmp_path):
    """Physics in the simulator's own section of a params file is not replaced by the run's
    value without a word: the run refuses in one line naming the key and the node. In `/**`,
    the section every node reads, it is the run's value too, and the run uses it."""
    ns = namespace()
    own = tmp_path / "own.yaml"
    own.write_text("/**/fluid_sim:\n  ros__parameters:\n    fluid_density: 1.2\n")
    start_pair(procs, ns, "--params-file", str(own))
    evo = procs.start("evolution_node", "-r", f"__ns:={ns}", *ENDLESS, name="evo")
    assert evo.wait(120) == 1, log_of(evo)
    errors = [line for line in log_of(evo).splitlines() if "[ERROR]" in line]
    assert len(errors) == 1, log_of(evo)
    assert f"{ns}/fluid_sim was started with fluid_density = 1.2" in errors[0]
    assert "but this run sets fluid_density = 998.2" in errors[0]

    ns = namespace()
    shared = tmp_path / "shared.yaml"
    shared.write_text("/**:\n  ros__parameters:\n    fluid_density: 1.2\n")
    start_pair(procs, ns, "--params-file", str(shared))
    out = tmp_path / "run"
    evo = procs.start(
        "evolution_node",
        "-r",
        f"__ns:={ns}",
        "--params-file",
        str(shared),
        *ENDLESS,
        "-p",
        f"out_dir:={out}",
        name="evo2",
    )
    wait_for(lambda: rows(out) >= 1 or evo.poll() is not None, 120, "a generation")
    assert evo.poll() is None, log_of(evo)
    assert "rho = 1.2 kg/m^3" in log_of(evo)
    assert interrupt(evo) == 130
