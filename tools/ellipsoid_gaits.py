"""What the fish evolved under MuJoCo's ellipsoid fluid model swims by (`make
robustness-ellipsoid-gaits`, docs/model.md, "MuJoCo's fluid models"): the best fish of trial 0 of
the
robustness variant mujoco-ellipsoid, in air and in water (their genomes kept in
docs/replication/robustness/mujoco-ellipsoid/genomes), swum again under the ellipsoid model, with
its Kutta lift, its Magnus lift or both switched off (the model's other coefficients kept), and
under the pressure law, MuJoCo's inertia-box model and the pressure law with the plates' added
mass (`added_mass` 1). One 5 s episode each on the MuJoCo world; prints the distances and writes
them to a CSV."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

GENOMES = Path("docs/replication/robustness/mujoco-ellipsoid/genomes")
#: (label, drag model, added mass, the ellipsoid's slender, angular, Kutta, Magnus coefficients)
MODELS = (
    ("ellipsoid", "mujoco-ellipsoid", 0.0, None),
    ("ellipsoid, no Kutta lift", "mujoco-ellipsoid", 0.0, (0.25, 1.5, 0.0, 1.0)),
    ("ellipsoid, no Magnus lift", "mujoco-ellipsoid", 0.0, (0.25, 1.5, 1.0, 0.0)),
    ("ellipsoid, neither lift", "mujoco-ellipsoid", 0.0, (0.25, 1.5, 0.0, 0.0)),
    ("pressure law", "pressure", 0.0, None),
    ("inertia box", "mujoco-box", 0.0, None),
    ("pressure law + added mass 1", "pressure", 1.0, None),
)


def swim(genome_file: Path, rho: float, drag_model: str, added_mass: float, coefs) -> tuple:
    import fluid_sim_node.mujoco_world as mujoco_world
    from controller_node import Network, load_genome_file
    from evolution_node.evaluator import run_episode
    from fluid_sim_node import SimConfig, open_world
    from fluidfish_lab.analysis.rhythm import joint_rhythm

    joints, genome = load_genome_file(str(genome_file))
    sim = SimConfig(
        engine="mujoco",
        drag_model=drag_model,
        added_mass=added_mass,
        fluid_density=rho,
        joints=joints,
        batch_size=1,
    )
    kept = mujoco_world.ELLIPSOID_COEFFICIENTS  # the world writes them into its model at start
    mujoco_world.ELLIPSOID_COEFFICIENTS = coefs or kept
    try:
        with open_world(sim) as world:
            net = Network(joints, genome[None], sim.target_limit_deg)
            out = run_episode(world, net, 300, record=True)
    finally:
        mujoco_world.ELLIPSOID_COEFFICIENTS = kept
    freq, amp = joint_rhythm(out.trajectory.theta[:, 0], sim.time_step)
    return float(out.distance[0]), float(freq[0]), float(amp[0]), float(amp[1])


def main(out: str) -> None:
    rows = []
    for rho in (1.2, 998.2):
        genome_file = GENOMES / f"rho{rho:g}-j2-trial-00.json"
        for label, model, added, coefs in MODELS:
            d, f, a0, a1 = swim(genome_file, rho, model, added, coefs)
            rows.append((rho, label, d, f, a0, a1))
            print(
                f"{rho:6g} kg/m^3  {label:28s} {d:+.3f} m  (front joint {f:.1f} Hz, "
                f"{a0:.1f} deg; tail {a1:.1f} deg)",
                flush=True,
            )
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["fluid_density", "model", "distance_m", "front_hz", "front_deg", "tail_deg"])
        w.writerows(rows)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "ellipsoid_gaits.csv")
