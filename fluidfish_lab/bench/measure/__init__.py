"""`make bench`: speed as ratios measured side by side in one run (absolute times drift here).

1. Physics: fish-steps per second per core, with fluid forces and motors, at batch 1, 30, 100;
   the same without fluid forces (bare PyBullet with motors); MuJoCo's Swimmer (Gymnasium's
   swimmer.xml, raw mj_step) as the peer.
2. The in-process evaluator: generations per second (population 30, 300 steps) and the share of
   the time spent in the network, the fluid forces and PyBullet; what two processes can get
   out of this machine's two cores at all (two evaluators at once against one alone).
3. Through ROS: one generation (30 fish, 300 steps) through the three node processes next to
   the in-process evaluator.
4. The same fish in MuJoCo with its own fluid model, at the time step whose vacuum drift is
   within 2 % of what the fish swims: simulated fish-seconds per wall-second per core, side by
   side with ours at the default substeps; and the projected wall time of the paper's grid.

`fluidfish bench --substeps-table` prints instead the table the default substeps were chosen
from: for the best sine gait of each of the paper's fluids, the swimming distance, the
vacuum drift of the same gait and the cost, against the substeps, with and without the
centre-of-mass law.
"""

from __future__ import annotations

from .cluster import cluster_rows, experiment_scaling
from .physics import (  # noqa: F401 - what callers use
    ceiling_rows,
    evaluator_profile,
    gen_seconds,
    grid_projection,
    mujoco_peer,
    physics,
    substeps_table,
    two_core_ceiling,
    vector_env_speed,
)
from .ros import breakdown_rows, ros_rows, through_ros  # noqa: F401


def main(quick: bool = False) -> int:
    repeats = 2 if quick else 3
    print("fluidfish bench: ratios are measured side by side in this run; absolute rates drift.\n")
    _physics_rows(repeats)
    _evaluator_rows(repeats)
    ceiling_rows(repeats)
    _scaling_rows(repeats, quick)
    cluster_rows(2 if quick else 3)
    return ros_rows(quick)


def _physics_rows(repeats: int) -> None:
    """Section 1: the fluid's overhead on PyBullet, the MuJoCo world, MuJoCo's own Swimmer."""
    ph = physics(repeats)
    from fluid_sim_node import SimConfig

    print(
        f"1. physics ({SimConfig.drag_model} drag, {SimConfig.substeps} substeps, motors on), "
        "fish-steps (of 1/60 s) per second per core:"
    )
    for N in (1, 30, 100):
        print(
            f"   batch {N:>3}: with fluid {ph[(N, True)]:>9.0f}   bare PyBullet + motors "
            f"{ph[(N, False)]:>9.0f}"
            f"   fluid overhead {ph[(N, False)] / ph[(N, True)]:.2f}x (goal <= 1.5x)"
        )
    print(
        "   the MuJoCo world (engine mujoco: the same fish, fluid and servo law), fish-steps per "
        "second per core: "
        + ", ".join(
            f"batch {N} {ph[('mujoco world', N)]:.0f} "
            f"({ph[('mujoco world', N)] / ph[(N, True)]:.1f}x PyBullet)"
            for N in (1, 30, 100)
        )
    )
    if ph["mujoco"]:
        print(
            f"   MuJoCo Swimmer raw mj_step (its own 0.01 s step): {ph['mujoco']:.0f} steps/s; "
            f"our batch-30 rate / MuJoCo = {ph[(30, True)] / ph['mujoco']:.2f}x"
        )


def _evaluator_rows(repeats: int) -> None:
    """Section 2: the in-process evaluator, the same fish in MuJoCo's own fluid, the grid's
    projection on both engines."""
    ev = evaluator_profile(repeats)
    print(
        f"\n2. in-process evaluator (30 fish, 300 steps): {ev['gen_per_s']:.2f} generations/s "
        f"({ev['gen_s']:.3f} s/gen); time shares: network {ev['net']:.0%}, fluid forces "
        f"{ev['fluid']:.0%}, "
        f"PyBullet and state I/O {ev['engine']:.0%}"
    )
    peer = mujoco_peer(repeats)
    if peer is None:
        print(
            "\n   (MuJoCo fish peer not measured: MuJoCo missing, or no step met the drift bound)"
        )
    else:
        print(
            f"\n   the same fish in MuJoCo (built-in fluid), {peer['per_step']} steps per 1/60 s "
            "(vacuum drift "
            f"{peer['drift'] * 1e3:.1f} mm <= 2 % of {peer['swim'] * 1e3:.0f} mm): "
            f"{peer['mujoco']:.1f} "
            f"fish-s per s; ours {peer['ours']:.1f} fish-s per s = "
            f"{peer['ours'] / peer['mujoco']:.2f}x "
            "(goal >= 1.0x)"
        )
    for engine in ("pybullet", "mujoco"):
        grid = grid_projection(repeats, engine)
        print(
            "   paper's grid (6 densities x 30 trials + 3 and 5 joints x 30 trials, 250 x 30 x "
            f"300), {engine}: "
            f"s/gen {grid['gen_s'][2]:.3f} / {grid['gen_s'][3]:.3f} / {grid['gen_s'][5]:.3f} "
            "(2/3/5 joints) -> "
            f"{grid['grid_h_2cores']:.2f} h on 2 cores at perfect scaling (goal < 2 h)"
        )


def _scaling_rows(repeats: int, quick: bool) -> None:
    """The vector environment, two cores at all, and trials on 2 jobs against 1."""
    for engine in ("pybullet", "mujoco"):
        vec, inproc = vector_env_speed(engine, repeats)
        print(
            f"   the Gymnasium vector environment, 30 fish, {engine}: {vec:.0f} fish-steps/s "
            f"against the in-process evaluator's {inproc:.0f} = {vec / inproc:.2f}x (goal >= "
            "0.8x)",
            flush=True,
        )
    print("   (the MuJoCo world from here on: the engine of the replication)")
    cz = two_core_ceiling(2 if quick else 3, "mujoco")
    print(
        f"   two cores at all: one evaluator alone {cz['alone']:.3f} s/gen, each of two run at "
        "once "
        f"{cz['both']:.3f} s/gen: two busy processes give at most "
        f"{2 * cz['alone'] / cz['both']:.2f}x here. "
        f"A batch of 15 alone {cz['half']:.3f} s/gen: a generation split between two sims gains "
        "at most "
        f"{cz['alone'] / cz['half']:.2f}x even on two free cores"
    )
    sc = experiment_scaling(4, 3 if quick else 5, "mujoco")
    if sc:
        print(
            f"   experiment trials, 2 jobs vs 1 (4 trials, water): {sc[1]:.1f} s / {sc[2]:.1f} s "
            "= "
            f"{sc[1] / sc[2]:.2f}x (goal >= 1.8x; includes the gait sweep and process start-up)"
        )
